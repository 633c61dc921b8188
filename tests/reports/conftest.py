"""Small run files for report tests: one tiny calibration per session (labelled SYNTHETIC), and a
hand-built ``--posture all`` run following the joint layout (docs: helper brief / run.py)."""

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import bayesfoot  # noqa: F401
from bayesfoot.data.schema import AREAS, build_dataset
from bayesfoot.models import POSTURES, get_model

TINY = dict(chains=2, warmup=25, draws=25, predictive_draws=20, max_tree_depth=5, precision="float64")


def make_dataset(n_subjects=3, posture="backward", noise=0.02, seed=0):
    """Area-level data from fas8 with subject effects and complex noise (copied from tests/inference)."""
    rng = np.random.default_rng(seed)
    m = get_model("fas8")
    f = np.arange(10.0, 121.0, 5.0)
    fam = np.arange(1.0, 20.01, 1.0)
    mass = 70.0 + 10.0 * rng.standard_normal(n_subjects)
    truth = m.default_log_params(posture) + 0.1 * rng.standard_normal((n_subjects, m.n_params))
    fn = m.response_function(posture)
    t = np.zeros((n_subjects, 1, len(AREAS), len(f)), complex)
    am = np.zeros((n_subjects, 1, len(fam)), complex)
    for s in range(n_subjects):
        tt, aa = fn(truth[s], mass[s], np.concatenate([f, fam]))
        t[s, 0] = np.asarray(tt[: len(f)]).T
        am[s, 0] = np.asarray(aa[len(f):])
    t += noise * (rng.standard_normal(t.shape) + 1j * rng.standard_normal(t.shape))
    am += noise * (rng.standard_normal(am.shape) + 1j * rng.standard_normal(am.shape))
    return build_dataset(
        transmissibility=t, coherence=np.full(t.shape, 0.99), frequency=f,
        subjects=[f"S{i + 1:02d}" for i in range(n_subjects)], postures=[posture], locations=list(AREAS),
        anthropometry={"body_mass_kg": mass}, apparent_mass=am, frequency_am=fam,
        attrs={"synthetic": 1, "title": "SYNTHETIC test data"},
    )


def _calibrate(seed=0, model="fas8"):
    from bayesfoot.inference import RunConfig, calibrate

    cfg = RunConfig(posture="backward", model=model, band_hz=(10.0, 100.0), seed=seed, **TINY)
    return calibrate(make_dataset(), cfg, source="test", data_sha256="test-sha", progress=False,
                     log=lambda s: None)


@pytest.fixture(scope="session")
def run_file(tmp_path_factory):
    from bayesfoot.inference import write_run

    return write_run(_calibrate(), tmp_path_factory.mktemp("runs") / "tiny_run.nc")


@pytest.fixture(scope="session")
def second_run_file(run_file, tmp_path_factory):
    """A second run file of the same data for PSIS-LOO: the first run's second chain alone.

    A genuinely different model (fas7) would need a second calibration, about a minute of JIT
    compilation on this machine; the comparison machinery is the same for any two runs.
    """
    import arviz as az

    idata = az.from_netcdf(run_file).sel(chain=[1])
    path = tmp_path_factory.mktemp("runs") / "tiny_run_chain1.nc"
    idata.to_netcdf(str(path))
    return path


POSTURE_VARS = {
    "posterior": ("mu", "theta", "sigma_t", "sigma_am"),
    "constant_data": ("prior_mu_loc", "prior_mu_scale", "coherence"),
}


def joint_from_single(idata, seed=0):
    """A ``--posture all`` InferenceData built by hand from a single-posture run, in the layout of
    bayesfoot.inference.joint: a posture dimension (first, before chain/draw where stacked) on mu, theta,
    sigma_t, sigma_am, every predictive and observed variable, prior_mu_loc/scale (the reference posture's
    prior for all) and thesis_log_value (shifted per posture); tau shared, log_lik unchanged;
    change_pct (contrast, parameter) = 100 (exp(μ_p − μ_neutral) − 1)."""
    import arviz as az

    rng = np.random.default_rng(seed)
    index = pd.Index(list(POSTURES), name="posture")
    shift = {"neutral": 0.0, "forward": 0.15, "backward": -0.1}

    def stack(ds, names, shifted=(), posture_first=False):
        out = ds.copy()
        for n in names:
            da = ds[n]
            parts = [da + (shift[p] if n in shifted else 0.0) for p in POSTURES]
            joined = xr.concat(parts, dim=index)
            lead = [] if posture_first else [d for d in ("chain", "draw") if d in da.dims]
            out[n] = joined.transpose(*lead, "posture", *[d for d in da.dims if d not in lead])
        return out

    groups = {}
    groups["posterior"] = stack(idata.posterior, POSTURE_VARS["posterior"], shifted=("mu", "theta"))
    mu = groups["posterior"]["mu"]
    change = 100 * (np.exp(mu.sel(posture=["forward", "backward"]) - mu.sel(posture="neutral")) - 1)
    change = change.rename(posture="contrast") + 0 * rng.standard_normal()
    groups["posterior"]["change_pct"] = change.transpose("chain", "draw", "contrast", "parameter")
    groups["posterior_predictive"] = stack(idata.posterior_predictive, list(idata.posterior_predictive.data_vars),
                                           posture_first=True)
    groups["observed_data"] = stack(idata.observed_data, list(idata.observed_data.data_vars))
    groups["constant_data"] = stack(idata.constant_data, POSTURE_VARS["constant_data"])
    thesis = xr.concat([idata.constant_data["prior_mu_loc"] + shift[p] for p in POSTURES], dim=index)
    groups["constant_data"]["thesis_log_value"] = thesis
    groups["log_likelihood"] = idata.log_likelihood
    groups["sample_stats"] = idata.sample_stats
    for ds in groups.values():
        ds.attrs.update(dict(idata.posterior.attrs))
        ds.attrs["posture"] = "all"
    return az.InferenceData(**groups)


@pytest.fixture(scope="session")
def joint_run_file(run_file, tmp_path_factory):
    import arviz as az

    from bayesfoot.inference import write_run

    return write_run(joint_from_single(az.from_netcdf(run_file)), tmp_path_factory.mktemp("runs") / "joint.nc")
