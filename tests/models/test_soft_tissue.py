"""The soft-tissue factor: limits, peak, and agreement with the synthetic generator's own implementation."""

import numpy as np

from bayesfoot.data.toe_tissue import sdof_factor
from bayesfoot.models.soft_tissue import soft_tissue_factor, with_soft_tissue


def test_low_frequency_limit_and_peak():
    f = np.linspace(0.01, 400.0, 40001)
    r = np.asarray(soft_tissue_factor(f, 120.0, 0.1))
    assert abs(r[0] - 1) < 1e-6
    peak = f[np.argmax(np.abs(r))]
    assert 110.0 < peak < 120.0  # a base-excited SDOF peaks just below f_r for light damping
    np.testing.assert_allclose(np.abs(r).max(), np.sqrt(1 + 0.04) / 0.2, rtol=0.02)  # ≈ √(1+4ζ²)/(2ζ)
    assert np.abs(r[-1]) < 1  # isolation well above resonance


def test_matches_generator_sdof():
    f = np.linspace(10, 160, 151)
    for fr, zeta in ((125.0, 0.14), (95.0, 0.4)):
        np.testing.assert_allclose(np.asarray(soft_tissue_factor(f, fr, zeta)), sdof_factor(f, fr, zeta), rtol=1e-13)


def test_with_soft_tissue_changes_only_that_area():
    rng = np.random.default_rng(0)
    t = rng.normal(size=(2, 7, 5)) + 1j * rng.normal(size=(2, 7, 5))
    f = np.linspace(10, 100, 7)
    out = np.asarray(with_soft_tissue(t, f, 4, 120.0, 0.2))
    np.testing.assert_array_equal(out[..., :4], t[..., :4])
    np.testing.assert_allclose(out[..., 4], t[..., 4] * sdof_factor(f, 120.0, 0.2), rtol=1e-13)
