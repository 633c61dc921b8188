"""What an H1 estimate measures: the FRF seen through the estimator's frequency kernel.

For noise-free records a Welch H1 estimate is linear in the system's FRF H:
``H1(f_k) = ∫ K_k(f) H(f) df`` with ``∫ K_k = 1``. The kernel K_k is set by the window, the segment length
and the excitation's spectrum over the segments. Expanding H about f_k to second order gives

    E[H1(f_k)] ≈ H(f_k) + m1_k H'(f_k) + m2_k / 2 · H''(f_k),   m_n,k = ∫ K_k(f) (f − f_k)^n df,

and, H1 being linear in H, the moments are the H1 estimates of the two "systems" f and f² from the
excitation record alone: ``m1 = Ĥ_f − f_k`` and ``m2 = Ĥ_f² − 2 f_k Ĥ_f + f_k²``. Inside a sweep's range a
Hann window gives m2 ≈ 1/3 of a bin² (its power kernel's variance) and m1 ≈ m2 · d ln S_xx/df. At the
sweep's first bin the kernel is one-sided: on the synthetic protocol m1 = +0.59 Hz at 10 Hz, where the
estimate's gain is up to 1.9 % above the FRF for every subject alike (BENCHMARKS.md §2).

:func:`kernel_moments` computes the moments for any plate-velocity record; :func:`dataset_kernel_moments`
reads them for a measurement dataset: from its ``frf_moment{1,2}_{re,im}`` variables when present, else, for
a bayesfoot SYNTHETIC cohort, from the sweep and Welch settings recorded in its ``config`` attribute.
"""

from __future__ import annotations

import json
from functools import lru_cache
from math import comb

import numpy as np
import xarray as xr

from bayesfoot.data import sweep as sw
from bayesfoot.data.frf import DEFAULT_OVERLAP, h1_frf
from bayesfoot.errors import BayesfootError

#: dataset variables holding the moments, (frequency,) each
MOMENT_VARIABLES = ("frf_moment1_re", "frf_moment1_im", "frf_moment2_re", "frf_moment2_im")


def kernel_moments(
    x: np.ndarray, fs: float, freqs: np.ndarray, *, order: int = 2, resolution_hz: float = 1.0,
    overlap: float = DEFAULT_OVERLAP, window: str = "hann", pad_samples: int | None = None,
) -> np.ndarray:
    """Central moments 1..``order`` of the H1 estimator's kernel about each of ``freqs``: (order, F) complex [Hz^n].

    ``x``: the plate velocity record [m/s], (N,). The systems f, f², … are applied in the frequency domain to
    the record padded by ``pad_samples`` zeros (default: one segment), so the filtered records are the
    linear, not circular, convolutions over the record; their H1 estimates are the raw moments E[f^j].
    """
    x = np.asarray(x, dtype=np.float64)
    f_k = np.asarray(freqs, dtype=np.float64)
    n = x.shape[0]
    pad = int(round(fs / resolution_hz)) if pad_samples is None else int(pad_samples)
    n_fft = n + pad
    spectrum = np.fft.rfft(x, n_fft)
    f_fft = np.fft.rfftfreq(n_fft, 1.0 / fs)
    y = np.stack([np.fft.irfft(spectrum * f_fft**j, n_fft)[:n] for j in range(1, order + 1)])
    raw = np.concatenate([np.ones((1, f_k.size)), h1_frf(x, y, fs, resolution_hz=resolution_hz, overlap=overlap,
                                                        window=window, freqs=f_k).h])  # E[f^j], j = 0..order
    return np.stack([sum(comb(k, j) * raw[j] * (-f_k) ** (k - j) for j in range(k + 1))
                     for k in range(1, order + 1)])


@lru_cache(maxsize=8)
def _protocol_moments(sweep: tuple[float, ...], resolution_hz: float, overlap: float, window: str,
                      freqs: tuple[float, ...]) -> np.ndarray:
    cfg = sw.SweepConfig(*sweep)
    return kernel_moments(sw.sine_sweep(cfg), cfg.fs, np.asarray(freqs), resolution_hz=resolution_hz,
                          overlap=overlap, window=window, pad_samples=cfg.n_fft - cfg.n_samples)


def _synthetic_moments(ds: xr.Dataset, freqs: np.ndarray) -> np.ndarray | None:
    try:
        cfg = json.loads(ds.attrs["config"])
        key = (tuple(float(v) for v in cfg["sweep"]), float(cfg["welch_resolution_hz"]),
               float(cfg["welch_overlap"]), str(cfg["welch_window"]))
    except (KeyError, TypeError, ValueError):
        return None
    return _protocol_moments(*key, tuple(float(f) for f in freqs)).copy()


def dataset_kernel_moments(ds: xr.Dataset, source: str = "data") -> np.ndarray | None:
    """The H1 kernel's moments (2, F) complex on ``ds``'s frequency grid, or None where the data do not say.

    From the variables :data:`MOMENT_VARIABLES` when the dataset has them (all four), else from a bayesfoot
    SYNTHETIC cohort's recorded sweep and Welch settings; None for other data (e.g. the SBC's simulated sets,
    whose noise is added to the FRF itself, or data whose estimator is unknown).
    """
    present = [v for v in MOMENT_VARIABLES if v in ds]
    if present:
        if len(present) < len(MOMENT_VARIABLES):
            missing = sorted(set(MOMENT_VARIABLES) - set(present))
            raise BayesfootError(f"{source}: has {', '.join(present)} but not {', '.join(missing)}")
        m = np.stack([ds[f"frf_moment{j}_re"].values + 1j * ds[f"frf_moment{j}_im"].values for j in (1, 2)])
        if m.shape != (2, ds.sizes["frequency"]) or not np.all(np.isfinite(m)):
            raise BayesfootError(f"{source}: frf_moment variables must be finite and over 'frequency' only")
        return m
    if not int(ds.attrs.get("synthetic", 0)):
        return None
    return _synthetic_moments(ds, ds["frequency"].values.astype(float))


def with_kernel_moments(ds: xr.Dataset, moments: np.ndarray) -> xr.Dataset:
    """``ds`` with the (2, F) complex kernel moments as its :data:`MOMENT_VARIABLES` over ``frequency``."""
    m = np.asarray(moments)
    if m.shape != (2, ds.sizes["frequency"]):
        raise BayesfootError(f"kernel moments must have shape (2, {ds.sizes['frequency']}), got {m.shape}")
    out = ds.copy()
    for j, units in ((1, "Hz"), (2, "Hz^2")):
        for part, values in (("re", m[j - 1].real), ("im", m[j - 1].imag)):
            out[f"frf_moment{j}_{part}"] = xr.DataArray(
                values, dims=["frequency"],
                attrs={"units": units, "long_name": f"H1 estimator kernel's central moment {j} ({part} part)"})
    return out
