"""Turn a validated measurement dataset into the arrays the likelihood needs."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import xarray as xr

from bayesfoot.data.areas import area_average, select_band
from bayesfoot.data.estimator import dataset_kernel_moments
from bayesfoot.data.schema import apparent_mass, transmissibility
from bayesfoot.errors import BayesfootError


class Observations(NamedTuple):
    """Area-averaged observations of one posture.

    freqs: (F,) [Hz] transmissibility band; t: complex (S, F, A) area transmissibility;
    coherence: (S, F, A); body_mass: (S,) [kg]; freqs_am: (F_am,) [Hz] or empty;
    am: complex (S, F_am) per subject, or (F_am,) cohort mean, or None;
    subjects: subject labels; areas: area names (model output order);
    frf_moments: (2, F) complex first and second moments [Hz, Hz²] of the H1 estimator's kernel at ``freqs``
    (bayesfoot.data.estimator), or None where the data do not give them; bin_hz: the data's bin spacing [Hz].
    """

    freqs: np.ndarray
    t: np.ndarray
    coherence: np.ndarray
    body_mass: np.ndarray
    freqs_am: np.ndarray
    am: np.ndarray | None
    subjects: tuple[str, ...]
    areas: tuple[str, ...]
    frf_moments: np.ndarray | None = None
    bin_hz: float = 1.0

    @property
    def am_per_subject(self) -> bool:
        return self.am is not None and self.am.ndim == 2


def observations_from_dataset(
    ds: xr.Dataset, posture: str, band_hz: tuple[float, float], outputs: tuple[str, ...], source: str = "data",
    stride: int = 1,
) -> Observations:
    """Area-average, cut to the band and select one posture; areas in ``outputs`` order.

    ``stride``: keep every ``stride``-th transmissibility frequency of the band, from its lowest, and every
    ``stride``-th apparent-mass frequency. A Welch (Hann-window) estimate's errors at neighbouring bins are
    correlated (0.45 on the synthetic cohort, 0.03 two bins apart: BENCHMARKS.md §2), which a white-noise
    likelihood would count as independent.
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
        keep = slice(None, None, int(stride))
        am = am_da.transpose(*[d for d in ("subject", "frequency_am") if d in am_da.dims]).values[..., keep]
        freqs_am = areas_ds["frequency_am"].values[keep]
    else:
        am, freqs_am = None, np.zeros(0)
    freqs = areas_ds["frequency"].values.astype(float)
    moments = dataset_kernel_moments(ds, source)
    return Observations(
        freqs=freqs,
        t=np.asarray(t, dtype=complex),
        coherence=np.asarray(coh, dtype=float),
        body_mass=areas_ds["body_mass_kg"].values.astype(float),
        freqs_am=np.asarray(freqs_am, dtype=float),
        am=None if am is None else np.asarray(am, dtype=complex),
        subjects=tuple(str(s) for s in areas_ds["subject"].values),
        areas=tuple(outputs),
        frf_moments=None if moments is None else moments[:, np.searchsorted(f, freqs)],
        bin_hz=float(np.median(np.diff(f))) if f.size > 1 else 1.0,
    )


#: the first frequency the band should start at, in bins above the data's lowest one, where that is the sweep's start
EDGE_BINS = 2


def band_edge_note(band_hz: tuple[float, float], data_freqs: np.ndarray) -> str | None:
    """A note when the band starts within :data:`EDGE_BINS` bins of the data's lowest frequency, which is usually
    where the excitation starts (a sweep's first frequency); None otherwise. On the SYNTHETIC cohort the H1
    estimate there is biased alike in every subject (BENCHMARKS.md §2, "The H1 estimator's bias")."""
    f = np.asarray(data_freqs, dtype=float)
    if f.size < EDGE_BINS + 1 or band_hz[0] >= f[EDGE_BINS] - 1e-9:
        return None
    return (f"note: the band starts at {band_hz[0]:g} Hz, within {EDGE_BINS} bins of the data's lowest frequency "
            f"({f[0]:g} Hz), and the likelihood does not model the H1 estimator there. If the excitation starts "
            f"there (a sweep's first frequency), the estimates may be biased alike in every subject: on the "
            f"synthetic cohort (a sweep from 10 Hz) the first bin's gain is up to 1.9 % high. Give the data's "
            f"frf_moment variables (bayesfoot.data.estimator), or start the band higher (--band {f[EDGE_BINS]:g} "
            f"{band_hz[1]:g}; BENCHMARKS.md section 2)")


def frf_note(frf_correction: bool, obs: Observations, band_hz: tuple[float, float],
             data_freqs: np.ndarray) -> str | None:
    """What the likelihood compares the data with: a line when it models the H1 estimator, else
    :func:`band_edge_note`."""
    if frf_correction and obs.frf_moments is not None:
        m1, m2 = obs.frf_moments[:, 0]
        return (f"H1 estimator: the likelihood compares the data with what the estimator measures of the model "
                f"(kernel moments at {obs.freqs[0]:g} Hz: m1 {m1.real:+.3f} Hz, m2 {m2.real:.3f} Hz^2; "
                f"frf_correction = false compares the FRF itself)")
    return band_edge_note(band_hz, data_freqs)


def band_regressor(freqs: np.ndarray) -> np.ndarray:
    """x_f: the band's frequencies scaled to [−½, ½] (the gain error's drift regressor, 1 + g0 + g1·x_f)."""
    f = np.asarray(freqs, float)
    return (f - f.mean()) / max(np.ptp(f), 1e-12)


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


#: a kernel whose first moment exceeds this many bins is skewed (a sweep's first bins): its stencil takes the data's
#: bin spacing, which the fitted grid's wider spacing cannot resolve there (BENCHMARKS.md §2, "The H1 estimator's bias")
SKEWED_KERNEL_BINS = 0.05


def frf_stencil(freqs: np.ndarray, moments: np.ndarray, step_hz: float,
                bin_hz: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where to evaluate the model, and how to turn it into what the H1 estimator measures at ``freqs``.

    ``moments``: (K, F) central moments 1..K of the kernel (bayesfoot.data.estimator). Each fitted frequency
    gets K + 1 nodes ``step_hz`` apart, centred on it (moved up where the lowest would not be positive), and
    ``bin_hz`` apart instead where its kernel is skewed (|m1| > :data:`SKEWED_KERNEL_BINS` bins). Returns
    ``(nodes, weights)``: nodes (E,) [Hz], the union of all rows' nodes; weights (F, E) complex, K + 1 per row,
    the ones that give the kernel's moments (1, m1, …, mK) on the row's nodes, so that ``weights @ H(nodes)``
    is E[H1] ≈ Σ_n m_n/n! · H⁽ⁿ⁾ to order K, exact for FRFs that are polynomials of degree K.
    """
    f = np.asarray(freqs, dtype=float)
    m = np.asarray(moments)
    order = m.shape[0]
    fine = float(step_hz) if bin_hz is None else float(bin_hz)
    h = np.where(np.abs(m[0]) > SKEWED_KERNEL_BINS * fine, fine, float(step_hz))  # (F,)
    base = np.arange(order + 1) - order // 2
    shifted = f + base[0] * h <= 0
    offsets = (base[None, :] - np.where(shifted, base[0], 0)[:, None]) * h[:, None]  # (F, K + 1)
    local = np.round(f[:, None] + offsets, 9)
    nodes = np.unique(local)
    weights = np.zeros((f.size, nodes.size), dtype=complex)
    for k in range(f.size):
        vander = offsets[k][None, :] ** np.arange(order + 1)[:, None]  # rows: Σ a_j d_j^n for n = 0..K
        weights[k, np.searchsorted(nodes, local[k])] = np.linalg.solve(vander.astype(complex), np.r_[1.0, m[:, k]])
    return nodes, weights
