"""Areas left out of the likelihood (``--exclude-areas``): they do not enter the fit, and are still predicted."""

import json

import numpy as np
import pytest
from scipy.stats import norm

from bayesfoot.cli import main
from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig
from bayesfoot.inference.hierarchical import model_inputs, posture_loglik
from bayesfoot.inference.lsq import fit_lsq
from bayesfoot.inference.observations import fitted_area_mask, observations_from_dataset
from bayesfoot.inference.run_file import read_run
from bayesfoot.models import get_model

AREAS = get_model("fas8").outputs


def _obs(dataset_factory, **kw):
    ds, _ = dataset_factory(n_subjects=2, noise=0.02, **kw)
    return observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS)


def test_mask_names_and_errors():
    np.testing.assert_array_equal(fitted_area_mask(AREAS, ("toes",)), [a != "toes" for a in AREAS])
    with pytest.raises(BayesfootError, match="unknown area.*knee.*the model's areas are heel"):
        fitted_area_mask(AREAS, ("knee",))
    with pytest.raises(BayesfootError, match="every area is excluded"):
        fitted_area_mask(AREAS, AREAS)
    with pytest.raises(BayesfootError, match="names an area twice"):
        RunConfig(exclude_areas=("toes", "toes"))


def test_loglik_equals_independent_normal_sum_over_fitted_areas(dataset_factory):
    """posture_loglik with toes excluded = Σ over the other areas of N(re; 0, σ_a) + N(im; 0, σ_a), plus AM."""
    obs = _obs(dataset_factory)
    cfg = RunConfig(exclude_areas=("toes",), am_discrepancy=False, discrepancy="none")
    inputs = model_inputs(obs, cfg, np.ones(16), np.arange(16))
    rng = np.random.default_rng(0)
    n_s, n_f, n_a = obs.t.shape
    n_am = len(obs.freqs_am)
    t_pred = obs.t + 0.05 * (rng.normal(size=obs.t.shape) + 1j * rng.normal(size=obs.t.shape))
    am_pred = obs.am + 0.1 * rng.normal(size=obs.am.shape)

    def batched(theta, mass, freqs):  # stands in for the physics: a fixed prediction
        return np.concatenate([t_pred, np.zeros((n_s, n_am, n_a))], axis=1), np.concatenate(
            [np.zeros((n_s, n_f)), am_pred], axis=1)

    sigma = np.array([0.03, 0.04, 0.05, 0.06, 0.5])
    noise = {"sigma_t": sigma, "sigma_am": 0.2}
    ll_subject, total = posture_loglik(batched, None, inputs, cfg.model_options(), noise)
    r = obs.t - t_pred
    keep = [a != "toes" for a in AREAS]
    want = np.array([
        sum(norm.logpdf(part[s][:, keep], scale=sigma[keep]).sum() for part in (r.real, r.imag))
        + sum(norm.logpdf(part[s], scale=0.2).sum() for part in ((obs.am - am_pred).real, (obs.am - am_pred).imag))
        for s in range(n_s)
    ])
    np.testing.assert_allclose(np.asarray(ll_subject), want, rtol=1e-10)
    np.testing.assert_allclose(float(total), want.sum(), rtol=1e-10)


def test_lsq_ignores_excluded_area_data(dataset_factory):
    """Corrupting the toes data changes nothing in a fit that excludes the toes (but its toes ε)."""
    obs = _obs(dataset_factory)
    toes = AREAS.index("toes")
    t_bad = obs.t.copy()
    t_bad[..., toes] *= 3.0
    bad = obs._replace(t=t_bad)
    mask = fitted_area_mask(AREAS, ("toes",))
    a = fit_lsq(obs, "fas8", "backward", bound_factor=3.0, area_mask=mask)
    b = fit_lsq(bad, "fas8", "backward", bound_factor=3.0, area_mask=mask)
    for fa, fb in zip(a.subjects, b.subjects):
        np.testing.assert_allclose(fa.theta, fb.theta, rtol=1e-10)
        assert fb.epsilon[toes] > 10 * fa.epsilon[toes]
    full = fit_lsq(bad, "fas8", "backward", bound_factor=3.0)
    assert not np.allclose(full.subjects[0].theta, b.subjects[0].theta, atol=1e-3)


def test_run_records_fitted_areas_and_still_predicts_them(cli_run_file):
    """The shared command-line run (tests/shared_runs.py) leaves the toes out with --exclude-areas."""
    idata = read_run(cli_run_file)
    assert json.loads(idata.posterior.attrs["run_config"])["exclude_areas"] == ["toes"]
    fitted = idata.constant_data["area_fitted"]
    assert dict(zip(fitted["area"].values, fitted.values.tolist())) == {a: int(a != "toes") for a in AREAS}
    pp = idata.posterior_predictive["t_subject_re"]
    assert "toes" in pp["area"].values and np.all(np.isfinite(pp.sel(area="toes").values))


def test_cli_unknown_area_one_line(small_data_file, tmp_path, capsys):
    rc = main(["sample", "--data", str(small_data_file), "--out", str(tmp_path / "x.nc"), "--no-progress",
               "--exclude-areas", "knee"])
    err = capsys.readouterr().err
    assert rc == 1 and "unknown area(s) knee" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.nc").exists()
