"""``--am-discrepancy``: the apparent mass times a smooth shared factor 1 + δ(f)."""

import numpy as np
import pytest
from numpyro import handlers
from scipy.interpolate import make_lsq_spline
from scipy.stats import norm
from shared_runs import read_with_config

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig
from bayesfoot.inference import am_discrepancy as amd
from bayesfoot.inference.hierarchical import model_inputs, posture_loglik
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.models import get_model

AREAS = get_model("fas8").outputs
FREQS_AM = np.arange(0.5, 20.01, 0.25)


def test_basis_is_a_partition_of_unity_and_spans_cubics():
    b = amd.spline_basis(FREQS_AM, 10)
    assert b.shape == (FREQS_AM.size, 10) and b.min() >= 0
    np.testing.assert_allclose(b.sum(axis=1), 1.0, atol=1e-12)
    cubic = 0.3 - 0.02 * FREQS_AM + 1e-3 * FREQS_AM**3
    coef, *_ = np.linalg.lstsq(b, cubic, rcond=None)
    np.testing.assert_allclose(b @ coef, cubic, atol=1e-9)
    # the same knots as scipy's least-squares spline: identical fit of a non-polynomial curve
    y = np.sin(FREQS_AM / 3)
    knots = np.r_[[0.5] * 3, np.linspace(0.5, 20.0, 8), [20.0] * 3]
    np.testing.assert_allclose(b @ np.linalg.lstsq(b, y, rcond=None)[0], make_lsq_spline(FREQS_AM, y, knots)(FREQS_AM),
                               atol=1e-10)
    centres = amd.basis_centres_hz(FREQS_AM, 10)
    assert centres[0] == 0.5 and centres[-1] == 20.0 and np.all(np.diff(centres) > 0)


def test_factor_is_one_plus_the_spline():
    b = amd.spline_basis(FREQS_AM, 6)
    w = np.random.default_rng(0).normal(size=(3, 6, 2))
    got = np.asarray(amd.factor(b, w))
    assert got.shape == (3, FREQS_AM.size)
    np.testing.assert_allclose(got, 1 + (b @ w[..., 0].T).T + 1j * (b @ w[..., 1].T).T, rtol=1e-12)


@pytest.mark.parametrize("per_subject", [True, False])
def test_loglik_multiplies_the_model_apparent_mass(dataset_factory, per_subject):
    """posture_loglik = independent Gaussian sums, the apparent mass times 1 + Bw (w = 0: the plain model)."""
    ds, _ = dataset_factory(n_subjects=3, noise=0.02, per_subject_am=per_subject)
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS)
    cfg = RunConfig(am_discrepancy=True, am_discrepancy_basis=5, toe_resonance=False, discrepancy="none")
    plain_cfg = RunConfig(am_discrepancy=False, toe_resonance=False, discrepancy="none")
    inputs = model_inputs(obs, cfg, np.ones(16), np.arange(16))
    plain = model_inputs(obs, plain_cfg, np.ones(16), np.arange(16))
    rng = np.random.default_rng(2)
    n_f, n_am = obs.freqs.size, obs.freqs_am.size
    t_pred = obs.t * (1 + 0.05 * rng.normal(size=obs.t.shape))
    am_pred = np.broadcast_to(obs.am, (3, n_am)) * (1 + 0.1 * rng.normal(size=(3, n_am)))

    def batched(theta, mass, freqs):
        return (np.concatenate([t_pred, np.zeros((3, n_am, len(AREAS)))], axis=1),
                np.concatenate([np.zeros((3, n_f)), am_pred], axis=1))

    sig, sig_am = np.array([0.03, 0.04, 0.05, 0.06, 0.2]), 0.03
    r_t = obs.t - t_pred
    want_t = np.array([sum(norm.logpdf(p[s], scale=sig).sum() for p in (r_t.real, r_t.imag)) for s in range(3)])
    w = 0.2 * rng.normal(size=(5, 2))
    fac = 1 + amd.spline_basis(obs.freqs_am, 5) @ (w[:, 0] + 1j * w[:, 1])

    def want_am(f):
        r = obs.am - (am_pred * f if per_subject else (am_pred * f).mean(axis=0))
        return norm.logpdf(r.real, scale=sig_am).sum(-1) + norm.logpdf(r.imag, scale=sig_am).sum(-1)

    cases = [(inputs, cfg, w, fac), (inputs, cfg, np.zeros((5, 2)), 1.0), (plain, plain_cfg, None, 1.0)]
    for inp, c, weights, f in cases:
        noise = {"sigma_t": sig, "sigma_am": sig_am} | ({} if weights is None else {"am_delta": weights})
        ll_s, total = posture_loglik(batched, None, inp, c.model_options(), noise)
        np.testing.assert_allclose(np.asarray(ll_s), want_t + (want_am(f) if per_subject else 0.0), rtol=1e-10)
        np.testing.assert_allclose(float(total), want_t.sum() + np.sum(want_am(f)), rtol=1e-10)


def test_option_errors_and_joint_sites(dataset_factory):
    with pytest.raises(BayesfootError, match="cannot be combined with use_apparent_mass = false"):
        RunConfig(am_discrepancy=True, use_apparent_mass=False)
    with pytest.raises(BayesfootError, match="at least 4 basis functions"):
        RunConfig(am_discrepancy=True, am_discrepancy_basis=3)
    from bayesfoot.inference.joint import prepare_joint_sampler

    ds, _ = dataset_factory(n_subjects=2, postures=["neutral", "backward"])
    setup, _, _ = prepare_joint_sampler(ds, RunConfig(posture="all", am_discrepancy=True, am_discrepancy_basis=6),
                                        source="test", log=lambda s: None)
    trace = handlers.trace(handlers.seed(setup.model_fn, 0)).get_trace()
    assert trace["am_delta"]["value"].shape == (2, 6, 2)
    assert setup.init["am_delta"].shape == (2, 6, 2) and not setup.init["am_delta"].any()


def test_run_stores_the_discrepancy_and_predicts_with_it(options_run_file):
    """The shared options run (tests/shared_runs.py) has the discrepancy."""
    idata, cfg = read_with_config(options_run_file)
    assert cfg.am_discrepancy
    post, pp = idata.posterior, idata.posterior_predictive
    assert post["am_delta"].dims == ("chain", "draw", "am_basis_hz", "part")
    assert list(post["part"].values) == ["re", "im"]
    d = int(pp["draw"].values[0])
    theta = post["theta"].sel(chain=0, draw=d).values[0]
    fam = pp["frequency_am"].values
    _, am = get_model("fas8").response_function("backward")(theta, float(idata.constant_data["body_mass_kg"][0]), fam)
    w = post["am_delta"].sel(chain=0, draw=d).values
    got = (pp["am_subject_re"] + 1j * pp["am_subject_im"]).sel(chain=0, draw=d).values[0]
    basis = amd.spline_basis(fam, cfg.am_discrepancy_basis)
    np.testing.assert_allclose(got, np.asarray(am) * np.asarray(amd.factor(basis, w)), rtol=2e-4, atol=2e-5)
    from bayesfoot.inference.sampling import diagnose
    from bayesfoot.inference.summary import format_summary

    assert "apparent-mass discrepancy: model gain" in format_summary(idata, diagnose(idata, cfg))
    from bayesfoot.reports.figures import apparent_mass_figure
    from bayesfoot.reports.runfile import posture_view

    fig = apparent_mass_figure(posture_view(idata, "backward"), "Apparent mass")
    assert "fitted discrepancy" in fig._suptitle.get_text()


def test_joint_run_has_a_discrepancy_per_posture(joint_cli_run_file):
    """--posture all with --am-discrepancy and --toe-resonance (the shared CLI run): per-posture sites,
    predictive and summary."""
    from bayesfoot.inference.sampling import diagnose
    from bayesfoot.inference.summary import format_summary

    idata, cfg = read_with_config(joint_cli_run_file)
    assert cfg.am_discrepancy and cfg.toe_resonance
    post, pp = idata.posterior, idata.posterior_predictive
    assert post["am_delta"].dims == ("chain", "draw", "posture", "am_basis_hz", "part")
    p, d = "backward", int(pp["draw"].values[0])
    theta = post["theta"].sel(posture=p, chain=0, draw=d).values[1]
    fam = pp["frequency_am"].values
    _, am = get_model("fas8").response_function(p)(theta, float(idata.constant_data["body_mass_kg"][1]), fam)
    w = post["am_delta"].sel(posture=p, chain=0, draw=d).values
    got = (pp["am_subject_re"] + 1j * pp["am_subject_im"]).sel(posture=p, chain=0, draw=d).values[1]
    basis = amd.spline_basis(fam, cfg.am_discrepancy_basis)
    np.testing.assert_allclose(got, np.asarray(am) * np.asarray(amd.factor(basis, w)), rtol=2e-4, atol=2e-5)
    n_postures = post.sizes["posture"]
    assert format_summary(idata, diagnose(idata, cfg)).count("apparent-mass discrepancy: model gain") == n_postures
