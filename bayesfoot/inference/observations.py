"""Turn a validated measurement dataset into the arrays the likelihood needs."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import xarray as xr

from bayesfoot.data.areas import area_average, select_band
from bayesfoot.data.schema import apparent_mass, transmissibility
from bayesfoot.errors import BayesfootError


class Observations(NamedTuple):
    """Area-averaged observations of one posture.

    freqs: (F,) [Hz] transmissibility band; t: complex (S, F, A) area transmissibility;
    coherence: (S, F, A); body_mass: (S,) [kg]; freqs_am: (F_am,) [Hz] or empty;
    am: complex (S, F_am) per subject, or (F_am,) cohort mean, or None;
    subjects: subject labels; areas: area names (model output order).
    """

    freqs: np.ndarray
    t: np.ndarray
    coherence: np.ndarray
    body_mass: np.ndarray
    freqs_am: np.ndarray
    am: np.ndarray | None
    subjects: tuple[str, ...]
    areas: tuple[str, ...]

    @property
    def am_per_subject(self) -> bool:
        return self.am is not None and self.am.ndim == 2


def observations_from_dataset(
    ds: xr.Dataset, posture: str, band_hz: tuple[float, float], outputs: tuple[str, ...], source: str = "data",
    stride: int = 1,
) -> Observations:
    """Area-average, cut to the band and select one posture; areas in ``outputs`` order.

    ``stride``: keep every ``stride``-th transmissibility frequency of the band, from its lowest. A Welch
    (Hann-window) estimate's errors at neighbouring bins are correlated (0.45 on the synthetic cohort, 0.03
    two bins apart: BENCHMARKS.md §2), which a white-noise likelihood would count as independent.
    """
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise BayesfootError(f"frequency stride must be a whole number >= 1, got {stride!r}")
    postures = [str(p) for p in ds["posture"].values]
    if posture not in postures:
        raise BayesfootError(f"{source}: no data for posture {posture!r}; the file has {', '.join(postures)}")
    f = ds["frequency"].values
    lo, hi = band_hz
    if lo < f[0] - 1e-9 or hi > f[-1] + 1e-9:
        raise BayesfootError(
            f"{source}: band {lo:g}-{hi:g} Hz lies outside the data's frequencies {f[0]:g}-{f[-1]:g} Hz"
        )
    areas_ds = area_average(ds) if not set(map(str, ds["location"].values)) <= set(outputs) else ds
    areas_ds = select_band(areas_ds, lo, hi).sel(posture=posture)
    if stride > 1:
        areas_ds = areas_ds.isel(frequency=slice(None, None, int(stride)))
        if areas_ds.sizes["frequency"] < 2:
            raise BayesfootError(f"{source}: frequency stride {stride} leaves {areas_ds.sizes['frequency']} "
                                 f"frequency of the band {lo:g}-{hi:g} Hz; need at least 2")
    present = [str(a) for a in areas_ds["location"].values]
    missing = [a for a in outputs if a not in present]
    if missing:
        raise BayesfootError(f"{source}: no markers for area(s) {', '.join(missing)}")
    areas_ds = areas_ds.sel(location=list(outputs))
    t = transmissibility(areas_ds).transpose("subject", "frequency", "location").values
    coh = areas_ds["coherence"].transpose("subject", "frequency", "location").values
    am_da = apparent_mass(areas_ds)
    if am_da is not None:
        am = am_da.transpose(*[d for d in ("subject", "frequency_am") if d in am_da.dims]).values
        freqs_am = areas_ds["frequency_am"].values
    else:
        am, freqs_am = None, np.zeros(0)
    return Observations(
        freqs=areas_ds["frequency"].values.astype(float),
        t=np.asarray(t, dtype=complex),
        coherence=np.asarray(coh, dtype=float),
        body_mass=areas_ds["body_mass_kg"].values.astype(float),
        freqs_am=np.asarray(freqs_am, dtype=float),
        am=None if am is None else np.asarray(am, dtype=complex),
        subjects=tuple(str(s) for s in areas_ds["subject"].values),
        areas=tuple(outputs),
    )


#: the first frequency the band should start at, in bins above the data's lowest one, where that is the sweep's start
EDGE_BINS = 2


def band_edge_note(band_hz: tuple[float, float], data_freqs: np.ndarray) -> str | None:
    """A note when the band starts within :data:`EDGE_BINS` bins of the data's lowest frequency, which is usually
    where the excitation starts (a sweep's first frequency); None otherwise. On the SYNTHETIC cohort the H1
    estimate there is biased alike in every subject (BENCHMARKS.md §2, "The sweep's first frequency")."""
    f = np.asarray(data_freqs, dtype=float)
    if f.size < EDGE_BINS + 1 or band_hz[0] >= f[EDGE_BINS] - 1e-9:
        return None
    return (f"note: the band starts at {band_hz[0]:g} Hz, within {EDGE_BINS} bins of the data's lowest frequency "
            f"({f[0]:g} Hz). If the excitation starts there (a sweep's first frequency), the estimates there may be "
            f"biased alike in every subject. On the synthetic cohort (a sweep from 10 Hz) the first bin's gain is up "
            f"to 1.9 % high, and with --toe-resonance-per-subject, starting the band 2 bins up removed the pooled "
            f"c_f's bias (--band {f[EDGE_BINS]:g} {band_hz[1]:g}; BENCHMARKS.md section 2)")


def fitted_area_mask(areas: tuple[str, ...], exclude: tuple[str, ...]) -> np.ndarray:
    """(A,) 1.0 for the areas the likelihood fits, 0.0 for the excluded ones (validated by name)."""
    unknown = [a for a in exclude if a not in areas]
    if unknown:
        raise BayesfootError(f"--exclude-areas: unknown area(s) {', '.join(unknown)}; the model's areas are "
                             f"{', '.join(areas)}")
    mask = np.array([a not in exclude for a in areas], dtype=float)
    if not mask.any():
        raise BayesfootError("--exclude-areas: every area is excluded; at least one must be fitted")
    return mask
