"""The run file: an ArviZ InferenceData of one calibration (posterior, sampler statistics, log-likelihood,
observed and constant data, predictive curves) with its attributes, read and written atomically."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path

import arviz as az
import numpy as np
import xarray as xr

from bayesfoot import __version__
from bayesfoot._files import atomic_write
from bayesfoot.data.schema import is_synthetic
from bayesfoot.errors import BayesfootError
from bayesfoot.inference import am_discrepancy
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.observations import (
    Observations,
)
from bayesfoot.inference.start import SamplerSetup


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


#: posterior variables written to the run file, with their dimensions after (chain, draw)
POSTERIOR_DIMS = {"mu": ["parameter"], "tau": ["parameter"], "omega": ["parameter"],
                  "theta": ["subject", "parameter"], "sigma_t": ["area"], "sigma_am": [],
                  "gain_sd": ["area"], "gain_slope_sd": ["area"],
                  "toe_fr_hz": [], "toe_zeta": [], "toe_fr_sd": [], "toe_zeta_sd": [],
                  "toe_fr_subject_hz": ["subject"], "toe_zeta_subject": ["subject"],
                  am_discrepancy.SITE: ["am_basis_hz", "part"]}


def am_discrepancy_coords(obs: Observations, cfg: RunConfig) -> dict:
    """Coordinates of the apparent-mass discrepancy weights (none without it)."""
    if not cfg.am_discrepancy or obs.am is None:
        return {}
    return {"am_basis_hz": am_discrepancy.basis_centres_hz(obs.freqs_am, cfg.am_discrepancy_basis),
            "part": ["re", "im"]}


def observed_group(obs: Observations, use_am: bool) -> xr.Dataset:
    """Observed band transmissibility (and apparent mass) as real/imaginary parts."""
    coords = {"subject": list(obs.subjects), "area": list(obs.areas), "frequency": obs.freqs,
              "frequency_am": obs.freqs_am}
    observed = complex_parts("transmissibility", obs.t, ["subject", "frequency", "area"], coords, float)
    if use_am:
        am_dims = ["subject", "frequency_am"] if obs.am_per_subject else ["frequency_am"]
        observed |= complex_parts("apparent_mass", obs.am, am_dims, coords, float)
    return xr.Dataset(observed)


def coherence_array(obs: Observations) -> xr.DataArray:
    return xr.DataArray(obs.coherence.astype(np.float32), dims=["subject", "frequency", "area"],
                        coords={"subject": list(obs.subjects), "frequency": obs.freqs, "area": list(obs.areas)})


def pair_arrays(setup: SamplerSetup, per_parameter: Callable) -> dict:
    """The additive pairs as per-parameter arrays: on each pair's stronger element, the weaker one's index
    (``additive_pair_partner``, −1 elsewhere) and a (``additive_pair_a``, averaged over postures; 0 elsewhere)."""
    partner = np.full(len(setup.design_sd), -1)
    weight = np.zeros(len(setup.design_sd))
    for i, j, log_a in setup.pairs:
        partner[setup.varying[i]] = setup.varying[j]
        weight[setup.varying[i]] = np.exp(np.mean(log_a))
    return {"additive_pair_partner": per_parameter(partner), "additive_pair_a": per_parameter(weight)}


def constant_group(obs: Observations, setup: SamplerSetup, names: list[str]) -> xr.Dataset:
    """Inputs a report needs besides the draws: body masses, coherence, priors, random-effect layout."""
    subjects = list(obs.subjects)
    par = {"parameter": names}

    def per_parameter(v):
        return xr.DataArray(np.asarray(v), dims=["parameter"], coords=par)

    out = {
        "body_mass_kg": xr.DataArray(obs.body_mass, dims=["subject"], coords={"subject": subjects}),
        "coherence": coherence_array(obs),
        "prior_mu_loc": per_parameter(setup.prior.loc),
        "prior_mu_scale": per_parameter(setup.prior.scale),
        "prior_tau_scale": per_parameter(setup.prior.tau_scale),
        "design_sd": per_parameter(setup.design_sd),
        "centring": per_parameter(setup.centring),
        "random_effect": per_parameter(np.isin(np.arange(len(names)), setup.varying).astype(int)),
        **pair_arrays(setup, per_parameter),
        "area_fitted": xr.DataArray(setup.area_mask.astype(int), dims=["area"], coords={"area": list(obs.areas)}),
    }
    return xr.Dataset(out)


def run_attributes(cfg: RunConfig, ds: xr.Dataset, source: str, data_sha256: str, timings: dict) -> dict:
    """Attributes stored on every group: configuration, provenance, timings."""
    return {
        "bayesfoot_version": __version__,
        "run_config": cfg.to_json(),
        "model": cfg.model,
        "posture": cfg.posture,
        "band_hz": json.dumps(list(cfg.band_hz)),
        "data_source": str(source),
        "data_sha256": data_sha256,
        "synthetic": int(is_synthetic(ds)),
        "data_title": str(ds.attrs.get("title", "")),
        **{k: round(v, 2) for k, v in timings.items()},
        "predictive_storage": "thinned draws, float32 real/imag parts",
    }


def assemble(posterior: dict, dims: dict, stats: dict, log_lik: np.ndarray, coords: dict, groups: dict,
             attrs: dict) -> az.InferenceData:
    """InferenceData from draws, sampler statistics, per-subject log-likelihood and extra groups."""
    dims = {k: v for k, v in dims.items() if k in posterior} | {"log_lik": ["subject"]}
    idata = az.from_dict(posterior=posterior, sample_stats=stats, log_likelihood={"log_lik": log_lik},
                         coords=coords, dims=dims)
    for name, group in groups.items():
        idata.add_groups({name: group})
    for group in idata.groups():
        idata[group].attrs.update(attrs)
    return idata


def read_run(path: str | os.PathLike) -> az.InferenceData:
    """Open a run file; a missing or unreadable file gets a one-line :class:`BayesfootError`."""
    path = Path(path)
    if not path.is_file():
        raise BayesfootError(f"{path}: run file not found")
    try:
        return az.from_netcdf(str(path))
    except Exception as err:  # noqa: BLE001 - any reader failure means a bad file
        msg = f"{type(err).__name__}: {err}".splitlines()[0][:200]
        raise BayesfootError(f"{path}: cannot be read as an ArviZ run file: {msg}") from None


def write_run(idata: az.InferenceData, path: str | os.PathLike) -> Path:
    """Write the run file atomically (a temporary file renamed into place)."""
    return atomic_write(path, lambda tmp: idata.to_netcdf(str(tmp)))


def complex_parts(name: str, value: np.ndarray, dims: list[str], coords: dict, dtype=np.float32) -> dict:
    """Real and imaginary parts as two DataArrays (NetCDF has no complex type)."""
    value = np.asarray(value)
    coords = {k: v for k, v in coords.items() if k in dims}
    return {
        f"{name}_re": xr.DataArray(value.real.astype(dtype), dims=dims, coords=coords),
        f"{name}_im": xr.DataArray(value.imag.astype(dtype), dims=dims, coords=coords),
    }
