"""Shrinkage coordinates of the joint model's posture deviations (inference.coordinates)."""

import jax.numpy as jnp
import numpy as np
import pytest

from bayesfoot.inference.coordinates import (
    posture_basis,
    posture_whitened_from_theta,
    posture_whitened_jacobian,
    posture_whitened_prior,
    theta_from_posture_whitened,
)

N_POST = 3


def _args(mu, tau, omega, sd, loc):
    return tuple(jnp.asarray(x, dtype=float) for x in (mu, tau, omega, sd, loc))


def test_posture_basis_is_orthonormal_with_the_mean_first():
    h = posture_basis(N_POST)
    np.testing.assert_allclose(h @ h.T, np.eye(N_POST), atol=1e-15)
    np.testing.assert_allclose(h[0], np.full(N_POST, N_POST**-0.5))


@pytest.mark.parametrize(("tau", "omega", "sd"), [(0.2, 0.01, 0.3), (0.05, 0.2, 0.01), (1e-4, 1e-4, 0.1)])
def test_posture_whitening_gives_the_posture_deviation_prior(tau, omega, sd):
    """θ_v = Hᵀ(a + s⊙u) with u ~ the whitened prior is N(μ_v, τ²J + ω²I) exactly (mean and covariance of the
    affine map, no sampling); the two maps are inverse."""
    rng = np.random.default_rng(3)
    mu = rng.normal(size=(2, N_POST))
    args = _args(mu, [tau, 2 * tau], [omega, 3 * omega], [sd, sd / 2], rng.normal(size=2))
    prior = posture_whitened_prior(*args)
    jac = posture_whitened_jacobian(*(np.asarray(a) for a in args[1:4]), N_POST)  # (V, n, n)
    mean = np.asarray(theta_from_posture_whitened(prior.loc, *args))
    np.testing.assert_allclose(mean, mu, atol=1e-12)
    for v in range(2):
        cov = jac[v] @ np.diag(np.asarray(prior.scale[v]) ** 2) @ jac[v].T
        t, w = np.asarray(args[1][v]), np.asarray(args[2][v])
        np.testing.assert_allclose(cov, t**2 + w**2 * np.eye(N_POST), rtol=1e-10, atol=1e-20)
    u = rng.normal(size=(4, 2, N_POST))
    back = posture_whitened_from_theta(theta_from_posture_whitened(jnp.asarray(u), *args), *args)
    np.testing.assert_allclose(np.asarray(back), u, atol=1e-8)


def test_posture_whitening_has_no_funnel():
    """With each posture's data worth N(x̂_p, sd²), a subject's values given (μ_p, τ, ω) are normal with precision
    (τ²J + ω²I)⁻¹ + I/sd²; in u that posterior is N(m, I), m the same for every μ_p, at every τ and ω. The values'
    own (centred) conditional sd along a contrast moves from ≈ ω to ≈ sd, a factor of 100 here: the funnel."""
    sd, loc = 0.1, np.array([0.0])
    x_hat = np.array([0.3, 0.1, -0.2])
    contrast_sd = []
    for tau in (1e-3, 0.05, 1.0):
        for omega in (1e-3, 0.05, 1.0):
            means = []
            cov = tau**2 + omega**2 * np.eye(N_POST)
            prec = np.linalg.inv(cov) + np.eye(N_POST) / sd**2
            post_cov = np.linalg.inv(prec)
            for mu in (np.array([-0.4, 0.0, 0.3]), np.array([0.5, 0.6, 0.4])):
                post_mean = post_cov @ (np.linalg.solve(cov, mu) + x_hat / sd**2)
                args = _args(mu[None], [tau], [omega], [sd], loc)
                jac = posture_whitened_jacobian(tau * np.ones(1), omega * np.ones(1), sd * np.ones(1), N_POST)[0]
                u_cov = np.linalg.solve(jac, np.linalg.solve(jac, post_cov).T)
                np.testing.assert_allclose(u_cov, np.eye(N_POST), atol=1e-9)
                means.append(np.asarray(posture_whitened_from_theta(jnp.asarray(post_mean[None]), *args))[0])
            np.testing.assert_allclose(means[0], means[1], atol=1e-8)
            contrast = posture_basis(N_POST)[1]
            contrast_sd.append(float(np.sqrt(contrast @ post_cov @ contrast)))
    assert max(contrast_sd) / min(contrast_sd) > 50
