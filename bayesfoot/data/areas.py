"""Area averaging and frequency-band selection of measurement datasets."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from bayesfoot.data.schema import AREAS, T_VARS, location_area, with_metadata
from bayesfoot.errors import BayesfootError


def area_average(ds: xr.Dataset) -> xr.Dataset:
    """Average the markers of each area (thesis Table 2) into one response per area.

    An area's transmissibility is the complex mean of its markers' responses
    (DATA.md); its coherence is the arithmetic mean of the markers' coherences
    (an indicator of data quality, not the coherence of the averaged signal).
    Markers that belong to no area (T*P2, M3, L3) are dropped; an area with
    none of its markers in ``ds`` is left out. A location that already is an
    area is kept as it is. Apparent mass and subject coordinates are carried
    over unchanged. The markers used per area are recorded in the attribute
    ``area_markers`` (JSON).

    Returns:
        Dataset with ``location`` = the areas present, in the order heel,
        ankle, midfoot, forefoot, toes.
    """
    locations = [str(x) for x in ds["location"].values]
    groups = {a: [loc for loc in locations if location_area(loc) == a] for a in AREAS}
    groups = {a: locs for a, locs in groups.items() if locs}
    if not groups:
        raise BayesfootError("area_average: the dataset has no marker that belongs to an area")
    for a, locs in groups.items():
        if a in locs and len(locs) > 1:
            raise BayesfootError(
                f"area_average: location {a!r} is an area and the dataset also has its markers "
                f"{[x for x in locs if x != a]}; keep one or the other"
            )
    parts = {name: [] for name in T_VARS}
    for locs in groups.values():
        sub = ds[list(T_VARS)].sel(location=locs)
        for name in T_VARS:
            parts[name].append(sub[name].mean("location"))
    areas = list(groups)
    out = ds.drop_dims("location")
    for name in T_VARS:
        da = xr.concat(parts[name], dim="location").transpose(
            "subject", "posture", "location", "frequency")
        out[name] = da.assign_coords(location=areas)
    out = out.assign_coords(area=("location", np.asarray(areas, dtype=str)))
    out.attrs["area_markers"] = json.dumps(groups)
    return with_metadata(out)


def select_band(ds: xr.Dataset, fmin: float, fmax: float) -> xr.Dataset:
    """Keep the transmissibility frequencies in [fmin, fmax] Hz (inclusive).

    The apparent mass (its own ``frequency_am`` grid) is not cut. The band
    is recorded in the attribute ``band_hz``.
    """
    if not (np.isfinite(fmin) and np.isfinite(fmax) and 0 <= fmin < fmax):
        raise BayesfootError(f"select_band: need 0 <= fmin < fmax, got fmin={fmin}, fmax={fmax}")
    f = ds["frequency"].values
    keep = (f >= fmin) & (f <= fmax)
    if keep.sum() < 2:
        raise BayesfootError(
            f"select_band: band [{fmin:g}, {fmax:g}] Hz holds {int(keep.sum())} of the "
            f"dataset's frequencies ({f[0]:g}-{f[-1]:g} Hz); need at least 2"
        )
    out = ds.isel(frequency=np.flatnonzero(keep))
    out.attrs["band_hz"] = [float(fmin), float(fmax)]
    return out
