"""Simulated measurement chain: sine sweep, frequency-domain filtering, LDV noise.

The protocol (thesis §2.4): a vertical sine sweep 10-160 Hz lasting 51 s at
30 mm/s peak velocity; marker velocities measured by laser Doppler
vibrometer. Here a record is synthesised as

    y = IFFT( X(f) H(f) + W(f) sqrt(P(f) fs / 2) ),

with X the spectrum of the plate velocity (an exponential sweep with
cosine fades), H the true transmissibility, W the spectrum of unit-variance
white noise and P(f) the one-sided noise PSD [(m/s)^2/Hz]. Filtering in the
frequency domain is exact for a linear system (the record is zero-padded so
that the circular wrap-around of the short impulse responses is negligible).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class SweepConfig(NamedTuple):
    """The simulated excitation and acquisition (defaults: thesis §2.4 protocol)."""

    fs: float = 512.0  # sampling rate [Hz]
    duration_s: float = 51.0  # sweep length [s]
    f0: float = 10.0  # sweep start [Hz]
    f1: float = 160.0  # sweep end [Hz]
    peak_velocity: float = 0.030  # [m/s]
    fade_s: float = 0.2  # cosine fade in/out [s]
    pad_s: float = 1.0  # zero padding after the sweep for the filtering [s]

    @property
    def n_samples(self) -> int:
        return int(round(self.duration_s * self.fs))

    @property
    def n_fft(self) -> int:
        return self.n_samples + int(round(self.pad_s * self.fs))


#: The protocol's sweep and acquisition (the default everywhere).
PROTOCOL = SweepConfig()


def sine_sweep(cfg: SweepConfig = PROTOCOL) -> np.ndarray:
    """Exponential (logarithmic) sine sweep f0 -> f1 [m/s], shape (n_samples,)."""
    t = np.arange(cfg.n_samples) / cfg.fs
    rate = cfg.duration_s / np.log(cfg.f1 / cfg.f0)
    x = cfg.peak_velocity * np.sin(2 * np.pi * cfg.f0 * rate * (np.exp(t / rate) - 1.0))
    n_fade = int(round(cfg.fade_s * cfg.fs))
    if n_fade > 0:
        ramp = 0.5 * (1 - np.cos(np.pi * np.arange(n_fade) / n_fade))
        x[:n_fade] *= ramp
        x[-n_fade:] *= ramp[::-1]
    return x


def sweep_psd(freqs: np.ndarray, cfg: SweepConfig = PROTOCOL) -> np.ndarray:
    """Record-averaged one-sided PSD of the sweep [(m/s)^2/Hz] (stationary-phase estimate).

    An exponential sweep spends ``dt/df = T / (f ln(f1/f0))`` seconds per Hz
    at frequency f, so its energy density is ``A^2/2 * dt/df`` and its PSD
    over the record ``A^2 / (2 f ln(f1/f0))`` inside [f0, f1], 0 outside.
    """
    f = np.asarray(freqs, dtype=np.float64)
    inside = (f >= cfg.f0) & (f <= cfg.f1)
    with np.errstate(divide="ignore"):
        psd = cfg.peak_velocity**2 / (2 * f * np.log(cfg.f1 / cfg.f0))
    return np.where(inside, psd, 0.0)


def fft_freqs(cfg: SweepConfig = PROTOCOL) -> np.ndarray:
    """Frequencies [Hz] of the padded record's real FFT."""
    return np.fft.rfftfreq(cfg.n_fft, 1.0 / cfg.fs)


def interp_complex(f_new: np.ndarray, f: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Linear interpolation of complex ``h`` (..., F) along the last axis (held at the ends)."""
    flat = h.reshape(-1, h.shape[-1])
    out = np.empty((flat.shape[0], f_new.size), dtype=np.complex128)
    for i, row in enumerate(flat):
        out[i] = np.interp(f_new, f, row.real) + 1j * np.interp(f_new, f, row.imag)
    return out.reshape(*h.shape[:-1], f_new.size)


def white_spectrum(rng: np.random.Generator, cfg: SweepConfig = PROTOCOL) -> np.ndarray:
    """Real FFT of ``cfg.n_fft`` samples of unit-variance white Gaussian noise.

    Drawn directly in the frequency domain (same distribution as
    ``np.fft.rfft(rng.standard_normal(n))``): independent complex Gaussians of
    variance n, real at 0 Hz and at the Nyquist frequency.
    """
    n = cfg.n_fft
    k = n // 2 + 1
    z = rng.standard_normal((2, k))
    w = np.sqrt(n / 2.0) * (z[0] + 1j * z[1])
    w[0] = np.sqrt(n) * z[0, 0]
    if n % 2 == 0:
        w[-1] = np.sqrt(n) * z[0, -1]
    return w


def record(
    x_spectrum: np.ndarray,
    h_fft: np.ndarray,
    noise_psd: np.ndarray,
    white: np.ndarray,
    cfg: SweepConfig = PROTOCOL,
) -> np.ndarray:
    """Signals for a plate spectrum through ``h_fft`` plus coloured noise.

    Args:
        x_spectrum: ``np.fft.rfft(x, cfg.n_fft)`` of the plate velocity x [m/s].
        h_fft: transmissibility on :func:`fft_freqs`, (..., n_fft // 2 + 1) complex.
        noise_psd: one-sided output-noise PSD on the same grid [(m/s)^2/Hz].
        white: :func:`white_spectrum` draws, same shape as ``h_fft``.

    Returns:
        (..., n_samples) velocities [m/s].
    """
    spectrum = x_spectrum * h_fft + white * np.sqrt(noise_psd * cfg.fs / 2.0)
    return np.fft.irfft(spectrum, cfg.n_fft, axis=-1)[..., : cfg.n_samples]
