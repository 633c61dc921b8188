"""Coordinates of the subject sites: shrinkage (whitened) coordinates, additive pairs, and the shear that follows
the pooled parameters; pure JAX and NumPy maps between a site's values and the subjects' log-parameters θ."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
import scipy.linalg
import scipy.special

from bayesfoot.errors import BayesfootError


class Whitening(NamedTuple):
    """Subject sites in shrinkage coordinates (:func:`theta_from_whitened`): for the varying parameters, one
    subject's design sd of each log-value and the reference the sites are measured from (:func:`site_reference`)."""

    sd: np.ndarray  # (V,) design sd (layout.design_layout)
    loc: np.ndarray  # (V,) reference site values; (V, n_post) per posture in the joint model


def site_reference(values: np.ndarray | None, fallback: np.ndarray, informed: np.ndarray) -> np.ndarray:
    """The reference ``loc`` of the shrinkage coordinates: for the parameters one subject's data inform
    (``informed`` (V,) bool, :func:`~bayesfoot.inference.layout.subject_informed`), the median over subjects
    (axis −2) of the sites' values in the subjects' least-squares fits, ``values`` (..., S, V); for the others,
    and everywhere without fits, ``fallback`` (the prior's centre).

    The model does not depend on it (any fixed loc is an affine change of coordinates with a constant
    Jacobian). The sampler does: in the normal hierarchy u given τ has mean m = c*(θ̂ − loc)/s, and
    ∂m/∂log τ = m·sd²/(τ² + sd²), so every subject's u moves with τ alike when the subjects sit away from loc
    (m large and of one sign), a direction that no per-subject mass block holds. About the subjects' median,
    m is of the order of their spread, of both signs. A fit leaves a parameter its data do not inform where its
    optimiser stopped, so there the prior's centre is nearer the posterior."""
    fallback = np.asarray(fallback, dtype=float)
    if values is None:
        return fallback
    return np.where(np.asarray(informed, bool), np.median(np.asarray(values, dtype=float), axis=-2), fallback)


def shrinkage(tau, sd):
    """(s, c*) of the normal hierarchy θ ~ N(μ, τ²) with one subject's data worth N(θ̂, sd²): the conditional sd
    s = (τ⁻² + sd⁻²)^(−½) and the weight c* = τ²/(τ² + sd²) of the subject's own data."""
    r2 = tau**2 + sd**2
    return tau * sd / r2**0.5, tau**2 / r2


def whitened_prior(mu, tau, sd, loc):
    """The prior of the shrinkage coordinate u (:func:`theta_from_whitened`): N(c*(μ − loc)/s, τ/s)."""
    s, c = shrinkage(tau, sd)
    return dist.Normal(c * (mu - loc) / s, tau / s)


def theta_from_whitened(u, mu, tau, sd, loc):
    """θ = μ + s·u − c*·(μ − loc) (:func:`shrinkage`), which is N(μ, τ²) under :func:`whitened_prior` for any sd.

    In the normal hierarchy with the design's sd, u given τ is N(c*(θ̂ − loc)/s, 1) whatever μ: unit width at every
    τ (no funnel as τ → 0, where u → (θ − μ)/τ, the non-centred coordinate, nor as τ ≫ sd, where
    u → (θ − loc)/sd, the centred one) and free of μ."""
    s, c = shrinkage(tau, sd)
    return mu + s * u - c * (mu - loc)


def whitened_from_theta(theta, mu, tau, sd, loc):
    """Inverse of :func:`theta_from_whitened`: u = (θ − μ + c*(μ − loc))/s."""
    s, c = shrinkage(tau, sd)
    return (theta - mu + c * (mu - loc)) / s


def posture_basis(n_post: int) -> np.ndarray:
    """Orthonormal (n_post, n_post) Helmert matrix H: row 0 is the mean direction 1ᵀ/√n, the others contrasts."""
    return scipy.linalg.helmert(n_post, full=True)


def posture_component_sd(tau, omega, n_post: int):
    """(V, n_post) sds of z = H·θ_v, one subject's values of parameter v over the postures rotated by
    :func:`posture_basis`, when θ_v ~ N(μ_v, τ_v²J + ω_v²I): √(n·τ² + ω²) along the mean, ω along each contrast
    (H J Hᵀ = n·e₁e₁ᵀ), the components independent."""
    mean = jnp.sqrt(n_post * tau**2 + omega**2)[:, None]
    return jnp.concatenate([mean, jnp.broadcast_to(omega[:, None], (omega.shape[0], n_post - 1))], axis=1)


def _posture_rotation(mu_posture_v, tau, omega, loc):
    """(H, the components' means H·μ_v, their sds, the rotated reference H·loc_v) for (V, n_post) posture means;
    ``loc`` (V,) (the same in every posture) or (V, n_post)."""
    n_post = mu_posture_v.shape[-1]
    h = jnp.asarray(posture_basis(n_post))
    loc_posture = jnp.broadcast_to(jnp.asarray(loc).reshape(loc.shape[0], -1), mu_posture_v.shape)
    return h, mu_posture_v @ h.T, posture_component_sd(tau, omega, n_post), loc_posture @ h.T


def posture_whitened_prior(mu_posture_v, tau, omega, sd, loc):
    """Prior of a subject's posture-deviation site u (V, n_post) in shrinkage coordinates: per rotated component
    z_k (:func:`posture_component_sd`), :func:`whitened_prior` with its sd in place of τ and the design sd ``sd``
    (V,), so that θ = :func:`theta_from_posture_whitened` (u) is N(μ_v, τ²J + ω²I) per parameter."""
    _, mean, comp_sd, ref = _posture_rotation(mu_posture_v, tau, omega, loc)
    return whitened_prior(mean, comp_sd, sd[:, None], ref)


def theta_from_posture_whitened(u, mu_posture_v, tau, omega, sd, loc):
    """θ_v = Hᵀ z_v with z = :func:`theta_from_whitened` (u) per rotated component; u (..., V, n_post).

    The contrasts have sd ω, the mean √(nτ² + ω²): each is non-centred where one subject's data (sd) leave it
    weak and centred where they pin it down, so neither ω → 0 nor τ → 0 is a funnel."""
    h, mean, comp_sd, ref = _posture_rotation(mu_posture_v, tau, omega, loc)
    return theta_from_whitened(u, mean, comp_sd, sd[:, None], ref) @ h


def posture_whitened_from_theta(theta, mu_posture_v, tau, omega, sd, loc):
    """Inverse of :func:`theta_from_posture_whitened`."""
    h, mean, comp_sd, ref = _posture_rotation(mu_posture_v, tau, omega, loc)
    return whitened_from_theta(theta @ h.T, mean, comp_sd, sd[:, None], ref)


def posture_whitened_jacobian(tau, omega, sd, n_post: int) -> np.ndarray:
    """(V, n_post, n_post) ∂θ_v/∂u_v = Hᵀ·diag(s_v) of :func:`theta_from_posture_whitened`, s the components'
    conditional sds (:func:`shrinkage`) (numpy)."""
    s, _ = shrinkage(np.asarray(posture_component_sd(jnp.asarray(tau), jnp.asarray(omega), n_post)),
                     np.asarray(sd)[:, None])
    return posture_basis(n_post).T[None, :, :] * s[:, None, :]


def tilde_from_theta(theta, mu, tau, centred):
    """Inverse of the partial centring: θ̃ = c·μ + (θ − μ)/τ^(1−c)."""
    return centred * mu + (theta - mu) / tau ** (1 - centred)


def theta_from_pair_values(values, pairs):
    """Each subject's log-values θ from the sampled values v, along the last axis, for additive pairs.

    For a pair (i, j, log a) (:func:`bayesfoot.inference.layout.additive_pairs`, i the element the data see more):
    θ_j = v_j and θ_i = v_i − a·e^(v_j − v_i). Then e^(θ_i) + a·e^(θ_j) = e^(v_i)·(1 + O(r²)), r = a·e^(θ_j)/e^(v_i):
    v_i is the log of the sum the data see, to second order in the weaker element's share r, and moving v_j at
    fixed v_i follows the ridge the data leave. One-to-one on ℝ², ∂θ_i/∂v_i = 1 + a·e^(v_j − v_i)
    (:func:`pair_log_jacobian`).
    """
    for i, j, log_a in pairs:
        values = values.at[..., i].add(-jnp.exp(log_a + values[..., j] - values[..., i]))
    return values


def pair_log_jacobian(values, pairs):
    """log |det ∂θ/∂v| of :func:`theta_from_pair_values` over the last axis: Σ_pairs log(1 + a·e^(v_j − v_i))."""
    return sum(jnp.log1p(jnp.exp(log_a + values[..., j] - values[..., i])) for i, j, log_a in pairs)


def pair_jacobian(values: np.ndarray, pairs) -> np.ndarray:
    """(V, V) ∂θ/∂v of :func:`theta_from_pair_values` at one subject's values v (V,) (numpy): the identity but, per
    pair, ∂θ_i/∂v_i = 1 + r and ∂θ_i/∂v_j = −r, r = a·e^(v_j − v_i)."""
    values = np.asarray(values, dtype=float)
    jac = np.eye(values.shape[-1])
    for i, j, log_a in pairs:
        r = np.exp(log_a + values[j] - values[i])
        jac[i, i], jac[i, j] = 1.0 + r, -r
    return jac


def pair_values_from_theta(theta: np.ndarray, pairs) -> np.ndarray:
    """Inverse of :func:`theta_from_pair_values` (numpy): v_j = θ_j, v_i = θ_i + w with w·e^w = a·e^(θ_j − θ_i)
    (Lambert's W)."""
    values = np.array(theta, dtype=float)
    for i, j, log_a in pairs:
        values[..., i] += scipy.special.lambertw(np.exp(log_a + values[..., j] - values[..., i])).real
    return values


def shear_shift(slopes, along, reference):
    """Each subject's shift h_s = B_s (e^(φ − φ₀) − 1) (S, V), for slopes B (S, V, Q).

    ``along`` and ``reference`` are (Q,): the pooled μ, the same φ for every subject.
    Zero at φ₀ with slope B_s there. Exponential rather than linear in φ because
    elements add in natural units (K = Σ k_j g_j g_jᵀ, MODEL.md §3): an element that
    trades off against a subject's keeps e^θ + a·e^φ fixed, so dθ/dφ grows as e^φ (:mod:`.shear`).
    """
    x = jnp.broadcast_to(jnp.expm1(along - reference), (slopes.shape[0], slopes.shape[-1]))
    return jnp.einsum("svq,sq->sv", slopes, x)


def posture_offsets(delta):
    """Each posture's change of μ (n_post, P): 0 for the reference posture, then δ_p (``delta`` (n_post − 1, P))."""
    delta = jnp.atleast_2d(delta)
    return jnp.concatenate([jnp.zeros((1, delta.shape[-1])), delta])


def split_site_units(scale, n_values: int) -> tuple:
    """A posture-deviation shear's units (S, block) split into the values' (S, n_values) and the toe logs' (the
    rest; empty without a toe site), in the order of the subject's dense block (values, then toe logs)."""
    return scale[:, :n_values], scale[:, n_values:]


def posture_shear_shift(slopes, mu_posture, reference, idx: np.ndarray):
    """Each subject's shift h_s (S, V, n_post) of the posture-deviation layout's sheared sites.

    ``slopes`` (S, V·n_post, n_post·Q) are d θ_s / d φ at the mode, rows the site's row-major (v, p) order,
    columns the pooled parameters φ_{p,q} = μ_{p,q} posture-major; ``reference`` (n_post·Q,) is φ₀ there.
    Exponential in φ as :func:`shear_shift` is.
    """
    n_post, n_par = mu_posture.shape
    phi = mu_posture[:, np.setdiff1d(np.arange(n_par), idx)].reshape(-1)
    return jnp.einsum("sik,k->si", slopes, jnp.expm1(phi - reference)).reshape(slopes.shape[0], len(idx), n_post)


def new_subject_spread(tau, omega=None):
    """sd of a new subject's log-values about the population's in one posture: τ, or √(τ² + ω²) with a joint
    model's subject × posture deviations (:func:`sample_posture_subject_effects`)."""
    return tau if omega is None else np.sqrt(tau**2 + omega**2)


def stack_posture_pairs(per_posture: list[tuple]) -> tuple:
    """One posture's additive pairs with log a per posture ((n_post,) arrays), from every posture's own pairs
    (the same (i, j) in each)."""
    if not per_posture[0]:
        return ()
    if any([(i, j) for i, j, _ in p] != [(i, j) for i, j, _ in per_posture[0]] for p in per_posture):
        raise BayesfootError("the postures' additive pairs differ; a joint model needs the same in each")
    return tuple((i, j, np.array([p[k][2] for p in per_posture])) for k, (i, j, _) in enumerate(per_posture[0]))
