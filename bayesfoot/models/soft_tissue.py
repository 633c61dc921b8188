"""Soft tissue under a skin marker: a base-excited single-degree-of-freedom factor.

A marker on a pad of soft tissue of negligible mass relative to the bone it sits
on moves, per unit bone motion, by R(f) = (1 + 2iζr) / (1 − r² + 2iζr), r = f/f_r
(natural frequency f_r, damping ratio ζ). The tissue does not load the foot, so the
foot model's response is unchanged and R multiplies the marker's output. The thesis
sees such a resonance at the toes, 93–147 Hz with peak magnitudes 1.35–2.45 (thesis
§2.4.3; ``bayesfoot/_reference/thesis.toml`` [published_features] ``toes_peak_hz``),
which the foot models do not contain.
"""

from __future__ import annotations

import jax.numpy as jnp


def soft_tissue_factor(freqs_hz, fr_hz, zeta):
    """R(f) of a base-excited SDOF (complex, broadcast over ``freqs_hz``); R → 1 as f → 0."""
    r = jnp.asarray(freqs_hz) / fr_hz
    damping = 2j * zeta * r
    return (1 + damping) / (1 - r**2 + damping)


def with_soft_tissue(t, freqs_hz, area_index: int, fr_hz, zeta):
    """Transmissibilities ``t`` (..., F, A) with area ``area_index`` multiplied by R(f)."""
    return jnp.asarray(t).at[..., area_index].multiply(soft_tissue_factor(freqs_hz, fr_hz, zeta))
