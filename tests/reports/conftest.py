"""Small run files for report tests: the shared tiny calibration (``tiny_run_file``, tests/shared_runs.py;
labelled SYNTHETIC), and a hand-built ``--posture all`` run following the joint layout (docs: helper brief /
run.py)."""

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from bayesfoot.models import POSTURES


@pytest.fixture(scope="session")
def run_file(tiny_run_file):
    return tiny_run_file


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
