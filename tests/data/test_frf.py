"""H1 estimator: recovers a known FRF, and its coherence falls where noise was added."""

import numpy as np
import pytest
from scipy import signal

from bayesfoot.data import h1_frf
from bayesfoot.data.sweep import SweepConfig, sine_sweep
from bayesfoot.errors import BayesfootError

FS = 4096.0
SWEEP = SweepConfig(fs=FS)  # the protocol: 51 s, 10-160 Hz
# single-d.o.f. base-excited system: m y'' + c (y' - u') + k (y - u) = 0
# (damping 0.1: half-power bandwidth 12 Hz, so the Welch resolution bias, about
# (resolution / bandwidth)^2, stays below 1 % at 1 Hz resolution)
M, FN, ZETA = 1.0, 60.0, 0.10
K = M * (2 * np.pi * FN) ** 2
C = 2 * ZETA * np.sqrt(K * M)
NOISE_BAND = (100.0, 120.0)
# Tolerances of the check, stated: at 15-150 Hz outside the noise band, the H1
# magnitude is within 2 % and the phase within 0.02 rad of the exact FRF.
MAG_TOL, PHASE_TOL = 0.02, 0.02


def sdof(f):
    s = 2j * np.pi * f
    return (C * s + K) / (M * s**2 + C * s + K)


@pytest.fixture(scope="module")
def records():
    """Plate velocity, clean response (time-domain simulation), and the noisy response."""
    x = sine_sweep(SWEEP)
    t = np.arange(x.size) / FS
    _, y, _ = signal.lsim(([C, K], [M, C, K]), x, t)
    rng = np.random.default_rng(1)
    white = 2e-5 * rng.standard_normal(x.size)
    sos = signal.butter(6, NOISE_BAND, btype="bandpass", fs=FS, output="sos")
    band = 3e-2 * signal.sosfilt(sos, rng.standard_normal(x.size))
    return x, y, y + white + band


def test_h1_recovers_sdof_frf(records):
    x, _, y = records
    est = h1_frf(x, y, FS)
    f = est.frequency
    sel = (f >= 15) & (f <= 150) & ((f < NOISE_BAND[0] - 5) | (f > NOISE_BAND[1] + 5))
    exact = sdof(est.frequency[sel])
    ratio = est.h[sel] / exact
    assert np.max(np.abs(np.abs(ratio) - 1)) < MAG_TOL
    assert np.max(np.abs(np.angle(ratio))) < PHASE_TOL
    assert np.min(est.coherence[sel]) > 0.95
    # the resonance is where it should be
    assert abs(f[sel][np.argmax(np.abs(est.h[sel]))] - FN * np.sqrt(1 - 2 * ZETA**2)) <= 1.5


def test_coherence_falls_where_noise_was_added(records):
    x, _, y = records
    est = h1_frf(x, y, FS)
    f = est.frequency
    in_band = (f >= NOISE_BAND[0] + 3) & (f <= NOISE_BAND[1] - 3)
    clean = (f >= 20) & (f <= 90)
    assert np.median(est.coherence[in_band]) < 0.6
    assert np.median(est.coherence[clean]) > 0.98


def test_noise_free_response_has_unit_coherence(records):
    x, y, _ = records
    est = h1_frf(x, y, FS, freqs=np.arange(15.0, 150.0, 1.0))
    # below 1 only by the sweep's non-stationarity within a segment near the resonance
    assert np.min(est.coherence) > 0.99


def test_acceleration_input_is_integrated(records):
    x, _, y = records
    n = x.size
    acc = np.fft.irfft(np.fft.rfft(x) * 2j * np.pi * np.fft.rfftfreq(n, 1 / FS), n)
    grid = np.arange(15.0, 150.0, 1.0)
    v = h1_frf(x, y, FS, freqs=grid)
    a = h1_frf(acc, y, FS, freqs=grid, input_kind="acceleration")
    np.testing.assert_allclose(a.h, v.h, rtol=5e-3)
    np.testing.assert_allclose(a.coherence, v.coherence, atol=5e-3)


def test_grid_on_bins_is_exact_and_between_bins_interpolates(records):
    x, _, y = records
    full = h1_frf(x, y, FS)
    on = h1_frf(x, y, FS, freqs=np.array([20.0, 21.0, 40.0]))
    np.testing.assert_array_equal(on.h, full.h[[19, 20, 39]])
    mid = h1_frf(x, y, FS, freqs=np.array([20.5]))
    np.testing.assert_allclose(mid.h, 0.5 * (full.h[19] + full.h[20]))


def test_settings_change_resolution(records):
    x, _, y = records
    est = h1_frf(x, y, FS, resolution_hz=0.5, overlap=0.75, window="hamming")
    assert np.isclose(est.frequency[1] - est.frequency[0], 0.5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"y": np.zeros(10)}, "samples"),
        ({"input_kind": "displacement"}, "input kind"),
        ({"resolution_hz": 0.01}, "needs segments"),
        ({"overlap": 1.0}, "overlap"),
        ({"freqs": np.array([10.0, 3000.0])}, "outside"),
        ({"freqs": np.array([20.0, 10.0])}, "strictly increasing"),
        ({"window": "nonsense"}, "unknown Welch window"),
    ],
)
def test_bad_arguments(records, kwargs, match):
    x, _, y = records
    args = {"x": x, "y": y, "fs": FS} | kwargs
    with pytest.raises(BayesfootError, match=match):
        h1_frf(args.pop("x"), args.pop("y"), args.pop("fs"), **args)


def test_non_finite_samples(records):
    x, _, y = records
    y = y.copy()
    y[100] = np.nan
    with pytest.raises(BayesfootError, match="non-finite"):
        h1_frf(x, y, FS)


def test_welch_spectra_equal_scipy():
    from bayesfoot.data.frf import welch_settings, welch_spectra

    rng = np.random.default_rng(3)
    x = rng.normal(size=3000) + 0.3
    y = rng.normal(size=(2, 3000)) + x
    for window, res, overlap in (("hann", 10.0, 0.75), ("hamming", 7.0, 0.5)):
        s = welch_settings(1000.0, x.size, resolution_hz=res, overlap=overlap, window=window)
        kw = dict(fs=1000.0, window=window, nperseg=s.nperseg, noverlap=s.noverlap)
        f, sxx, syy, sxy = welch_spectra(x, y, 1000.0, s)
        np.testing.assert_allclose(f, signal.welch(x, **kw)[0])
        np.testing.assert_allclose(sxx, signal.welch(x, **kw)[1], rtol=1e-10)
        np.testing.assert_allclose(syy, signal.welch(y, **kw)[1], rtol=1e-10)
        np.testing.assert_allclose(sxy, signal.csd(x, y, **kw)[1], rtol=1e-10, atol=1e-16)
