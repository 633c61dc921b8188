"""Human-readable summary of a measurement dataset (``bayesfoot data info``)."""

from __future__ import annotations

import numpy as np
import xarray as xr

from bayesfoot.data.schema import AREAS, is_synthetic

BANNER = "*** SYNTHETIC DATA: simulated by bayesfoot, not measurements of people ***"


def _range(values: np.ndarray, unit: str) -> str:
    v = np.asarray(values, dtype=float)
    step = np.diff(v)
    grid = f"step {step[0]:g} {unit}" if step.size and np.allclose(step, step[0]) else (
        "non-uniform grid")
    return f"{v[0]:g}-{v[-1]:g} {unit}, {v.size} points, {grid}"


def _stat(ds: xr.Dataset, name: str, unit: str) -> str:
    v = np.asarray(ds[name].values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return "unknown"
    sd = f" ± {np.std(v, ddof=1):.4g}" if v.size > 1 else ""
    return f"{np.mean(v):.4g}{sd} {unit} (mean ± SD, range {v.min():.4g}-{v.max():.4g})"


def describe(ds: xr.Dataset, path: str = "") -> str:
    """Multi-line description: dimensions, subjects, postures, grids, areas, synthetic flag."""
    synthetic = is_synthetic(ds)
    lines = []
    if synthetic:
        lines += [BANNER, ""]
    lines.append(f"file:        {path}" if path else "dataset")
    lines.append(f"title:       {ds.attrs.get('title', '')}")
    lines.append(f"synthetic:   {'YES - SYNTHETIC' if synthetic else 'no (measured data)'}")
    for key in ("source", "generator", "seed"):
        if key in ds.attrs and str(ds.attrs[key]) != "":
            lines.append(f"{key + ':':<13}{ds.attrs[key]}")
    lines.append("dimensions:  " + ", ".join(f"{d}={n}" for d, n in ds.sizes.items()))
    subjects = [str(s) for s in ds["subject"].values]
    shown = ", ".join(subjects if len(subjects) <= 8 else [*subjects[:4], "...", *subjects[-2:]])
    sexes = [str(s) for s in ds["sex"].values] if "sex" in ds.coords else []
    counts = ", ".join(f"{s}={sexes.count(s)}" for s in ("F", "M") if s in sexes)
    lines.append(f"subjects:    {len(subjects)} ({shown})" + (f"; {counts}" if counts else ""))
    for name, unit in (("body_mass_kg", "kg"), ("height_cm", "cm"), ("foot_length_cm", "cm"),
                       ("age_years", "years")):
        if name in ds.coords:
            lines.append(f"  {name:<15}{_stat(ds, name, unit)}")
    lines.append("postures:    " + ", ".join(str(p) for p in ds["posture"].values))
    lines.append("transmissibility frequency: " + _range(ds["frequency"].values, "Hz"))
    if "frequency_am" in ds.coords:
        per = "per subject" if "subject" in ds["apparent_mass_re"].dims else "cohort mean"
        lines.append(f"apparent mass frequency:    {_range(ds['frequency_am'].values, 'Hz')} "
                     f"({per}, normalised by M/2)")
    else:
        lines.append("apparent mass:              none")
    locs = [str(x) for x in ds["location"].values]
    areas = [str(x) for x in ds["area"].values]
    lines.append(f"locations:   {len(locs)}")
    for a in AREAS:
        members = [loc for loc, ar in zip(locs, areas, strict=True) if ar == a]
        if members:
            lines.append(f"  {a:<10}{', '.join(members)}")
    other = [loc for loc, ar in zip(locs, areas, strict=True) if ar == ""]
    if other:
        lines.append(f"  {'(no area)':<10}{', '.join(other)}")
    coh = np.asarray(ds["coherence"].values)
    lines.append(f"coherence:   median {np.median(coh):.3f}, min {coh.min():.3f}, "
                 f"{100 * np.mean(coh < 0.5):.1f} % of values below 0.5")
    if synthetic:
        lines += ["", BANNER]
    return "\n".join(lines)
