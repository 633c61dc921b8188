"""The thesis's method as a baseline: bounded least squares per subject and on the average.

Each fit minimises the squared complex residuals of the area transmissibilities
in the band (and, optionally, of the apparent mass) over log-parameters inside
the thesis's hard bounds [V0/n, n·V0] (thesis §2.4.6), with scipy's
trust-region reflective solver and an exact JAX Jacobian. The thesis error
ε = sqrt(mean_f |T̃(f) − T(f)|²) (thesis §2.4.4) is reported per area.

With ``toe_factor`` (the start of ``toe_resonance``) each fit also has the toes'
soft-tissue factor (``bayesfoot.models.soft_tissue``) with its own f_r and ζ, so that
the toes' data can be fitted and their information enters the Laplace sds.

With ``noise_passes`` (the sampler's start) each area and the apparent mass is weighted by
its estimated noise, as the likelihood weights them. The thesis's fit (``bayesfoot fit``)
weights every residual alike, so the block with the largest misfit in its own units
dominates it: on the bundled SYNTHETIC cohort that is the normalised apparent mass, whose
misfit is tens of times the transmissibilities' (BENCHMARKS.md §2).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

from bayesfoot._jax import float64
from bayesfoot.inference.observations import Observations
from bayesfoot.inference.priors import toe_resonance_prior
from bayesfoot.models import get_model
from bayesfoot.models.soft_tissue import with_soft_tissue

#: ``toe_factor`` fits log f_r and log ζ within this many prior sds of the prior's centre
TOE_BOUND_SDS = 3.0
#: smallest r.m.s. residual a block's noise weight is computed from (a block fitted exactly would get weight ∞)
NOISE_FLOOR = 1e-6


class LsqFit(NamedTuple):
    """Result of one bounded least-squares fit."""

    theta: np.ndarray  # (P,) log-parameters
    epsilon: np.ndarray  # (A,) thesis error per area
    epsilon_am: float  # thesis error of the apparent mass (nan without one)
    cost: float
    laplace_sd: np.ndarray  # (P,) sd of log-parameters from the Gauss–Newton Hessian (nan if singular)
    fisher: np.ndarray  # (P, P) Gauss–Newton information JᵀJ/s² of the log-parameters
    at_bound: tuple[str, ...]  # parameters that ended on a bound
    success: bool
    toe: np.ndarray = np.zeros(0)  # (log f_r, log ζ) of the toes' factor with ``toe_factor``, else empty
    toe_information: np.ndarray = np.zeros((0, 0))  # (2, 2) Gauss–Newton information of ``toe``, θ profiled out


class LsqResult(NamedTuple):
    average: LsqFit
    subjects: tuple[LsqFit, ...]
    bound_factor: float


def thesis_epsilon(t_model: np.ndarray, t_data: np.ndarray, axis: int = 0) -> np.ndarray:
    """ε = sqrt(mean |T̃ − T|²) over frequencies (thesis §2.4.4)."""
    return np.sqrt(np.mean(np.abs(np.asarray(t_model) - np.asarray(t_data)) ** 2, axis=axis))


def toe_factor_bounds() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, lower, upper) of (log f_r, log ζ) in a ``toe_factor`` fit: the toe prior's centre ± 3 sds."""
    loc, sd = np.array(list(toe_resonance_prior().values())).T  # in the prior's site order, as the start reads them
    return loc, loc - TOE_BOUND_SDS * sd, loc + TOE_BOUND_SDS * sd


def _response_builder(model: str, posture: str, toe_index: int):
    """(θ, body mass, f) → (T, apparent mass); with ``toe_index`` ≥ 0, θ ends in (log f_r, log ζ) of the toes."""
    fn = get_model(model).response_function(posture)
    n_par = get_model(model).n_params
    if toe_index < 0:
        return fn

    def with_toes(theta, body_mass, freqs):
        t, am = fn(theta[:n_par], body_mass, freqs)
        return with_soft_tissue(t, freqs, toe_index, jnp.exp(theta[n_par]), jnp.exp(theta[n_par + 1])), am

    return with_toes


def marginal_laplace(fisher: np.ndarray, n_par: int) -> tuple[np.ndarray, np.ndarray]:
    """(sds, information) of the first ``n_par`` parameters, the others (the toes' factor) profiled out.

    The information is the Schur complement F_pp − F_pt F_tt⁻¹ F_tp; sds are nan where it is singular.
    """
    try:
        info = _schur_complement(fisher, n_par, first=True, solve=np.linalg.solve)
        sd = np.sqrt(np.clip(np.diag(np.linalg.inv(info)), 0, None))
    except np.linalg.LinAlgError:
        info, sd = fisher[:n_par, :n_par], np.full(n_par, np.nan)
    return sd, 0.5 * (info + info.T)


def profiled_information(fisher: np.ndarray, n_par: int) -> np.ndarray:
    """Information of the parameters after the first ``n_par`` (the toes' factor), those profiled out:
    F_tt − F_tp F_pp⁺ F_pt, with F_pp⁺ the pseudo-inverse (a parameter the data leave free adds nothing)."""
    info = _schur_complement(fisher, n_par, first=False,
                             solve=lambda a, b: np.linalg.pinv(a, hermitian=True) @ b)
    return 0.5 * (info + info.T)


def _schur_complement(fisher: np.ndarray, n_par: int, first: bool, solve) -> np.ndarray:
    """F_kk − F_kd solve(F_dd, F_dk) of the kept block k (the first ``n_par`` parameters if ``first``, else the
    rest) with the other block d eliminated; F_kk itself when d is empty."""
    head, tail = slice(None, n_par), slice(n_par, None)
    keep, drop = (head, tail) if first else (tail, head)
    f_kk, f_kd, f_dd = fisher[keep, keep], fisher[keep, drop], fisher[drop, drop]
    return f_kk - f_kd @ solve(f_dd, f_kd.T) if f_dd.size and f_kk.size else f_kk


def _residual_builder(
    model: str, posture: str, freqs: np.ndarray, freqs_am: np.ndarray, area_mask: np.ndarray, toe_index: int = -1,
):
    """jitted (residuals, Jacobian, response) of (θ, body mass, T data, apparent-mass data, area weights (A_fitted,),
    apparent-mass weight); the weights multiply each block's residuals."""
    fn = _response_builder(model, posture, toe_index)
    n_t = len(freqs)
    f_all = jnp.asarray(np.concatenate([freqs, freqs_am]))
    fitted = np.flatnonzero(area_mask)

    def resid(theta, body_mass, t_obs, am_obs, w_area, w_am):
        t, am = fn(theta, body_mass, f_all)
        parts = [(w_area * (t[:n_t, fitted] - t_obs[:, fitted])).ravel()]
        if len(freqs_am):
            parts.append(w_am * (am[n_t:] - am_obs))
        r = jnp.concatenate(parts)
        return jnp.concatenate([r.real, r.imag])

    return jax.jit(resid), jax.jit(jax.jacfwd(resid)), jax.jit(fn)


def block_noise(t_model: np.ndarray, t_obs: np.ndarray, am_model: np.ndarray, am_obs: np.ndarray,
                fitted: np.ndarray) -> tuple[np.ndarray, float]:
    """r.m.s. residual per real or imaginary part, ε/√2: (per fitted area, of the apparent mass; nan without one).

    These are the noise scales the sampler's likelihood has (σ_t per area, σ_am), estimated at a fit.
    """
    sig_t = thesis_epsilon(t_model[:, fitted], t_obs[:, fitted]) / np.sqrt(2)
    sig_am = float(thesis_epsilon(am_model, am_obs)) / np.sqrt(2) if len(am_obs) else float("nan")
    return sig_t, sig_am


def _one_fit(resid, jac, fn, theta0, lo, hi, names, mass, t_obs, am_obs, freqs, freqs_am, fitted,
             am_weight: float = 1.0, noise_passes: int = 0) -> LsqFit:
    """One bounded fit; ``theta0``, ``lo``, ``hi`` are (P,) or, with the toes' factor, (P + 2,).

    ``noise_passes`` = 0: every residual has weight 1 (the apparent mass ``am_weight``), the thesis's method.
    ``noise_passes`` = N > 0: the first fit is of the transmissibility alone; each of the N refits then weights
    every area and the apparent mass by 1/(its r.m.s. residual at the previous fit), the noise scales the
    sampler's likelihood estimates, so that no block outweighs the others by its units or its misfit.
    """
    n_t, n_par = len(freqs), len(names)
    f_all = jnp.asarray(np.concatenate([freqs, freqs_am]))
    w_area, w_am = np.ones((n_t, len(fitted))), (0.0 if noise_passes else am_weight)
    x = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    for k in range(noise_passes + 1):
        if k:
            t, am = (np.asarray(v) for v in fn(x, mass, f_all))
            sig_t, sig_am = block_noise(t[:n_t], t_obs, am[n_t:], am_obs, fitted)
            w_area = np.ones((n_t, len(fitted))) / np.maximum(sig_t, NOISE_FLOOR)
            w_am = 1 / max(sig_am, NOISE_FLOOR) if len(am_obs) else 0.0
        sol = least_squares(
            lambda th, *a: np.asarray(resid(th, *a)),
            np.clip(x, lo + 1e-9, hi - 1e-9),
            jac=lambda th, *a: np.asarray(jac(th, *a)),
            args=(mass, t_obs, am_obs, w_area, np.float64(w_am)),  # one dtype for every pass: one compile
            bounds=(lo, hi),
            method="trf",
            x_scale="jac",
            max_nfev=200,
        )
        x = sol.x
    t, am = fn(sol.x, mass, f_all)
    eps = thesis_epsilon(np.asarray(t[:n_t]), t_obs)
    eps_am = float(thesis_epsilon(np.asarray(am[n_t:]), am_obs)) if len(freqs_am) else float("nan")
    dof = max(sol.fun.size - sol.x.size, 1)
    s2 = max(2 * sol.cost / dof, 1e-300)
    information = sol.jac.T @ sol.jac / s2
    sd, fisher = marginal_laplace(information, n_par)
    toe_info = profiled_information(information, n_par)
    tol = 1e-6
    labels = tuple(names) + tuple(toe_resonance_prior())[: sol.x.size - n_par]
    bound = tuple(n for n, v, a, b in zip(labels, sol.x, lo, hi) if v <= a + tol or v >= b - tol)
    return LsqFit(sol.x[:n_par], eps, eps_am, float(sol.cost), sd, fisher, bound, bool(sol.success),
                  sol.x[n_par:], toe_info)


@float64
def fit_lsq(
    obs: Observations,
    model: str,
    posture: str,
    bound_factor: float = 3.0,
    use_apparent_mass: bool = True,
    am_weight: float = 1.0,
    theta0: np.ndarray | None = None,
    progress=None,
    area_mask: np.ndarray | None = None,
    toe_factor: bool = False,
    noise_passes: int = 0,
) -> LsqResult:
    """Bounded least squares on the averaged response and on each subject.

    The averaged fit uses the complex mean of the subjects' area responses, the mean
    body mass and the cohort-mean apparent mass; subject fits use their own data
    (their own apparent mass when measured per subject, otherwise the cohort mean).
    ``area_mask`` (A,): areas with weight 0 are left out of the residuals (ε is still
    reported for every area). ``toe_factor``: fit the toes' soft-tissue factor too (each fit its
    own f_r and ζ, in ``LsqFit.toe``), when the toes are fitted. ``noise_passes`` > 0: weight each area and
    the apparent mass by its estimated noise (``_one_fit``), as the sampler's likelihood does; 0 (the default)
    is the thesis's unweighted fit.
    """
    m = get_model(model)
    v0 = m.default_log_params(posture) if theta0 is None else np.asarray(theta0, float)
    lo, hi = v0 - np.log(bound_factor), v0 + np.log(bound_factor)
    use_am = use_apparent_mass and obs.am is not None
    freqs_am = obs.freqs_am if use_am else np.zeros(0)
    mask = np.ones(len(obs.areas)) if area_mask is None else np.asarray(area_mask)
    toe_index = obs.areas.index("toes") if toe_factor and "toes" in obs.areas else -1
    if toe_index >= 0 and mask[toe_index] > 0:
        toe0, toe_lo, toe_hi = toe_factor_bounds()
        v0, lo, hi = np.concatenate([v0, toe0]), np.concatenate([lo, toe_lo]), np.concatenate([hi, toe_hi])
    else:
        toe_index = -1
    resid, jac, fn = _residual_builder(model, posture, obs.freqs, freqs_am, mask, toe_index)
    am_mean = obs.am.mean(axis=0) if obs.am_per_subject else obs.am
    empty = np.zeros(0, complex)
    fit = lambda th0, mass, t, am: _one_fit(  # noqa: E731
        resid, jac, fn, th0, lo, hi, m.param_names, mass, t, am if use_am else empty, obs.freqs, freqs_am,
        np.flatnonzero(mask), am_weight, noise_passes,
    )
    average = fit(v0, float(obs.body_mass.mean()), obs.t.mean(axis=0), am_mean)
    subjects = []
    start = np.concatenate([average.theta, average.toe])
    for s, label in enumerate(obs.subjects):
        am_s = obs.am[s] if obs.am_per_subject else am_mean
        subjects.append(fit(start, float(obs.body_mass[s]), obs.t[s], am_s))
        if progress is not None:
            progress(s + 1, len(obs.subjects), label)
    return LsqResult(average=average, subjects=tuple(subjects), bound_factor=bound_factor)
