"""H1 frequency-response estimation from time series (Welch averaging).

For input x (plate velocity) and output y (marker velocity) the H1 estimator
and the ordinary coherence are

    H1(f) = S_xy(f) / S_xx(f),    gamma^2(f) = |S_xy(f)|^2 / (S_xx(f) S_yy(f)),

with the auto- and cross-spectral densities estimated by Welch's method
(:func:`welch_spectra`, the estimates of :func:`scipy.signal.csd` and
:func:`scipy.signal.welch`; ``S_xy = E[conj(X) Y]``).
H1 is unbiased by noise on the output; noise on the output lowers the
coherence. Defaults: Hann window, segments of ``fs / resolution_hz`` samples
(1 Hz resolution), 75 % overlap, constant detrend. The overlap is 75 % rather
than the usual 50 % because the excitation is a sweep: with a Hann window only
75 % overlap weights every instant of the record equally (the squared windows
add to a constant), so every frequency of the sweep counts the same; at 50 %
the weight ripples with the segment position and H1 near a resonance is off by
a few per cent.

When the plate signal is an acceleration, it is integrated to velocity in
the frequency domain, V = A / (i 2 pi f); that multiplies H1 by i 2 pi f and
leaves the coherence unchanged.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bayesfoot.errors import BayesfootError

INPUT_KINDS = ("velocity", "acceleration")
DEFAULT_OVERLAP = 0.75


class FRFEstimate(NamedTuple):
    """H1 estimate on a frequency grid."""

    frequency: np.ndarray  # (F,) [Hz]
    h: np.ndarray  # (..., F) complex, output velocity / plate velocity
    coherence: np.ndarray  # (..., F) in [0, 1]


class WelchSettings(NamedTuple):
    """Welch averaging: window name, segment length and overlap [samples]."""

    window: str
    nperseg: int
    noverlap: int


def welch_settings(
    fs: float, n_samples: int, *, resolution_hz: float = 1.0, overlap: float = DEFAULT_OVERLAP,
    window: str = "hann",
) -> WelchSettings:
    """Segment length ``round(fs / resolution_hz)`` samples with ``overlap`` (fraction)."""
    if not (fs > 0 and np.isfinite(fs)):
        raise BayesfootError(f"sampling rate must be positive, got {fs}")
    if not resolution_hz > 0:
        raise BayesfootError(f"frequency resolution must be positive, got {resolution_hz} Hz")
    if not 0 <= overlap < 1:
        raise BayesfootError(f"overlap must be in [0, 1), got {overlap}")
    nperseg = int(round(fs / resolution_hz))
    if nperseg < 8:
        raise BayesfootError(
            f"resolution {resolution_hz} Hz at {fs} Hz sampling gives {nperseg} samples per "
            "segment; need at least 8")
    if nperseg > n_samples:
        raise BayesfootError(
            f"resolution {resolution_hz} Hz needs segments of {nperseg} samples but the record "
            f"has only {n_samples} ({n_samples / fs:.3g} s)")
    return WelchSettings(window, nperseg, int(round(overlap * nperseg)))


def welch_spectra(x: np.ndarray, y: np.ndarray, fs: float, s: WelchSettings):
    """One-sided Welch densities (f, S_xx, S_yy, S_xy) of ``x`` (N,) and ``y`` (..., N).

    Same estimates as :func:`scipy.signal.welch` / :func:`scipy.signal.csd`
    (density scaling, constant detrend, mean over segments; a test checks
    this), computed with one FFT per signal and segment instead of three.
    """
    from scipy.signal import get_window  # scipy.signal is slow to import; only needed here

    step = s.nperseg - s.noverlap
    try:
        win = get_window(s.window, s.nperseg)
    except ValueError as err:
        raise BayesfootError(f"unknown Welch window {s.window!r}: {err}") from err
    scale = 1.0 / (fs * np.sum(win**2))

    def spectra(v: np.ndarray) -> np.ndarray:
        seg = np.lib.stride_tricks.sliding_window_view(v, s.nperseg, axis=-1)[..., ::step, :]
        seg = seg - seg.mean(axis=-1, keepdims=True)
        return np.fft.rfft(seg * win, axis=-1)

    fx, fy = spectra(x), spectra(y)
    one_sided = np.full(fx.shape[-1], 2.0)
    one_sided[0] = 1.0
    if s.nperseg % 2 == 0:
        one_sided[-1] = 1.0
    w = scale * one_sided
    sxx = np.mean(np.abs(fx) ** 2, axis=-2) * w
    syy = np.mean(np.abs(fy) ** 2, axis=-2) * w
    sxy = np.mean(np.conj(fx) * fy, axis=-2) * w
    return np.fft.rfftfreq(s.nperseg, 1.0 / fs), sxx, syy, sxy


def h1_frf(
    x: np.ndarray,
    y: np.ndarray,
    fs: float,
    *,
    resolution_hz: float = 1.0,
    overlap: float = DEFAULT_OVERLAP,
    window: str = "hann",
    input_kind: str = "velocity",
    freqs: np.ndarray | None = None,
) -> FRFEstimate:
    """H1 transmissibility and coherence of outputs ``y`` against input ``x``.

    Args:
        x: plate signal, shape (N,) (velocity [m/s] or acceleration [m/s^2]).
        y: marker velocities [m/s], shape (..., N).
        fs: sampling rate [Hz].
        resolution_hz: Welch frequency resolution [Hz] (segment = fs/resolution samples).
        overlap: segment overlap as a fraction of the segment.
        window: window name for :func:`scipy.signal.get_window` (default Hann).
        input_kind: "velocity" or "acceleration" (integrated in the frequency domain).
        freqs: output grid [Hz], within (0, fs/2]; the estimate is interpolated
            linearly (real, imaginary part and coherence) where the grid is not
            a Welch bin. Default: every Welch bin above 0 Hz.

    Returns:
        FRFEstimate(frequency, h (..., F) complex, coherence (..., F)).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 1:
        raise BayesfootError(f"plate signal must be 1-D, has shape {x.shape}")
    if y.shape[-1] != x.shape[0]:
        raise BayesfootError(
            f"response signals have {y.shape[-1]} samples, the plate signal {x.shape[0]}")
    if input_kind not in INPUT_KINDS:
        raise BayesfootError(f"input kind must be one of {INPUT_KINDS}, got {input_kind!r}")
    for name, v in (("plate", x), ("response", y)):
        if not np.all(np.isfinite(v)):
            raise BayesfootError(f"{name} signal has non-finite samples")
    s = welch_settings(fs, x.shape[0], resolution_hz=resolution_hz, overlap=overlap,
                       window=window)
    f, sxx, syy, sxy = welch_spectra(x, y, fs, s)
    keep = f > 0
    f, sxx, syy, sxy = f[keep], sxx[keep], syy[..., keep], sxy[..., keep]
    if np.any(sxx <= 0):
        raise BayesfootError("plate signal has no power at some frequencies; cannot form H1")
    h = sxy / sxx
    with np.errstate(invalid="ignore", divide="ignore"):
        coh = np.where(syy > 0, np.abs(sxy) ** 2 / (sxx * syy), 0.0)
    coh = np.clip(coh, 0.0, 1.0)
    if input_kind == "acceleration":
        h = h * (2j * np.pi * f)
    if freqs is None:
        return FRFEstimate(f, h, coh)
    grid = np.asarray(freqs, dtype=np.float64)
    if grid.ndim != 1 or grid.size == 0 or np.any(np.diff(grid) <= 0):
        raise BayesfootError("output frequency grid must be 1-D and strictly increasing")
    if grid[0] < f[0] - 1e-9 or grid[-1] > f[-1] + 1e-9:
        raise BayesfootError(
            f"output frequencies {grid[0]:g}-{grid[-1]:g} Hz lie outside the estimate's "
            f"{f[0]:g}-{f[-1]:g} Hz (sampling at {fs:g} Hz, resolution {resolution_hz:g} Hz)")
    return FRFEstimate(grid, _interp(grid, f, h), np.clip(_interp(grid, f, coh), 0.0, 1.0))


def _interp(grid: np.ndarray, f: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Linear interpolation along the last axis; exact at grid points that are bins."""
    idx = np.clip(np.searchsorted(f, grid) - 1, 0, f.size - 2)
    w = np.clip((grid - f[idx]) / (f[idx + 1] - f[idx]), 0.0, 1.0)
    return v[..., idx] * (1.0 - w) + v[..., idx + 1] * w
