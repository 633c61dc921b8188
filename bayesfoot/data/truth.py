"""A SYNTHETIC cohort's ground truth: read from its ``truth`` attribute, written beside it, and its noise-free
transmissibility."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from bayesfoot._files import atomic_write
from bayesfoot._jax import float64
from bayesfoot.data.io import load_measurements
from bayesfoot.data.schema import MARKERS
from bayesfoot.data.synthetic import marker_responses, model_responses
from bayesfoot.errors import BayesfootError


def cohort_truth(ds: xr.Dataset) -> dict[str, Any]:
    """The ground truth stored in a synthetic dataset's ``truth`` attribute."""
    if "truth" not in ds.attrs:
        raise BayesfootError("dataset has no 'truth' attribute (not a bayesfoot synthetic cohort)")
    return json.loads(ds.attrs["truth"])


@float64
def true_transmissibility(ds: xr.Dataset, freqs=None) -> xr.DataArray:
    """Noise-free marker transmissibility of a synthetic dataset, from its truth.

    Returns a complex DataArray (subject, posture, location, frequency) on
    ``freqs`` (default: the dataset's grid), for the dataset's markers.
    """
    truth = cohort_truth(ds)
    f = np.asarray(ds["frequency"].values if freqs is None else freqs, dtype=float)
    theta = np.asarray(truth["subject_log_params"])
    postures = truth["postures"]
    t_model = model_responses(theta, truth["body_mass_kg"], postures, f)
    dev = np.asarray(truth["marker_deviation"]["values"])
    fr = np.array([[np.nan if x is None else x for x in row]
                   for row in truth["toe_resonance"]["fr_hz"]])
    zeta = truth["toe_resonance"]["zeta"]
    p2 = truth["toe_resonance"]["p2_fraction"]
    locs = [str(x) for x in ds["location"].values]
    keep = [MARKERS.index(m) for m in locs]
    out = np.stack([np.stack([marker_responses(t_model[s, j], f, dev[s], fr[s], zeta[s], p2)[keep]
                              for j in range(len(postures))]) for s in range(theta.shape[0])])
    return xr.DataArray(out, dims=("subject", "posture", "location", "frequency"),
                        coords={"subject": truth["subjects"], "posture": postures,
                                "location": locs, "frequency": f})


def write_truth(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write the dataset's ground truth as an indented JSON file (atomic)."""
    text = json.dumps(cohort_truth(ds), indent=1, sort_keys=True)
    return atomic_write(path, lambda tmp: tmp.write_text(text + "\n", encoding="utf-8"))


def read_truth(source: str | os.PathLike | xr.Dataset) -> dict[str, Any]:
    """Ground truth from a truth JSON file, a synthetic NetCDF file or a dataset."""
    if isinstance(source, xr.Dataset):
        return cohort_truth(source)
    path = Path(source)
    if path.suffix.lower() == ".json":
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise BayesfootError(f"{path}: cannot be read as a truth JSON file: {err}") from err
    return cohort_truth(load_measurements(path))
