"""The H1 estimator's kernel moments (bayesfoot.data.estimator), on SYNTHETIC records."""

import numpy as np
import pytest

from bayesfoot.data import sweep as sw
from bayesfoot.data.estimator import MOMENT_VARIABLES, dataset_kernel_moments, kernel_moments
from bayesfoot.data.frf import h1_frf
from bayesfoot.errors import BayesfootError
from bayesfoot.inference.observations import frf_stencil

#: a small protocol (fast), swept about as slowly per Hz as the thesis's, with its start on the grid
SHORT = sw.SweepConfig(fs=256.0, duration_s=40.0, f0=10.0, f1=60.0)
GRID = np.arange(10.0, 56.0, 1.0)


def _noise_free_h1(h_of_f):
    """H1 of a noise-free record of SHORT's sweep through the FRF ``h_of_f`` (on the padded FFT grid)."""
    f_fft = sw.fft_freqs(SHORT)
    x_spec = np.fft.rfft(sw.sine_sweep(SHORT), SHORT.n_fft)
    zero = np.zeros(f_fft.size)
    x = sw.record(x_spec, np.ones(f_fft.size), zero, zero, SHORT)
    y = sw.record(x_spec, h_of_f(f_fft), zero, zero, SHORT)
    return x, h1_frf(x, y, SHORT.fs, freqs=GRID).h


def _moments(x):
    return kernel_moments(x, SHORT.fs, GRID, pad_samples=SHORT.n_fft - SHORT.n_samples)


def test_moments_give_the_estimate_of_any_real_quadratic_frf_exactly():
    # real coefficients: the record through a + b f + c f^2 is then exactly a x + b y_f + c y_f2 (a complex
    # FRF differs by the window's leakage from the negative frequencies, about 1e-6 here)
    a, b, c = 0.7, 0.03, -4e-4
    x, h1 = _noise_free_h1(lambda f: a + b * f + c * f**2)
    m1, m2 = _moments(x)
    # E[f - f_k] = m1 and E[(f - f_k)^2] = m2 about each f_k, so E[f] = f_k + m1, E[f^2] = m2 + 2 f_k m1 + f_k^2
    expected = a + b * (GRID + m1) + c * (m2 + 2 * GRID * m1 + GRID**2)
    np.testing.assert_allclose(h1, expected, rtol=0, atol=1e-12)


def test_inside_the_sweep_the_hann_kernel_has_its_analytic_moments():
    x, _ = _noise_free_h1(lambda f: np.ones_like(f, dtype=complex))
    m1, m2 = _moments(x)
    inside = (GRID >= 15) & (GRID <= 50)
    # the Hann window's power kernel has variance ∫w'^2 / (4π^2 ∫w^2) = 1/(3 T^2): a third of a bin^2 at 1 Hz
    np.testing.assert_allclose(m2[inside].real, 1 / 3, atol=0.01)
    # an exponential sweep's PSD falls like 1/f, which tilts the kernel: m1 ≈ m2 · d ln S/df = −m2/f
    np.testing.assert_allclose(m1[inside].real, -(1 / 3) / GRID[inside], atol=0.005)
    assert m1[0].real > 0.3  # the sweep's first bin sees only the frequencies above it


def test_the_stencil_removes_the_bias_of_a_resonance():
    fn, zeta = 25.0, 0.08  # a sharp resonance: bias of a few per cent at the peak

    def sdof(f):
        r = f / fn
        return (1 + 2j * zeta * r) / (1 - r**2 + 2j * zeta * r)

    x, h1 = _noise_free_h1(sdof)
    nodes, weights = frf_stencil(GRID, _moments(x), 1.0)
    raw = np.abs(h1 - sdof(GRID)) / np.abs(sdof(GRID))
    corrected = np.abs(h1 - weights @ sdof(nodes)) / np.abs(sdof(GRID))
    assert raw.max() > 0.01
    assert corrected.max() < 0.1 * raw.max()
    assert np.sqrt(np.mean(corrected**2)) < 0.05 * np.sqrt(np.mean(raw**2))


def test_dataset_moments_from_variables_and_from_a_synthetic_cohorts_settings(small_ds):
    assert dataset_kernel_moments(small_ds) is None  # neither variables nor a synthetic cohort's settings
    ds = small_ds.copy()
    n = ds.sizes["frequency"]
    for name, value in zip(MOMENT_VARIABLES, (0.1, 0.0, 0.33, 0.0), strict=True):
        ds[name] = ("frequency", np.full(n, value))
    np.testing.assert_allclose(dataset_kernel_moments(ds), np.stack([np.full(n, 0.1), np.full(n, 0.33)]))
    with pytest.raises(BayesfootError, match="frf_moment2_im"):
        dataset_kernel_moments(ds.drop_vars("frf_moment2_im"), "run.nc")


def test_a_synthetic_cohort_gives_its_protocols_moments():
    from bayesfoot.data import load_default_cohort
    from bayesfoot.data.cohort_config import FREQS

    ds = load_default_cohort()
    m = dataset_kernel_moments(ds)
    assert m.shape == (2, ds.sizes["frequency"])
    x = sw.sine_sweep(sw.PROTOCOL)
    direct = kernel_moments(x, sw.PROTOCOL.fs, FREQS, pad_samples=sw.PROTOCOL.n_fft - sw.PROTOCOL.n_samples)
    np.testing.assert_allclose(m, direct, atol=1e-12)
