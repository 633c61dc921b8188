"""Shrinkage coordinates of the joint model's posture deviations (inference.coordinates)."""

import jax.numpy as jnp
import numpy as np
import pytest

from bayesfoot.inference.coordinates import (
    posture_basis,
    posture_whitened_from_theta,
    posture_whitened_jacobian,
    posture_whitened_prior,
    shrinkage,
    site_reference,
    theta_from_posture_whitened,
)

N_POST = 3


def _args(mu, tau, omega, sd, loc):
    return tuple(jnp.asarray(x, dtype=float) for x in (mu, tau, omega, sd, loc))


def test_posture_basis_is_orthonormal_with_the_mean_first():
    h = posture_basis(N_POST)
    np.testing.assert_allclose(h @ h.T, np.eye(N_POST), atol=1e-15)
    np.testing.assert_allclose(h[0], np.full(N_POST, N_POST**-0.5))


@pytest.mark.parametrize("loc_shape", [(2,), (2, N_POST)])
@pytest.mark.parametrize(("tau", "omega", "sd"), [(0.2, 0.01, 0.3), (0.05, 0.2, 0.01), (1e-4, 1e-4, 0.1)])
def test_posture_whitening_gives_the_posture_deviation_prior(tau, omega, sd, loc_shape):
    """θ_v = Hᵀ(a + s⊙u) with u ~ the whitened prior is N(μ_v, τ²J + ω²I) exactly (mean and covariance of the
    affine map, no sampling), with one reference per parameter or one per parameter and posture; the two maps
    are inverse."""
    rng = np.random.default_rng(3)
    mu = rng.normal(size=(2, N_POST))
    args = _args(mu, [tau, 2 * tau], [omega, 3 * omega], [sd, sd / 2], rng.normal(size=loc_shape))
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


def test_a_reference_the_same_in_every_posture_is_the_per_parameter_one():
    rng = np.random.default_rng(4)
    loc = rng.normal(size=2)
    one = _args(rng.normal(size=(2, N_POST)), [0.1, 0.2], [0.05, 0.02], [0.03, 0.3], loc)
    per_posture = one[:4] + (jnp.asarray(np.repeat(loc[:, None], N_POST, axis=1)),)
    u = jnp.asarray(rng.normal(size=(2, N_POST)))
    np.testing.assert_allclose(np.asarray(theta_from_posture_whitened(u, *one)),
                               np.asarray(theta_from_posture_whitened(u, *per_posture)), rtol=1e-14)


def test_site_reference_is_the_fits_median_where_informed_else_the_prior_centre():
    values = np.array([[0.0, 5.0, 1.0], [1.0, -1.0, 2.0], [3.0, 2.0, 9.0]])  # (S, V)
    prior = np.array([0.5, 0.7, 0.9])
    informed = np.array([True, True, False])
    np.testing.assert_allclose(site_reference(values, prior, informed), [1.0, 2.0, 0.9])
    np.testing.assert_allclose(site_reference(np.stack([values, values + 1]), prior, informed),
                               [[1, 2, 0.9], [2, 3, 0.9]])
    np.testing.assert_allclose(site_reference(None, prior, informed), prior)


def _u_logtau_correlation(theta_hat, sd, loc, mu):
    """Exact posterior correlation of log τ and the subjects' mean shrinkage coordinate ū in the normal
    hierarchy θ̂_i ~ N(θ_i, sd²), θ_i ~ N(μ, τ²) (μ known, τ ~ HalfNormal(0.3)), by quadrature over log τ:
    u_i given τ is N(m_i(τ), 1), m_i = c*(θ̂_i − loc)/s (:func:`shrinkage`)."""
    log_tau = np.linspace(np.log(1e-3), np.log(1.5), 4001)
    tau = np.exp(log_tau)[:, None]
    var = tau**2 + sd**2
    log_post = (-0.5 * np.sum((theta_hat - mu) ** 2 / var + np.log(var), axis=1)
                - 0.5 * (tau[:, 0] / 0.3) ** 2 + log_tau)  # + log τ: the density of log τ
    w = np.exp(log_post - log_post.max())
    w /= w.sum()
    s, c = shrinkage(tau, sd)
    m_bar = np.mean(c * (theta_hat - loc) / s, axis=1)
    e_lt, e_m = w @ log_tau, w @ m_bar
    cov = w @ ((log_tau - e_lt) * (m_bar - e_m))
    var_u = 1 / theta_hat.size + w @ (m_bar - e_m) ** 2  # E Var(ū | τ) + Var E(ū | τ)
    return cov / np.sqrt(var_u * (w @ (log_tau - e_lt) ** 2))


def test_the_fits_median_decouples_the_subjects_sites_from_tau():
    """21 subjects at spread 0.05 about μ = 0.5 (the prior's centre at 0), one subject's data worth sd 0.03:
    measured from the prior's centre, every subject's u moves with log τ alike (ū and log τ correlate as the
    bench's spread_0.05 cohort showed, about 0.96 per subject); measured from the fits' median, hardly."""
    rng = np.random.default_rng(0)
    mu, tau, sd = 0.5, 0.05, 0.03
    theta_hat = mu + tau * rng.standard_normal(21) + sd * rng.standard_normal(21)
    far = _u_logtau_correlation(theta_hat, sd, 0.0, mu)
    median = site_reference(theta_hat[:, None], np.zeros(1), np.ones(1, bool))[0]
    near = _u_logtau_correlation(theta_hat, sd, median, mu)
    assert far > 0.9
    assert abs(near) < 0.3
