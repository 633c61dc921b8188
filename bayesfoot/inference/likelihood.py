"""The likelihood's pieces: residual densities (normal or Student-t on real and imaginary parts), the gain
discrepancy integrated out exactly, and the H1 estimator's expectation of the model."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpyro.distributions as dist

from bayesfoot.inference.config import ModelOptions


def through_estimator(stencil, t_nodes):
    """What the H1 estimator measures at the fitted frequencies: the (F, E) stencil of :func:`estimator_nodes`
    applied to transmissibilities at its nodes, (S, E, A) -> (S, F, A)."""
    return jnp.einsum("fe,sea->sfa", stencil, t_nodes)


def residual_loglik(resid, scale, options: ModelOptions):
    """Log density of complex residuals (real and imaginary parts independent)."""
    parts = jnp.stack([resid.real, resid.imag])
    if options.likelihood == "student":
        return dist.StudentT(options.student_df, 0.0, scale).log_prob(parts).sum(0)
    return dist.Normal(0.0, scale).log_prob(parts).sum(0)


def white_complex_noise(key, shape: tuple[int, ...], sigma):
    """Complex noise of ``shape`` whose real and imaginary parts are independent N(0, σ) (σ broadcast)."""
    # drawn flat and reshaped: the same numbers as a draw of shape (2, *shape), but XLA compiles the flat draw
    # in a fraction of the time (BENCHMARKS.md §6)
    w = jax.random.normal(key, (2 * math.prod(shape),)).reshape((2,) + tuple(shape)) * sigma
    return w[0] + 1j * w[1]


def gain_marginal_loglik(resid, model_t, sigma, gain_sd, slope_sd, x):
    """Log-likelihood per subject and area with an unknown complex gain error, integrated out.

    Per subject s and area a the observation is T_obs = T·(1 + g0 + g1·x_f) + e, with
    complex g0 ~ CN(0, gain_sd²), g1 ~ CN(0, slope_sd²) (a gain/phase offset of the
    area's markers and its linear drift over the band, x_f ∈ [−½, ½]) and white
    complex noise e ~ CN(0, 2σ²) (real and imaginary parts N(0, σ)). Integrating
    g0, g1 out gives r = T_obs − T ~ CN(0, s²I + U Γ Uᴴ), U = [T, x⊙T], evaluated
    exactly with the Woodbury identity (a 2×2 system per subject and area).

    Args: resid, model_t complex (S, F, A); sigma, gain_sd, slope_sd (A,); x (F,).
    Returns: (S, A) log densities.
    """
    n_f = resid.shape[1]
    s2 = 2.0 * sigma**2  # (A,)
    u0, u1 = model_t, model_t * x[None, :, None]

    def inner(a, b):  # aᴴb over frequencies -> (S, A)
        return jnp.sum(jnp.conj(a) * b, axis=1)

    g00, g01, g11 = inner(u0, u0).real, inner(u0, u1), inner(u1, u1).real
    b0, b1 = inner(u0, resid), inner(u1, resid)
    # K = Γ⁻¹ + UᴴU/s² (2×2 Hermitian); quad = |r|²/s² − bᴴK⁻¹b/s⁴; logdet = F log s² + log det(ΓK)
    k00 = 1.0 / gain_sd**2 + g00 / s2
    k11 = 1.0 / slope_sd**2 + g11 / s2
    k01 = g01 / s2
    det_k = k00 * k11 - jnp.abs(k01) ** 2
    bkb = (k11 * jnp.abs(b0) ** 2 + k00 * jnp.abs(b1) ** 2 - 2.0 * jnp.real(jnp.conj(b0) * k01 * b1)) / det_k
    quad = jnp.sum(jnp.abs(resid) ** 2, axis=1) / s2 - bkb / s2**2
    logdet = n_f * jnp.log(s2) + jnp.log(det_k * gain_sd**2 * slope_sd**2)
    return -n_f * jnp.log(jnp.pi) - logdet - quad


def am_loglik(resid, noise: dict, options: ModelOptions):
    """Apparent-mass residuals (..., F_am) -> log density summed over frequency."""
    return residual_loglik(resid, noise["sigma_am"], options).sum(-1)
