"""The measurement dataset schema of ``shared/design/DATA.md`` and its validation.

A measurement dataset is an :class:`xarray.Dataset` with dimensions
``subject``, ``posture``, ``location`` and ``frequency`` [Hz] (plus
``frequency_am`` [Hz] when it holds an apparent mass). Complex quantities are
stored as real and imaginary parts so that any NetCDF reader opens the file.

:func:`validate` is the one place where a dataset is checked; every loader calls
it, and it raises :class:`bayesfoot.errors.BayesfootError` with one line naming
the file, the variable and the fault.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr

from bayesfoot._reference import thesis
from bayesfoot.errors import BayesfootError

SCHEMA_VERSION = 1
CONVENTIONS = "bayesfoot measurement schema 1 (see docs/data.md)"

POSTURES: tuple[str, ...] = ("neutral", "forward", "backward")
AREAS: tuple[str, ...] = ("heel", "ankle", "midfoot", "forefoot", "toes")


def _markers() -> tuple[tuple[str, ...], dict[str, tuple[str, ...]]]:
    ref = thesis()["markers"]
    return tuple(ref["all"]), {a: tuple(ref[a]) for a in AREAS}


#: The 24 markers of the thesis (Figure 15 / Table 2), in its order.
MARKERS, AREA_MARKERS = _markers()
#: Marker -> area ("" for the markers no area uses: T*P2, M3, L3).
MARKER_AREA: dict[str, str] = {
    m: next((a for a, ms in AREA_MARKERS.items() if m in ms), "") for m in MARKERS
}

DIMS_T = ("subject", "posture", "location", "frequency")
T_VARS = ("transmissibility_re", "transmissibility_im", "coherence")
AM_VARS = ("apparent_mass_re", "apparent_mass_im")
#: Subject coordinates: name -> (units, physical range; NaN allowed where not required).
ANTHROPOMETRY: dict[str, tuple[str, tuple[float, float]]] = {
    "body_mass_kg": ("kg", (20.0, 250.0)),
    "height_cm": ("cm", (100.0, 230.0)),
    "foot_length_cm": ("cm", (15.0, 35.0)),
    "age_years": ("year", (1.0, 120.0)),
}
SEXES = ("F", "M", "")

UNITS = {
    "transmissibility_re": "1",
    "transmissibility_im": "1",
    "coherence": "1",
    "apparent_mass_re": "1",
    "apparent_mass_im": "1",
    "frequency": "Hz",
    "frequency_am": "Hz",
    **{k: v[0] for k, v in ANTHROPOMETRY.items()},
}
LONG_NAMES = {
    "transmissibility_re": "real part of transmissibility, plate velocity to marker velocity",
    "transmissibility_im": "imaginary part of transmissibility, plate velocity to marker velocity",
    "coherence": "ordinary coherence of the H1 estimate",
    "apparent_mass_re": "real part of apparent mass normalised by M/2",
    "apparent_mass_im": "imaginary part of apparent mass normalised by M/2",
}

#: Values within this distance of [0, 1] are rounding, and are clipped.
COHERENCE_TOL = 1e-9


def location_area(location: str) -> str:
    """Area of a location: the marker's area, the area itself, or "" (no area)."""
    if location in AREAS:
        return location
    if location in MARKER_AREA:
        return MARKER_AREA[location]
    raise BayesfootError(
        f"unknown marker {location!r}: expected one of the 24 thesis markers "
        f"({', '.join(MARKERS)}) or an area ({', '.join(AREAS)})"
    )


def build_dataset(
    *,
    transmissibility: np.ndarray,
    coherence: np.ndarray,
    frequency: Sequence[float],
    subjects: Sequence[str],
    postures: Sequence[str],
    locations: Sequence[str],
    anthropometry: Mapping[str, Sequence[Any]],
    apparent_mass: np.ndarray | None = None,
    frequency_am: Sequence[float] | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Assemble a schema dataset from arrays (no validation; see :func:`validate`).

    Args:
        transmissibility: complex array (subject, posture, location, frequency).
        coherence: real array of the same shape, 0-1.
        frequency: transmissibility frequencies [Hz].
        subjects, postures, locations: coordinate labels.
        anthropometry: ``body_mass_kg`` [kg] (required), ``height_cm``,
            ``foot_length_cm``, ``age_years`` (NaN when unknown) and ``sex``
            ("F", "M" or "").
        apparent_mass: complex normalised apparent mass, (posture,
            frequency_am) or (subject, posture, frequency_am); optional.
        frequency_am: apparent-mass frequencies [Hz].
        attrs: dataset attributes; ``synthetic`` defaults to 0 and
            ``conventions`` to the schema's.
    """
    t = np.asarray(transmissibility)
    n_s = len(subjects)
    data_vars: dict[str, Any] = {
        "transmissibility_re": (DIMS_T, np.real(t).astype(np.float64)),
        "transmissibility_im": (DIMS_T, np.imag(t).astype(np.float64)),
        "coherence": (DIMS_T, np.asarray(coherence, dtype=np.float64)),
    }
    coords: dict[str, Any] = {
        "subject": ("subject", np.asarray(subjects, dtype=str)),
        "posture": ("posture", np.asarray(postures, dtype=str)),
        "location": ("location", np.asarray(locations, dtype=str)),
        "frequency": ("frequency", np.asarray(frequency, dtype=np.float64)),
        "area": ("location", np.asarray([location_area(str(x)) for x in locations], dtype=str)),
    }
    for name in ANTHROPOMETRY:
        values = anthropometry.get(name, [np.nan] * n_s)
        coords[name] = ("subject", np.asarray(values, dtype=np.float64))
    coords["sex"] = ("subject", np.asarray(anthropometry.get("sex", [""] * n_s), dtype=str))
    if apparent_mass is not None:
        am = np.asarray(apparent_mass)
        dims_am = ("posture", "frequency_am") if am.ndim == 2 else ("subject", "posture", "frequency_am")
        data_vars["apparent_mass_re"] = (dims_am, np.real(am).astype(np.float64))
        data_vars["apparent_mass_im"] = (dims_am, np.imag(am).astype(np.float64))
        coords["frequency_am"] = ("frequency_am", np.asarray(frequency_am, dtype=np.float64))
    ds = xr.Dataset(data_vars, coords=coords)
    base = {"title": "", "source": "", "synthetic": 0, "conventions": CONVENTIONS,
            "schema_version": SCHEMA_VERSION}
    ds.attrs.update(base)
    ds.attrs.update(dict(attrs or {}))
    return with_metadata(ds)


def with_metadata(ds: xr.Dataset) -> xr.Dataset:
    """Attach ``units`` and ``long_name`` attributes to every schema variable."""
    for name in list(ds.variables):
        if name in UNITS:
            ds[name].attrs["units"] = UNITS[name]
        if name in LONG_NAMES:
            ds[name].attrs["long_name"] = LONG_NAMES[name]
    return ds


def transmissibility(ds: xr.Dataset) -> xr.DataArray:
    """Complex transmissibility (subject, posture, location, frequency)."""
    return ds["transmissibility_re"] + 1j * ds["transmissibility_im"]


def apparent_mass(ds: xr.Dataset) -> xr.DataArray | None:
    """Complex normalised apparent mass, or None when the dataset has none."""
    if "apparent_mass_re" not in ds:
        return None
    return ds["apparent_mass_re"] + 1j * ds["apparent_mass_im"]


def is_synthetic(ds: xr.Dataset) -> bool:
    """True when the dataset says it was simulated (attribute ``synthetic`` = 1)."""
    return int(ds.attrs.get("synthetic", 0)) == 1


# ------------------------------------------------------------------ validation
def _fail(source: str, variable: str, fault: str) -> BayesfootError:
    return BayesfootError(f"{source}: variable '{variable}': {fault}")


def _first_index(ds: xr.Dataset, name: str, mask: np.ndarray) -> str:
    """Human-readable coordinates of the first True entry of ``mask``."""
    pos = np.unravel_index(int(np.flatnonzero(mask.ravel())[0]), mask.shape)
    parts = []
    for dim, i in zip(ds[name].dims, pos, strict=True):
        label = ds[dim].values[i] if dim in ds.coords else i
        if isinstance(label, np.floating | float):
            label = f"{float(label):g} Hz" if dim.startswith("frequency") else f"{float(label):g}"
        parts.append(f"{dim}={label}")
    return ", ".join(parts)


def _check_grid(ds: xr.Dataset, dim: str, source: str) -> None:
    if dim not in ds.coords:
        raise _fail(source, dim, "coordinate missing")
    f = np.asarray(ds[dim].values)
    if f.ndim != 1 or not np.issubdtype(f.dtype, np.number):
        raise _fail(source, dim, "must be a 1-D numeric coordinate [Hz]")
    if f.size < 2:
        raise _fail(source, dim, f"needs at least 2 frequencies, has {f.size}")
    if not np.all(np.isfinite(f)):
        raise _fail(source, dim, "has non-finite frequencies")
    if f[0] <= 0:
        raise _fail(source, dim, f"frequencies must be positive, first is {f[0]:g} Hz")
    bad = np.flatnonzero(np.diff(f) <= 0)
    if bad.size:
        i = int(bad[0])
        raise _fail(source, dim, f"frequencies not strictly increasing: {f[i]:g} Hz then "
                    f"{f[i + 1]:g} Hz at index {i + 1}")


def _check_labels(ds: xr.Dataset, dim: str, source: str, allowed=None, unknown=None) -> None:
    if dim not in ds.coords:
        raise _fail(source, dim, "coordinate missing")
    labels = [str(x) for x in np.asarray(ds[dim].values).ravel()]
    if not labels:
        raise _fail(source, dim, "is empty")
    seen: set[str] = set()
    for x in labels:
        if x in seen:
            raise _fail(source, dim, f"duplicate {dim} {x!r}")
        seen.add(x)
        if not x.strip():
            raise _fail(source, dim, f"empty {dim} label")
    for x in labels:
        if allowed is not None and x not in allowed:
            raise _fail(source, dim, unknown(x))


def _check_values(ds: xr.Dataset, name: str, dims: tuple[str, ...], source: str) -> None:
    if name not in ds.data_vars:
        raise _fail(source, name, "missing")
    if set(ds[name].dims) != set(dims):
        raise _fail(source, name, f"has dimensions {ds[name].dims}, expected {dims}")
    v = np.asarray(ds[name].values)
    if not np.issubdtype(v.dtype, np.floating):
        raise _fail(source, name, f"must be floating point, is {v.dtype}")
    bad = ~np.isfinite(v)
    if bad.any():
        raise _fail(source, name, f"{int(bad.sum())} non-finite value(s) (NaN or inf), first at "
                    f"{_first_index(ds, name, bad)}")


def validate(ds: xr.Dataset, source: str = "<dataset>") -> xr.Dataset:
    """Check ``ds`` against the schema and return it in canonical form.

    Canonical form: data variables transposed to the schema's dimension order,
    the ``area`` coordinate present and consistent, coherence rounding
    (within 1e-9 of [0, 1]) clipped, missing optional anthropometry set to NaN.

    Raises:
        BayesfootError: one line, "SOURCE: variable 'NAME': FAULT".
    """
    for dim in DIMS_T:
        if dim not in ds.dims:
            raise _fail(source, dim, "dimension missing")
    _check_labels(ds, "subject", source)
    _check_labels(ds, "posture", source, set(POSTURES), lambda x: (
        f"unknown posture {x!r}, expected one of {', '.join(POSTURES)}"))
    _check_labels(ds, "location", source, set(MARKERS) | set(AREAS), lambda x: (
        f"unknown marker {x!r}: expected one of the 24 thesis markers or the areas "
        f"{', '.join(AREAS)}"))
    _check_grid(ds, "frequency", source)
    for name in T_VARS:
        _check_values(ds, name, DIMS_T, source)
    ds = ds.transpose(*DIMS_T, ...)
    for name in T_VARS:
        ds[name] = ds[name].transpose(*DIMS_T)

    coh = ds["coherence"].values
    bad = (coh < -COHERENCE_TOL) | (coh > 1 + COHERENCE_TOL)
    if bad.any():
        raise _fail(source, "coherence", f"{int(bad.sum())} value(s) outside [0, 1] "
                    f"(min {coh.min():.4g}, max {coh.max():.4g}), first at "
                    f"{_first_index(ds, 'coherence', bad)}")
    ds["coherence"] = ds["coherence"].clip(0.0, 1.0)

    expected_area = [location_area(str(x)) for x in ds["location"].values]
    if "area" in ds.coords:
        got = [str(x) for x in ds["area"].values]
        for loc, a, e in zip(ds["location"].values, got, expected_area, strict=True):
            if a != e:
                raise _fail(source, "area", f"location {str(loc)!r} is in area {e!r} (thesis "
                            f"Table 2), the file says {a!r}")
    ds = ds.assign_coords(area=("location", np.asarray(expected_area, dtype=str)))

    if "body_mass_kg" not in ds.coords and "body_mass_kg" not in ds.data_vars:
        raise _fail(source, "body_mass_kg", "missing (body mass of every subject is required)")
    for name, (units, (lo, hi)) in ANTHROPOMETRY.items():
        if name not in ds.variables:
            ds = ds.assign_coords({name: ("subject", np.full(ds.sizes["subject"], np.nan))})
        elif name in ds.data_vars:
            ds = ds.set_coords(name)
        if ds[name].dims != ("subject",):
            raise _fail(source, name, f"must have dimension ('subject',), has {ds[name].dims}")
        v = np.asarray(ds[name].values, dtype=np.float64)
        required = name == "body_mass_kg"
        for subj, x in zip(ds["subject"].values, v, strict=True):
            if np.isnan(x) and not required:
                continue
            if not (np.isfinite(x) and lo <= x <= hi):
                raise _fail(source, name, f"subject {subj}: {x:g} {units} is outside the "
                            f"physical range [{lo:g}, {hi:g}] {units}")
    if "sex" not in ds.variables:
        ds = ds.assign_coords(sex=("subject", np.full(ds.sizes["subject"], "", dtype=str)))
    for subj, x in zip(ds["subject"].values, ds["sex"].values, strict=True):
        if str(x) not in SEXES:
            raise _fail(source, "sex", f"subject {subj}: {str(x)!r} is not 'F', 'M' or ''")

    present = [n for n in AM_VARS if n in ds.data_vars]
    if present:
        if len(present) == 1:
            missing = next(n for n in AM_VARS if n not in ds.data_vars)
            raise _fail(source, missing, f"missing (the file has {present[0]})")
        _check_grid(ds, "frequency_am", source)
        dims = ds["apparent_mass_re"].dims
        order = ("subject", "posture", "frequency_am") if "subject" in dims else (
            "posture", "frequency_am")
        for name in AM_VARS:
            _check_values(ds, name, order, source)
            ds[name] = ds[name].transpose(*order)

    ds.attrs.setdefault("synthetic", 0)
    try:
        synthetic = int(ds.attrs["synthetic"])
    except (TypeError, ValueError):
        synthetic = -1
    if synthetic not in (0, 1):
        raise BayesfootError(f"{source}: attribute 'synthetic': must be 0 or 1, is "
                             f"{ds.attrs['synthetic']!r}")
    ds.attrs["synthetic"] = synthetic
    ds.attrs.setdefault("conventions", CONVENTIONS)
    return with_metadata(ds)
