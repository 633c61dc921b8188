"""Reading a run file (ArviZ InferenceData written by ``bayesfoot sample``) for reports.

Everything a report shows comes from the run file alone. Two layouts exist:
single-posture runs, and ``--posture all`` runs whose posture-specific
variables carry a ``posture`` dimension (attr ``posture`` = "all");
:func:`posture_view` selects one posture so the rest of the code sees the
single-posture layout either way.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import NamedTuple

import arviz as az
import numpy as np
import xarray as xr

from bayesfoot.errors import BayesfootError

REQUIRED_GROUPS = ("posterior", "posterior_predictive", "observed_data", "constant_data", "sample_stats")
SAMPLE_DIMS = ("chain", "draw")


def load_run(path: str | os.PathLike) -> az.InferenceData:
    """Open a run file and check it holds what a report needs (one-line error otherwise)."""
    from bayesfoot.inference.run_file import read_run

    path = Path(path)
    idata = read_run(path)
    missing = [g for g in REQUIRED_GROUPS if g not in idata.groups()]
    if missing:
        raise BayesfootError(f"{path}: not a bayesfoot run file, missing group(s) {', '.join(missing)}")
    for var in ("mu", "tau", "theta"):
        if var not in idata.posterior:
            raise BayesfootError(f"{path}: posterior has no variable '{var}' (not a bayesfoot run file?)")
    for var in ("model", "posture", "band_hz"):
        if var not in idata.posterior.attrs:
            raise BayesfootError(f"{path}: posterior attribute '{var}' missing (not a bayesfoot run file?)")
    return idata


def run_attrs(idata: az.InferenceData) -> dict:
    """The run's attributes with JSON fields decoded (band_hz, run_config)."""
    attrs = dict(idata.posterior.attrs)
    attrs["band_hz"] = tuple(json.loads(attrs["band_hz"])) if isinstance(attrs["band_hz"], str) else attrs["band_hz"]
    try:
        attrs["run_config"] = json.loads(attrs.get("run_config", "{}"))
    except json.JSONDecodeError:
        attrs["run_config"] = {}
    attrs["synthetic"] = int(attrs.get("synthetic", 0))
    return attrs


def is_synthetic_run(idata: az.InferenceData) -> bool:
    return bool(int(idata.posterior.attrs.get("synthetic", 0)))


def postures(idata: az.InferenceData) -> list[str]:
    """Postures in the run: the ``posture`` coordinate of a joint run, else the single posture attribute."""
    if "posture" in idata.posterior.dims:
        return [str(p) for p in idata.posterior["posture"].values]
    return [str(idata.posterior.attrs["posture"])]


def is_joint(idata: az.InferenceData) -> bool:
    """True for ``--posture all`` runs (a posture dimension on the posterior)."""
    return "posture" in idata.posterior.dims


class PostureView(NamedTuple):
    """The groups of one posture in the single-posture layout."""

    posture: str
    posterior: xr.Dataset
    predictive: xr.Dataset
    observed: xr.Dataset
    constant: xr.Dataset
    sample_stats: xr.Dataset


def _sel(ds: xr.Dataset, posture: str) -> xr.Dataset:
    return ds.sel(posture=posture) if "posture" in ds.dims else ds


def posture_view(idata: az.InferenceData, posture: str) -> PostureView:
    """Select one posture on every group that has the dimension (single-posture runs pass through)."""
    if posture not in postures(idata):
        raise BayesfootError(f"run has no posture {posture!r} (has {', '.join(postures(idata))})")
    return PostureView(
        posture,
        _sel(idata.posterior, posture),
        _sel(idata.posterior_predictive, posture),
        _sel(idata.observed_data, posture),
        _sel(idata.constant_data, posture),
        idata.sample_stats,
    )


def complex_var(ds: xr.Dataset, name: str) -> xr.DataArray | None:
    """``name_re + 1j·name_im`` as a complex128 DataArray, or None when absent."""
    if f"{name}_re" not in ds or f"{name}_im" not in ds:
        return None
    re = ds[f"{name}_re"].astype(np.float64)
    return re + 1j * ds[f"{name}_im"].astype(np.float64)


def draws(da: xr.DataArray) -> np.ndarray:
    """Values with (chain, draw) flattened to a leading sample axis."""
    other = [d for d in da.dims if d not in SAMPLE_DIMS]
    return da.transpose(*SAMPLE_DIMS, *other).values.reshape((-1,) + tuple(da.sizes[d] for d in other))


def band_index(full: np.ndarray, band: np.ndarray) -> np.ndarray:
    """Indices of the band frequencies inside the full grid (they are a subset of it)."""
    idx = np.clip(np.searchsorted(full, band), 0, len(full) - 1)
    if not np.allclose(full[idx], band, rtol=1e-9, atol=1e-9):
        raise BayesfootError("run file: the band frequencies are not on the predictive frequency grid")
    return idx
