"""The gain-marginal likelihood equals a dense complex Gaussian density computed directly."""

import numpy as np

from bayesfoot.inference.likelihood import gain_marginal_loglik


def dense_complex_normal_logpdf(r, cov):
    """log CN(r; 0, cov) for a complex vector r."""
    sign, logdet = np.linalg.slogdet(cov)
    quad = np.real(np.conj(r) @ np.linalg.solve(cov, r))
    return -len(r) * np.log(np.pi) - logdet - quad


def test_gain_marginal_matches_dense_covariance():
    rng = np.random.default_rng(3)
    n_s, n_f, n_a = 2, 9, 3
    t = rng.normal(size=(n_s, n_f, n_a)) + 1j * rng.normal(size=(n_s, n_f, n_a))
    r = 0.1 * (rng.normal(size=t.shape) + 1j * rng.normal(size=t.shape))
    sigma, g0, g1 = np.array([0.05, 0.1, 0.2]), np.array([0.03, 0.1, 0.3]), np.array([0.2, 0.05, 0.1])
    x = np.linspace(-0.5, 0.5, n_f)
    got = np.asarray(gain_marginal_loglik(r, t, sigma, g0, g1, x))
    for s in range(n_s):
        for a in range(n_a):
            u = np.stack([t[s, :, a], x * t[s, :, a]], axis=1)
            cov = 2 * sigma[a] ** 2 * np.eye(n_f) + u @ np.diag([g0[a] ** 2, g1[a] ** 2]) @ u.conj().T
            np.testing.assert_allclose(got[s, a], dense_complex_normal_logpdf(r[s, :, a], cov), rtol=1e-10)


def test_gain_marginal_reduces_to_white_noise_without_gain():
    rng = np.random.default_rng(4)
    t = rng.normal(size=(1, 7, 1)) + 1j * rng.normal(size=(1, 7, 1))
    r = rng.normal(size=t.shape) * 0.1 + 1j * rng.normal(size=t.shape) * 0.1
    sigma = np.array([0.1])
    tiny = np.array([1e-9])
    got = float(np.asarray(gain_marginal_loglik(r, t, sigma, tiny, tiny, np.linspace(-0.5, 0.5, 7)))[0, 0])
    # real and imaginary parts independent N(0, sigma)
    parts = np.concatenate([r.real.ravel(), r.imag.ravel()])
    white = np.sum(-0.5 * np.log(2 * np.pi * sigma**2) - parts**2 / (2 * sigma**2))
    np.testing.assert_allclose(got, white, rtol=1e-9)


def test_white_noise_has_the_modelled_sd_and_no_correlation():
    import jax

    from bayesfoot.inference.likelihood import white_complex_noise

    sigma = np.array([0.5, 2.0])
    e = np.asarray(white_complex_noise(jax.random.PRNGKey(0), (4000, 30, 2), sigma))
    for a in range(2):
        for x in (e[:, :, a].real, e[:, :, a].imag):
            np.testing.assert_allclose(x.std(), sigma[a], rtol=0.03)
            lag1 = np.mean(x[:, 1:] * x[:, :-1]) / x.var()
            assert abs(lag1) < 0.03
        np.testing.assert_allclose(np.corrcoef(e[:, 5, a].real, e[:, 5, a].imag)[0, 1], 0.0, atol=0.05)
