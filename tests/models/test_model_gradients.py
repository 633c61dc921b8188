"""Differentiability of the JAX physics: jax.grad vs finite differences,
jit + vmap over subjects (MODEL.md §4, check 4)."""

import jax
import jax.numpy as jnp
import numpy as np
import numpy_reference as R
import pytest

from bayesfoot.models import get_model, response

NF = 24
FREQS = np.geomspace(5.0, 200.0, NF)  # [Hz]
MODELS = ("fas8", "fas7")


def _observations(model, posture, seed, body_mass):
    """Synthetic 'observed' response from other parameters (loss not at a minimum)."""
    m = get_model(model)
    rng = np.random.default_rng(seed)
    theta_obs = np.asarray(m.default_log_params(posture)) + 0.3 * rng.standard_normal(len(m.param_names))
    return R.reference_response(model, theta_obs, posture, body_mass, FREQS)


def _loss_factory(fn, body_mass, T_obs, am_obs):
    def loss(theta):
        T, am = fn(theta, body_mass, FREQS)
        return jnp.sum(jnp.abs(T - T_obs) ** 2) + jnp.sum(jnp.abs(am - am_obs) ** 2)

    return loss


def _np_loss(model, posture, body_mass, T_obs, am_obs):
    def loss(theta):
        T, am = R.reference_response(model, theta, posture, body_mass, FREQS)
        return float(np.sum(np.abs(T - T_obs) ** 2) + np.sum(np.abs(am - am_obs) ** 2))

    return loss


def _central_fd(fun, x, h):
    g = np.empty_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        g[i] = (fun(x + e) - fun(x - e)) / (2 * h)
    return g


@pytest.mark.parametrize("model,posture", [("fas8", "backward")])  # fas7: see the vmap test
def test_grad_matches_finite_differences(model, posture):
    """jax.grad of a real loss vs central differences, step h = 1e-5 in log space.

    FD truncation ~h^2 |L'''| ~ 1e-10 and rounding ~eps L / h ~ 1e-11 L, so a
    tolerance of 1e-6 of the largest gradient component is generous yet far
    below any real error (a missing chain-rule factor is O(1)).
    """
    m = get_model(model)
    body_mass = 68.0
    T_obs, am_obs = _observations(model, posture, 7, body_mass)
    theta = np.asarray(m.default_log_params(posture)) + 0.2 * np.random.default_rng(1).standard_normal(
        len(m.param_names)
    )
    fn = m.response_function(posture)
    loss = _loss_factory(fn, body_mass, T_obs, am_obs)
    value_and_grad = jax.jit(jax.value_and_grad(loss))  # one compilation for both
    g = np.asarray(value_and_grad(jnp.asarray(theta))[1])
    assert g.shape == theta.shape and np.all(np.isfinite(g))

    g_fd = _central_fd(lambda x: float(value_and_grad(jnp.asarray(x))[0]), theta, 1e-5)
    scale = np.abs(g_fd).max()
    np.testing.assert_allclose(g, g_fd, rtol=1e-5, atol=1e-6 * scale)

    # ...and vs central differences of the independent numpy oracle's loss
    g_ref = _central_fd(_np_loss(model, posture, body_mass, T_obs, am_obs), theta, 1e-5)
    np.testing.assert_allclose(g, g_ref, rtol=1e-5, atol=1e-6 * scale)
    # every parameter matters to the loss (no silently disconnected parameter)
    assert np.all(np.abs(g) > 0)


def test_response_function_matches_response():
    m = get_model("fas8")
    theta = np.asarray(m.default_log_params("neutral"))
    T1, am1 = m.response_function("neutral")(jnp.asarray(theta), 81.0, jnp.asarray(FREQS))
    T2, am2 = response("fas8", theta, posture="neutral", body_mass=81.0, freqs=FREQS)
    np.testing.assert_allclose(np.asarray(T1), np.asarray(T2), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.asarray(am1), np.asarray(am2), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("model", MODELS)
def test_jit_vmap_grad_over_subjects(model):
    """jit(value_and_grad(vmap(fn))) over subjects with different body masses:
    per-subject values match unbatched calls and the numpy oracle, and the
    gradients (w.r.t. log-parameters and body masses) match central differences."""
    m = get_model(model)
    fn = m.response_function("neutral")
    n_sub = 4
    rng = np.random.default_rng(42)
    thetas = np.asarray(m.default_log_params("neutral"))[None, :] + 0.5 * rng.standard_normal(
        (n_sub, len(m.param_names))
    )
    masses = np.array([52.0, 64.5, 78.0, 101.0])
    freqs = jnp.asarray(FREQS)

    def total(th, ms):
        T, am = jax.vmap(fn, in_axes=(0, 0, None))(th, ms, freqs)
        return jnp.sum(jnp.abs(T) ** 2) + jnp.sum(jnp.abs(am) ** 2), (T, am)

    vg = jax.jit(jax.value_and_grad(total, argnums=(0, 1), has_aux=True))
    (_, (T, am)), (g_th, g_m) = vg(jnp.asarray(thetas), jnp.asarray(masses))
    T, am, g_th, g_m = (np.asarray(x) for x in (T, am, g_th, g_m))
    assert T.shape == (n_sub, NF, 5) and am.shape == (n_sub, NF)
    assert g_th.shape == thetas.shape and g_m.shape == masses.shape
    assert np.all(np.isfinite(g_th)) and np.all(np.isfinite(g_m))

    for s in range(n_sub):
        T1, am1 = fn(jnp.asarray(thetas[s]), masses[s], freqs)
        np.testing.assert_allclose(T[s], np.asarray(T1), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(am[s], np.asarray(am1), rtol=1e-12, atol=1e-14)
        T_ref, am_ref = R.reference_response(model, thetas[s], "neutral", masses[s], FREQS)
        np.testing.assert_allclose(T[s], T_ref, rtol=1e-8, atol=1e-11)
        np.testing.assert_allclose(am[s], am_ref, rtol=1e-8, atol=1e-11 * np.abs(am_ref).max())
    # the body-mass argument is really per subject (normalisation differs)
    assert not np.allclose(am[0], am[-1])

    def value(th, ms):
        return float(vg(jnp.asarray(th), jnp.asarray(ms))[0][0])

    # every log-parameter of one subject (this is the fas7 gradient check)
    g_fd = _central_fd(lambda x: value(np.vstack([thetas[:1], x, thetas[2:]]), masses), thetas[1], 1e-5)
    np.testing.assert_allclose(g_th[1], g_fd, rtol=1e-5, atol=1e-6 * np.abs(g_fd).max())
    for s in range(n_sub):
        e = np.zeros(n_sub)
        e[s] = 1e-4
        fd = (value(thetas, masses + e) - value(thetas, masses - e)) / 2e-4
        np.testing.assert_allclose(g_m[s], fd, rtol=1e-6)
        j = (3 * s + 1) % thetas.shape[1]  # a different parameter for each subject
        e = np.zeros_like(thetas)
        e[s, j] = 1e-5
        fd = (value(thetas + e, masses) - value(thetas - e, masses)) / 2e-5
        np.testing.assert_allclose(g_th[s, j], fd, rtol=1e-6)
