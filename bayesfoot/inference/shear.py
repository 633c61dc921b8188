"""Shear of the subject sites along the pooled parameters (``shear``).

When a pooled parameter φ (one value for all subjects) trades off against the
subjects' own parameters, every subject's θ_s moves with φ: the posterior has a
ridge along a direction spread over all subject sites, which a diagonal (or
per-subject block) mass matrix cannot follow, so NUTS needs long trajectories
(BENCHMARKS.md §2: μ[c_f] against each subject's c_g, correlation −0.95).

The shear samples u_s instead of θ̃_s, with θ̃_s = u_s + h_s(φ) and the site's
density the prior density of θ̃_s at that point, so the model is exactly the same
(the map is triangular with unit Jacobian); only the coordinates change. B_s is
the conditional slope of θ̃_s on φ at the posterior mode, −H_ss⁻¹ H_sφ from the
Hessian H of the log density, so that along the ridge u_s stays put.

The ridge is curved, and h_s(φ) = B_s (e^(φ − φ₀) − 1) follows it
(:func:`~bayesfoot.inference.coordinates.shear_shift`). Elements add in natural
units (K = Σ k_j g_j g_jᵀ), so a pooled element that acts on the same motion as a
subject's trades off against it along e^θ + a·e^φ = const: in log units
dθ/dφ = −a·e^(φ − θ), which grows as e^φ. Measured on an unsheared run of SYNTHETIC
cohort 2021 with the thesis's likelihood (BENCHMARKS.md §2): each subject's log k_f
moves with the pooled log k_g at a slope that grows from −0.0033 at log k_g = 5.4 to
−0.0135 at 6.9, 4.1-fold against e^1.55 = 4.7. There the linear shear left 21
divergences and the exponential one none.

The slopes must come from near the mode: taken at the least-squares start (then
fitted without the toes) they overshot and made the geometry worse (BENCHMARKS.md
§2). So :func:`shear_slopes` first maximises the log density over everything but
τ (L-BFGS from the start; a hierarchical density has no joint mode, as τ → 0), then
takes Hessian–vector products there. Subjects are conditionally independent given
the population sites, so V + Q products give every subject's H_ss (V×V) and
H_sφ (V×Q) at once. (With only a cohort-mean apparent mass the subjects are
coupled through it, which this ignores; the shear is then less exact, the model
still the same.)

With every parameter varying nothing is pooled, so there is nothing for the subject
sites to follow, and :func:`apply_shear` leaves the model as it is.

With the posture deviations of the joint model (``--posture all``) a subject's site
holds its values in every posture, and each posture's pooled μ_p trades off against
them: on the SYNTHETIC cohort the pooled μ_p[c_f] correlated 0.85–0.94 with every
subject's values (BENCHMARKS.md §2b, run E). :func:`posture_deviation_slopes` takes
their slopes on all n_post·Q pooled μ_p at the mode. Those values are also sampled in
units scaled to their sd at the mode (and so are the subject's toe logs): their sds go
down to 10⁻⁴, and NumPyro's mass regularisation adds about 2.4·10⁻⁵ to every variance
(an sd of 0.005), so in plain units the adapted mass was far too wide along them and
the step stayed near 0.015. Sheared and in those units, the run took 63 leapfrog
steps per draw instead of 255 and passed every check (run G). The units give each
coordinate a variance of :data:`UNIT_VARIANCE` = 10⁻³ at the mode, the regularisation's
own target, so that the warm-up's first, singular estimates of a subject's block keep
about the right scale (runs J–M).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesfoot.inference.coordinates import posture_offsets, posture_shear_shift, shear_shift, split_site_units
from bayesfoot.inference.hierarchical import TOE_SUBJECT_SITES, subject_site, toe_subject_site
from bayesfoot.inference.potential import flat_potential, hessian_vector_product, minimise

#: scales of a hierarchy (τ, ω of the posture deviations, the toe resonance's spread over subjects), held at their
#: start in the mode search
HIERARCHY_SCALES = ("tau_re", "omega_re") + tuple(sd for sd, _ in TOE_SUBJECT_SITES.values())


#: variance at the mode of a posture-deviation shear's coordinates (its ``scale`` is sqrt(diag(H_bb⁻¹) / this)).
#: NumPyro's regularisation, Stan's, shrinks each adapted dense block toward 10⁻³·I, so in these units its target
#: is the mode's own variance: a block estimated from fewer draws than it has coordinates (the warm-up's first
#: windows, 25 and 50 draws, against 42 coordinates) keeps about the right scale in the directions its draws miss,
#: where in units of variance 1 it fell to 1.7·10⁻⁴ of it (BENCHMARKS.md §2b, "The joint run's early warm-up")
UNIT_VARIANCE = 1e-3


class Shear(NamedTuple):
    """Slopes and reference of the shear, and how they were found."""

    slopes: np.ndarray  # (S, V, Q): d θ̃_s / d φ at the mode
    reference: np.ndarray  # φ₀ at the mode: (Q,) the pooled μ (posture deviations: (n_post·Q,) every posture's)
    pooled: np.ndarray  # (Q,) indices of the pooled parameters in μ
    mode: np.ndarray  # the flat unconstrained point (``potential.flat_potential``'s layout) of the slopes
    log_density_gain: float  # log density at the mode minus at the start
    iterations: int  # of the optimiser
    converged: bool  # whether the optimiser met its tolerance (else it stopped at ``max_iter``)
    seconds: float
    scale: np.ndarray | None = None  # (S, block) posture deviations: the units of each subject's values, toe logs
    #: (S, T) one posture: each subject's toe logs' variance given the population at the mode, diag(H_bb⁻¹) over its
    #: values and toe logs (NaN where that block is not positive definite); None without the subjects' toe sites
    toe_variance: np.ndarray | None = None


def shear_slopes(model_fn, init: dict, varying: np.ndarray, n_par: int, n_sub: int, max_iter: int = 5000,
                 step: float = 1e-5) -> Shear:
    """The subject sites' slopes on the pooled μ at the posterior mode given τ (τ stays at its start).

    A hierarchical log density has no joint mode (it grows without bound as τ → 0
    with every θ_s → μ), so τ is held at its start value (the least-squares spread),
    and so are the other scales of a hierarchy (:data:`HIERARCHY_SCALES`).
    Hessian–vector products are central differences of the gradient (``step`` in
    unconstrained units), which reuse the optimiser's compiled gradient.

    Where each subject has its own toe logs, the block over its values and toe logs also gives the toe logs'
    variance at the mode (``toe_variance``, for the sampler's start: :func:`with_toe_start`); the slopes are the
    values' own, with the toe logs held.
    """
    t0 = time.perf_counter()
    pooled = np.setdiff1d(np.arange(n_par), varying)
    x0, x, sol, value_and_grad, index = _mode_given_scales(model_fn, init, max_iter)
    hvp_ones = _hvp_ones(value_and_grad, x, step)
    sites = np.stack([index[subject_site(s)] for s in range(n_sub)])  # (S, V)
    n_v = len(varying)
    if toe_subject_site(0) in index:
        sites = np.concatenate([sites, np.stack([np.ravel(index[toe_subject_site(s)]) for s in range(n_sub)])], 1)
    h_bb = np.stack([hvp_ones(sites[:, j])[sites] for j in range(sites.shape[1])], axis=-1)  # column j at once
    toe_variance = None if sites.shape[1] == n_v else _conditional_sds(h_bb, 1.0, np.nan)[:, n_v:] ** 2
    sites, h_ss = sites[:, :n_v], h_bb[:, :n_v, :n_v]
    h_sq = np.empty((n_sub, n_v, len(pooled)))
    for k, q in enumerate(pooled):
        h_sq[:, :, k] = hvp_ones(index["mu"][q])[sites]
    slopes, reference = _conditional_slopes(h_ss, h_sq), x[index["mu"][pooled]]
    gain = float(value_and_grad(jnp.asarray(x0))[0]) - float(sol.fun)
    return Shear(slopes, reference, pooled, x, gain, int(sol.nit), bool(sol.success), time.perf_counter() - t0,
                 toe_variance=toe_variance)


def _mode_given_scales(model_fn, init: dict, max_iter: int) -> tuple:
    """(start, mode, optimiser result, jitted value-and-gradient, site indices) of the flat potential,
    maximised over everything but the scales of a hierarchy (:data:`HIERARCHY_SCALES`), held at their start."""
    potential, x0, index = flat_potential(model_fn, init)
    held = np.concatenate([np.atleast_1d(index[k]) for k in HIERARCHY_SCALES if k in index])
    free = np.setdiff1d(np.arange(x0.size), held)
    x, sol, value_and_grad = minimise(potential, x0, free, max_iter)
    return x0, x, sol, value_and_grad, index


def _hvp_ones(value_and_grad, x: np.ndarray, step: float):
    """H(x)·v with v = 1 at the coordinates ``idx`` (the columns of every subject's block at once)."""
    def hvp(idx):
        v = np.zeros(x.size)
        v[idx] = 1.0
        return hessian_vector_product(value_and_grad, x, v, step)
    return hvp


def posture_directions(index: dict, pooled: np.ndarray, size: int) -> np.ndarray:
    """Unit moves (n_post·Q, size) of each posture's pooled μ_{p,q} in the flat coordinates, posture-major.

    μ_p = μ + δ_p with δ_ref = 0: moving μ_ref alone is μ up and every δ_p down by the same amount;
    moving μ_p (p > 0) is δ_p up.
    """
    mu, delta = index["mu"], np.atleast_2d(index["delta"])  # (P,), (n_post − 1, P)
    out = np.zeros((1 + delta.shape[0], len(pooled), size))
    for k, q in enumerate(pooled):
        out[0, k, mu[q]] = 1.0
        out[0, k, delta[:, q]] = -1.0
        for p in range(delta.shape[0]):
            out[1 + p, k, delta[p, q]] = 1.0
    return out.reshape(-1, size)


def posture_deviation_slopes(model_fn, init: dict, varying: np.ndarray, n_par: int, n_sub: int,
                             max_iter: int = 5000, step: float = 1e-5) -> Shear:
    """Slopes of each subject's values in every posture on every posture's pooled μ_p, at the mode given τ, ω.

    The layout of ``posture_deviation`` (:func:`~bayesfoot.inference.hierarchical.sample_posture_subject_effects`):
    subject s's site holds its (V, n_post) values, and each posture's pooled μ_p trades off against them. The
    slopes are −H_ss⁻¹ H_sφ as :func:`shear_slopes` takes them, with the subject's toe site (when it has one)
    in its block H_ss, so that the values' slopes are those with the toes free to follow; only the values are
    shifted. Returns slopes (S, V·n_post, n_post·Q) and φ₀ (n_post·Q,) (:func:`~bayesfoot.inference.hierarchical.
    posture_shear_shift`), and the units of the subject's block, values then toe logs (``scale``, S × block):
    each coordinate's sd given the population at the mode, sqrt diag(H_ss⁻¹), over sqrt(:data:`UNIT_VARIANCE`).
    """
    t0 = time.perf_counter()
    pooled = np.setdiff1d(np.arange(n_par), varying)
    x0, x, sol, value_and_grad, index = _mode_given_scales(model_fn, init, max_iter)
    hvp_ones = _hvp_ones(value_and_grad, x, step)
    sites = np.stack([np.ravel(index[subject_site(s)]) for s in range(n_sub)])  # (S, V·n_post)
    n_values = sites.shape[1]
    if toe_subject_site(0) in index:
        sites = np.concatenate([sites, np.stack([np.ravel(index[toe_subject_site(s)]) for s in range(n_sub)])], 1)
    h_ss = np.stack([hvp_ones(sites[:, j])[sites] for j in range(sites.shape[1])], axis=-1)
    moves = posture_directions(index, pooled, x.size)
    h_sq = np.stack([hessian_vector_product(value_and_grad, x, v, step)[sites] for v in moves], axis=-1)
    slopes = _conditional_slopes(h_ss, h_sq)[:, :n_values]
    scale = _conditional_sds(h_ss, UNIT_VARIANCE)
    mu_posture = np.asarray(x[index["mu"]] + posture_offsets(x[index["delta"]]))
    reference = mu_posture[:, pooled].reshape(-1)
    gain = float(value_and_grad(jnp.asarray(x0))[0]) - float(sol.fun)
    return Shear(slopes, reference, pooled, x, gain, int(sol.nit), bool(sol.success), time.perf_counter() - t0,
                 scale=scale)


def _conditional_sds(h_ss: np.ndarray, variance: float = 1.0, fallback: float = 1.0) -> np.ndarray:
    """sqrt(diag(H_ss⁻¹) / ``variance``) per subject (S, V): each coordinate's sd given the population at the mode,
    in units of sqrt(``variance``) (``fallback``, by default 1, the plain units, where the block is not positive
    definite)."""
    out = np.full(h_ss.shape[:2], fallback)
    for s, block in _positive_definite_blocks(h_ss):
        out[s] = np.sqrt(np.diag(np.linalg.inv(block)) / variance)
    return out


def scaled_inverse_mass(inverse_mass: dict | None, shear: Shear | None, n_sub: int) -> dict | None:
    """A starting inverse mass (plain units) in the units of a posture-deviation shear's subject sites.

    Subject s's dense block (its values, then its toe logs: ``sampling.subject_block``) is divided by d dᵀ;
    the shift does not change a covariance. The toe logs' part is then :data:`UNIT_VARIANCE`·I, their variance at
    the mode in these units by definition: the start's guess for them (``start.TOE_START_VARIANCE``, a prior-sized sd
    of 0.1) is up to 10⁵ times that, and left so, it held the step of the warm-up's first 100 iterations at 0.002
    (BENCHMARKS.md §2b, "The joint run's early warm-up"). Unchanged without such a shear or a start.
    """
    if inverse_mass is None or shear is None or shear.scale is None:
        return inverse_mass
    out, subject_of = dict(inverse_mass), {subject_site(s): s for s in range(n_sub)}
    for key, block in inverse_mass.items():
        if key[0] in subject_of:
            unit = shear.scale[subject_of[key[0]]]
            out[key] = np.asarray(block) / np.outer(unit, unit)
    n_toe = shear.scale.shape[1] - shear.slopes.shape[1]
    return with_toe_start(out, np.full((n_sub, n_toe), UNIT_VARIANCE))


def with_toe_start(inverse_mass: dict | None, toe_variance: np.ndarray | None) -> dict | None:
    """A starting inverse mass whose subjects' toe logs (the last T coordinates of subject s's dense block, as
    ``sampling.subject_block`` orders it) start at ``toe_variance[s]`` (S, T), uncorrelated with the values.

    The variances are the mode's (:attr:`Shear.toe_variance`; in a posture-deviation shear's units,
    :data:`UNIT_VARIANCE` by definition) or, unsheared, the least-squares fits' (``start.lsq_toe_variance``). The
    data pin a toe's log f_r to an sd of about 0.001, and the start's own guess, ``start.TOE_START_VARIANCE`` (an
    sd of 0.1), held the warm-up's first window at a step of 0.001–0.005. A subject whose entry is not finite (its
    block at the mode was not positive definite) keeps its start. Unchanged without either.
    """
    if inverse_mass is None or toe_variance is None or toe_variance.shape[1] == 0:
        return inverse_mass
    out, subject_of = dict(inverse_mass), {subject_site(s): s for s in range(len(toe_variance))}
    n_toe = toe_variance.shape[1]
    for key, block in inverse_mass.items():
        var = toe_variance[subject_of[key[0]]] if key[0] in subject_of else None
        if var is not None and np.all(np.isfinite(var)):
            start = np.array(block, dtype=float)
            start[-n_toe:, :] = start[:, -n_toe:] = 0.0
            start[-n_toe:, -n_toe:] = np.diag(var)
            out[key] = start
    return out


def _conditional_slopes(h_ss: np.ndarray, h_sq: np.ndarray) -> np.ndarray:
    """−H_ss⁻¹ H_sφ per subject (S, V, Q); zero for a subject whose block is not positive definite."""
    slopes = np.zeros_like(h_sq)
    for s, block in _positive_definite_blocks(h_ss):  # a subject off its mode keeps the plain coordinates
        slopes[s] = -np.linalg.solve(block, h_sq[s])
    return slopes


def _positive_definite_blocks(h_ss: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """(s, symmetrised H_ss) for each subject whose block is positive definite (differenced Hessians are
    symmetric only to rounding)."""
    for s in range(h_ss.shape[0]):
        block = 0.5 * (h_ss[s] + h_ss[s].T)
        if np.all(np.linalg.eigvalsh(block) > 0):
            yield s, block


def sheared_init(init: dict, shear: Shear, n_sub: int, varying: np.ndarray | None = None,
                 posture_deviation: bool = False) -> dict:
    """The start ``init`` (plain coordinates θ̃_s) in sheared coordinates u_s = θ̃_s − h_s(φ).

    ``varying`` (the subject-varying parameters) is needed with ``posture_deviation``
    (:func:`posture_deviation_slopes`): then u_s = (θ_s − h_s) / d_s and the toe logs are divided by their
    units too.
    """
    out = dict(init)
    mu = np.asarray(init["mu"])
    slopes = jnp.asarray(shear.slopes)
    if posture_deviation:
        shift = np.asarray(posture_shear_shift(slopes, mu + posture_offsets(init["delta"]), shear.reference,
                                               varying))  # (S, V, n_post)
        unit = np.ones((n_sub, shift[0].size)) if shear.scale is None else shear.scale
        values_unit, toe_unit = split_site_units(unit, shift[0].size)
        for s in range(n_sub):
            out[subject_site(s)] = (np.asarray(init[subject_site(s)]) - shift[s]) / values_unit[s].reshape(
                shift[s].shape)
            if toe_subject_site(s) in init:
                toe = np.asarray(init[toe_subject_site(s)])
                out[toe_subject_site(s)] = toe / toe_unit[s].reshape(toe.shape)
        return out
    shift = np.asarray(shear_shift(slopes, mu[shear.pooled], shear.reference))
    for s in range(n_sub):
        out[subject_site(s)] = np.asarray(init[subject_site(s)]) - shift[s]
    return out


def apply_shear(model_fn, rebuild, init: dict | None, varying: np.ndarray, n_par: int, n_sub: int,
                log, *, posture_deviation: bool = False) -> tuple:
    """(model, start, shear) in sheared coordinates; ``rebuild(shear)`` makes the model with the slopes.

    The subject sites follow the pooled parameters (every posture's, with ``posture_deviation``).
    Nothing to shear without a start, or without a pooled parameter (every parameter varies): the
    inputs come back unchanged, with shear None.
    """
    if init is None or n_par == len(varying):
        log("shear: nothing to shear (no least-squares start, or no pooled parameter)")
        return model_fn, init, None
    along = "every posture's pooled parameters" if posture_deviation else "the pooled parameters"
    log(f"shear: finding the posterior mode for the subject sites' slopes on {along} ...")
    shear = (posture_deviation_slopes(model_fn, init, varying, n_par, n_sub) if posture_deviation
             else shear_slopes(model_fn, init, varying, n_par, n_sub))
    units = "" if shear.scale is None else f", the sites' units {shear.scale.min():.1e}–{shear.scale.max():.1e}"
    log(f"shear: done in {shear.seconds:.1f} s ({shear.iterations} optimiser iterations; log density at the mode "
        f"{shear.log_density_gain:+.0f} above the start), largest slope {np.abs(shear.slopes).max():.3f}{units}")
    if not shear.converged:
        log("shear: the optimiser stopped at its iteration limit short of the mode; the slopes are approximate "
            "(the model is still exact, only the sampler's coordinates are less well aligned)")
    return rebuild(shear), sheared_init(init, shear, n_sub, varying, posture_deviation), shear


def sheared_inputs(inputs, shear: Shear):
    """``ModelInputs`` carrying the shear's slopes, reference and (posture deviations) the sites' units."""
    return inputs._replace(shear=jnp.asarray(shear.slopes), shear_ref=jnp.asarray(shear.reference),
                           shear_scale=None if shear.scale is None else jnp.asarray(shear.scale))
