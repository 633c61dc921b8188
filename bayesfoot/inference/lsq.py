"""The thesis's method as a baseline: bounded least squares per subject and on the average.

Each fit minimises the squared complex residuals of the area transmissibilities
in the band (and, optionally, of the apparent mass) over log-parameters inside
the thesis's hard bounds [V0/n, n·V0] (thesis §2.4.6), with scipy's
trust-region reflective solver and an exact JAX Jacobian. The thesis error
ε = sqrt(mean_f |T̃(f) − T(f)|²) (thesis §2.4.4) is reported per area.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

from bayesfoot.inference.observations import Observations
from bayesfoot.models import get_model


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


class LsqResult(NamedTuple):
    average: LsqFit
    subjects: tuple[LsqFit, ...]
    bound_factor: float


def thesis_epsilon(t_model: np.ndarray, t_data: np.ndarray, axis: int = 0) -> np.ndarray:
    """ε = sqrt(mean |T̃ − T|²) over frequencies (thesis §2.4.4)."""
    return np.sqrt(np.mean(np.abs(np.asarray(t_model) - np.asarray(t_data)) ** 2, axis=axis))


def _residual_builder(
    model: str, posture: str, freqs: np.ndarray, freqs_am: np.ndarray, am_weight: float, area_mask: np.ndarray
):
    fn = get_model(model).response_function(posture)
    n_t = len(freqs)
    f_all = jnp.asarray(np.concatenate([freqs, freqs_am]))
    fitted = np.flatnonzero(area_mask)

    def resid(theta, body_mass, t_obs, am_obs):
        t, am = fn(theta, body_mass, f_all)
        parts = [(t[:n_t, fitted] - t_obs[:, fitted]).ravel()]
        if len(freqs_am):
            parts.append(am_weight * (am[n_t:] - am_obs))
        r = jnp.concatenate(parts)
        return jnp.concatenate([r.real, r.imag])

    return jax.jit(resid), jax.jit(jax.jacfwd(resid)), jax.jit(fn)


def _one_fit(resid, jac, fn, theta0, lo, hi, names, mass, t_obs, am_obs, freqs, freqs_am) -> LsqFit:
    args = (mass, t_obs, am_obs)
    sol = least_squares(
        lambda th: np.asarray(resid(th, *args)),
        np.clip(theta0, lo + 1e-9, hi - 1e-9),
        jac=lambda th: np.asarray(jac(th, *args)),
        bounds=(lo, hi),
        method="trf",
        x_scale="jac",
        max_nfev=200,
    )
    n_t = len(freqs)
    t, am = fn(sol.x, mass, jnp.asarray(np.concatenate([freqs, freqs_am])))
    eps = thesis_epsilon(np.asarray(t[:n_t]), t_obs)
    eps_am = float(thesis_epsilon(np.asarray(am[n_t:]), am_obs)) if len(freqs_am) else float("nan")
    dof = max(sol.fun.size - sol.x.size, 1)
    s2 = max(2 * sol.cost / dof, 1e-300)
    fisher = sol.jac.T @ sol.jac / s2
    try:
        sd = np.sqrt(np.clip(np.diag(np.linalg.inv(fisher)), 0, None))
    except np.linalg.LinAlgError:
        sd = np.full(sol.x.shape, np.nan)
    tol = 1e-6
    bound = tuple(n for n, x, a, b in zip(names, sol.x, lo, hi) if x <= a + tol or x >= b - tol)
    return LsqFit(sol.x, eps, eps_am, float(sol.cost), sd, fisher, bound, bool(sol.success))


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
) -> LsqResult:
    """Bounded least squares on the averaged response and on each subject.

    The averaged fit uses the complex mean of the subjects' area responses, the mean
    body mass and the cohort-mean apparent mass; subject fits use their own data
    (their own apparent mass when measured per subject, otherwise the cohort mean).
    ``area_mask`` (A,): areas with weight 0 are left out of the residuals (ε is still
    reported for every area).
    """
    m = get_model(model)
    v0 = m.default_log_params(posture) if theta0 is None else np.asarray(theta0, float)
    lo, hi = v0 - np.log(bound_factor), v0 + np.log(bound_factor)
    use_am = use_apparent_mass and obs.am is not None
    freqs_am = obs.freqs_am if use_am else np.zeros(0)
    mask = np.ones(len(obs.areas)) if area_mask is None else np.asarray(area_mask)
    resid, jac, fn = _residual_builder(model, posture, obs.freqs, freqs_am, am_weight, mask)
    am_mean = obs.am.mean(axis=0) if obs.am_per_subject else obs.am
    empty = np.zeros(0, complex)
    fit = lambda th0, mass, t, am: _one_fit(  # noqa: E731
        resid, jac, fn, th0, lo, hi, m.param_names, mass, t, am if use_am else empty, obs.freqs, freqs_am
    )
    average = fit(v0, float(obs.body_mass.mean()), obs.t.mean(axis=0), am_mean)
    subjects = []
    for s, label in enumerate(obs.subjects):
        am_s = obs.am[s] if obs.am_per_subject else am_mean
        subjects.append(fit(average.theta, float(obs.body_mass[s]), obs.t[s], am_s))
        if progress is not None:
            progress(s + 1, len(obs.subjects), label)
    return LsqResult(average=average, subjects=tuple(subjects), bound_factor=bound_factor)
