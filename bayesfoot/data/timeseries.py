"""Raw time series (plate and marker signals) -> H1 transmissibility in the schema.

A recording is one subject in one posture: a plate signal and one or more
marker velocities sampled at a common rate. Accepted files:

- CSV with a header: ``time`` (or ``time_s``) [s], ``plate_velocity`` [m/s]
  or ``plate_acceleration`` [m/s^2], and one column per marker named as in
  the thesis (H1, M4, ..., T5P1) or per area (heel, ..., toes).
- NPZ with the same names as arrays, ``fs`` [Hz] in place of ``time`` allowed.
- NetCDF with the same names as variables over a ``time`` dimension (or an
  ``fs`` attribute).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

from bayesfoot.data.estimator import kernel_moments, with_kernel_moments
from bayesfoot.data.frf import DEFAULT_OVERLAP, h1_frf
from bayesfoot.data.importers import anthropometry_columns, numeric_column, read_csv
from bayesfoot.data.io import open_netcdf
from bayesfoot.data.schema import AREAS, MARKERS, build_dataset, validate
from bayesfoot.errors import BayesfootError

PLATE_COLUMNS = {"plate_velocity": "velocity", "plate_acceleration": "acceleration"}
TIME_COLUMNS = ("time", "time_s")


class Recording(NamedTuple):
    """One sweep: plate signal and marker velocities at a common rate."""

    fs: float  # [Hz]
    plate: np.ndarray  # (N,)
    plate_kind: str  # "velocity" or "acceleration"
    responses: dict[str, np.ndarray]  # location -> (N,) velocity [m/s]
    source: str


def _fs_from_time(t: np.ndarray, source: str) -> float:
    if t.size < 2:
        raise BayesfootError(f"{source}: variable 'time': needs at least 2 samples")
    dt = np.diff(t)
    step = float(np.median(dt))
    if not step > 0 or np.any(np.abs(dt - step) > 1e-3 * step):
        raise BayesfootError(
            f"{source}: variable 'time': samples must be uniformly spaced and increasing "
            f"(steps from {dt.min():.6g} to {dt.max():.6g} s)")
    return float((t.size - 1) / (t[-1] - t[0]))


def _from_arrays(arrays: Mapping[str, Any], fs: float | None, source: str) -> Recording:
    plates = [c for c in PLATE_COLUMNS if c in arrays]
    if len(plates) != 1:
        raise BayesfootError(
            f"{source}: variable 'plate_velocity'/'plate_acceleration': need exactly one of "
            f"them, found {plates or 'neither'}")
    names = [k for k in arrays if k not in PLATE_COLUMNS and k not in TIME_COLUMNS and k != "fs"]
    for k in names:
        if k not in MARKERS and k not in AREAS:
            raise BayesfootError(
                f"{source}: variable {k!r}: unknown marker (expected a thesis marker name such "
                "as H1, M4, T1P1, or an area name)")
    if not names:
        raise BayesfootError(f"{source}: no marker signals (columns named H1, M4, ..., T5P1)")
    signals = {}
    for k in [plates[0], *names]:
        v = np.asarray(arrays[k], dtype=np.float64).ravel()
        if not np.all(np.isfinite(v)):
            raise BayesfootError(f"{source}: variable {k!r}: has non-finite samples")
        signals[k] = v
    n = signals[plates[0]].size
    for k, v in signals.items():
        if v.size != n:
            raise BayesfootError(f"{source}: variable {k!r}: {v.size} samples, the plate has {n}")
    time = next((arrays[c] for c in TIME_COLUMNS if c in arrays), None)
    if time is not None:
        fs = _fs_from_time(np.asarray(time, dtype=np.float64).ravel(), source)
    if fs is None:
        raise BayesfootError(f"{source}: variable 'time': missing (give a time column or fs)")
    return Recording(float(fs), signals[plates[0]], PLATE_COLUMNS[plates[0]],
                     {k: signals[k] for k in names}, source)


def read_recording(path: str | os.PathLike, fs: float | None = None) -> Recording:
    """Read one recording from CSV, NPZ or NetCDF (see module docstring)."""
    path = Path(path)
    source = str(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        df = read_csv(path, ())
        return _from_arrays({c: numeric_column(df, c, path) for c in df.columns}, fs, source)
    if suffix == ".npz":
        if not path.is_file():
            raise BayesfootError(f"{source}: file not found")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as err:  # noqa: BLE001 - any reader failure is a bad file
            raise BayesfootError(f"{source}: cannot be read as NPZ: {err}") from err
        if "fs" in arrays:
            fs = float(arrays["fs"])
        return _from_arrays(arrays, fs, source)
    if suffix in (".nc", ".nc4", ".h5", ".cdf"):
        ds = open_netcdf(path)
        arrays = {k: ds[k].values for k in ds.variables}
        fs = float(ds.attrs["fs"]) if "fs" in ds.attrs else fs
        return _from_arrays(arrays, fs, source)
    raise BayesfootError(f"{source}: unknown time-series format {suffix!r} (use .csv, .npz, .nc)")


def frf_measurements(
    recordings: Sequence[tuple[Recording, str, str]],
    subjects: Mapping[str, Mapping[str, Any]],
    *,
    freqs: np.ndarray,
    resolution_hz: float = 1.0,
    overlap: float = DEFAULT_OVERLAP,
    window: str = "hann",
    title: str = "",
) -> xr.Dataset:
    """H1 transmissibility and coherence for (recording, subject, posture) triples.

    With velocity plates the dataset also gets the H1 kernel's moments (bayesfoot.data.estimator), the mean
    over the recordings, so that a calibration can compare the data with what the estimator measures.

    Every subject x posture pair present must have one recording, all with
    the same markers. ``subjects`` maps subject id to its anthropometry
    (``body_mass_kg`` required; see :func:`bayesfoot.data.importers.read_subjects_csv`).
    """
    if not recordings:
        raise BayesfootError("no recordings given")
    subj_ids = list(dict.fromkeys(s for _, s, _ in recordings))
    postures = list(dict.fromkeys(p for _, _, p in recordings))
    locations = list(recordings[0][0].responses)
    freqs = np.asarray(freqs, dtype=np.float64)
    t = np.full((len(subj_ids), len(postures), len(locations), freqs.size), np.nan, complex)
    coh = np.full(t.shape, np.nan)
    seen = set()
    moments = []  # the H1 kernel's moments of each velocity-plate recording
    for rec, subject, posture in recordings:
        if (subject, posture) in seen:
            raise BayesfootError(f"{rec.source}: second recording for subject {subject!r}, "
                                 f"posture {posture!r}")
        seen.add((subject, posture))
        if list(rec.responses) != locations:
            raise BayesfootError(
                f"{rec.source}: markers {list(rec.responses)} differ from "
                f"{recordings[0][0].source}'s {locations}")
        try:
            est = h1_frf(rec.plate, np.stack([rec.responses[k] for k in locations]), rec.fs,
                         resolution_hz=resolution_hz, overlap=overlap, window=window,
                         input_kind=rec.plate_kind, freqs=freqs)
        except BayesfootError as err:
            raise BayesfootError(f"{rec.source}: {err}") from err
        i, j = subj_ids.index(subject), postures.index(posture)
        t[i, j], coh[i, j] = est.h, est.coherence
        if rec.plate_kind == "velocity":
            moments.append(kernel_moments(rec.plate, rec.fs, freqs, resolution_hz=resolution_hz, overlap=overlap,
                                          window=window))
    missing = [(s, p) for s in subj_ids for p in postures if (s, p) not in seen]
    if missing:
        raise BayesfootError(f"no recording for subject {missing[0][0]!r}, posture "
                             f"{missing[0][1]!r} (every subject needs every posture listed)")
    rec0 = recordings[0][0]
    ds = build_dataset(
        transmissibility=t, coherence=coh, frequency=freqs, subjects=subj_ids,
        postures=postures, locations=locations,
        anthropometry=anthropometry_columns(dict(subjects), subj_ids, rec0.source),
        attrs={
            "title": title or "H1 transmissibility estimated from time series",
            "source": "; ".join(sorted({r.source for r, _, _ in recordings})),
            "synthetic": 0,
            "generator": "bayesfoot.data.frf_measurements",
            "frf_estimator": "H1 = Sxy/Sxx, ordinary coherence",
            "frf_welch": (f"window={window}, resolution={resolution_hz:g} Hz, "
                          f"overlap={overlap:g}, detrend=constant"),
        },
    )
    if len(moments) == len(recordings):  # not for an acceleration plate, whose integration changes the kernel
        ds = with_kernel_moments(ds, np.mean(moments, axis=0))
    return validate(ds, source=rec0.source)
