"""Posterior-based insole design: minimise the expected band metric at a target area over new subjects.

New subjects θ = μ + τ⊙z are drawn from the posterior population (cohort-mean
body mass). The optimiser sees one fixed set of draws (common random numbers);
the reported reductions come from an independent set of draws, so they are not
flattered by the optimisation. Gradients by JAX, SLSQP from scipy.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize

from bayesfoot._jax import float64
from bayesfoot.design.materials import (
    CONTACT_AREA_M2,
    LOAD_SHARE,
    MaterialClass,
    check_material,
    get_material,
    region_loads_n,
)
from bayesfoot.design.objective import (
    DesignSpace,
    band_grid,
    band_metrics,
    direct_space,
    material_space,
    smooth_exceedance,
)
from bayesfoot.design.population import (
    RunPosterior,
    design_response_function,
    load_run_posterior,
    new_subject_thetas,
)
from bayesfoot.design.weighting import WEIGHTINGS, weighting_magnitude
from bayesfoot.errors import BayesfootError
from bayesfoot.models import get_model

FEASIBILITY_TOL = 1e-6


class DesignConfig(NamedTuple):
    """What to design and under which constraints (units in the names)."""

    target: str = "toes"
    band_hz: tuple[float, float] = (30.0, 40.0)
    weighting: str = "none"
    material: str = "pu"  # a catalogue class, or "direct" (k, c per region)
    per_region_material: bool = False
    thickness_mm: tuple[float, float] = (2.0, 12.0)
    max_compression_mm: float = 3.0
    max_strain: float = 0.3  # static strain W/(A·E′) (linear-viscoelastic range of soft foams)
    risk_alpha: float | None = None  # P(|T_target| > 1 somewhere in the band) ≤ alpha
    n_draws: int = 128  # draws the optimiser sees
    n_eval: int = 400  # independent draws for the reported numbers
    seed: int = 0
    area_m2: tuple[float, float, float] = tuple(CONTACT_AREA_M2.tolist())
    step_hz: float = 0.5
    modulus_range_pa: tuple[float, float] | None = None  # overrides the class range (a custom material)
    loss_factor_range: tuple[float, float] | None = None


class AreaSummary(NamedTuple):
    area: str
    barefoot_median: float
    insole_median: float
    reduction_median_pct: float
    reduction_q05_pct: float
    reduction_q95_pct: float
    p_helps: float


class DesignResult(NamedTuple):
    config: DesignConfig
    run: RunPosterior
    space: DesignSpace
    x: np.ndarray
    design: dict
    objective_barefoot: float
    objective_insole: float
    compression_mm: np.ndarray
    strain: np.ndarray | None
    p_exceed_barefoot: float
    p_exceed_insole: float
    areas: tuple[AreaSummary, ...]
    reduction_draws: np.ndarray  # (n_eval, A) fractional reduction 1 − m_insole/m_barefoot
    iterations: int
    message: str


def check_config(cfg: DesignConfig, outputs: tuple[str, ...]) -> None:
    """One-line errors for bad design settings."""
    if cfg.target not in outputs:
        raise BayesfootError(f"unknown target area {cfg.target!r}; the model's areas are {', '.join(outputs)}")
    if cfg.weighting not in WEIGHTINGS:
        raise BayesfootError(f"unknown weighting {cfg.weighting!r}; expected one of {', '.join(WEIGHTINGS)}")
    if cfg.material != "direct":
        get_material(cfg.material)
    for rng, name in ((cfg.modulus_range_pa, "modulus"), (cfg.loss_factor_range, "loss factor")):
        if rng is not None:
            check_material(**{"storage_modulus_pa" if name == "modulus" else "loss_factor": np.asarray(rng)})
            if rng[0] > rng[1]:
                raise BayesfootError(f"{name} range must satisfy min <= max, got {rng[0]:g} > {rng[1]:g}")
    lo, hi = cfg.thickness_mm
    if not (np.isfinite(lo) and np.isfinite(hi) and lo > 0):
        raise BayesfootError(f"insole thickness must be positive and finite [mm], got bounds {lo:g} {hi:g}")
    check_material(area_m2=cfg.area_m2)
    if not lo <= hi:
        raise BayesfootError(f"thickness bounds must satisfy min <= max, got {lo:g} > {hi:g} mm")
    if not (np.isfinite(cfg.max_compression_mm) and cfg.max_compression_mm > 0):
        raise BayesfootError(f"compression limit must be positive [mm], got {cfg.max_compression_mm}")
    if not (np.isfinite(cfg.max_strain) and cfg.max_strain > 0):
        raise BayesfootError(f"strain limit must be positive, got {cfg.max_strain}")
    if cfg.risk_alpha is not None and not 0 < cfg.risk_alpha < 1:
        raise BayesfootError(f"risk level alpha must lie in (0, 1), got {cfg.risk_alpha}")
    if cfg.n_draws < 2 or cfg.n_eval < 2:
        raise BayesfootError(f"need at least 2 posterior draws, got {cfg.n_draws} and {cfg.n_eval}")


def design_material(cfg: DesignConfig) -> MaterialClass:
    """The catalogue class, with its E′ / η ranges replaced where the configuration gives them."""
    mat = get_material(cfg.material)
    if cfg.modulus_range_pa is None and cfg.loss_factor_range is None:
        return mat
    return mat._replace(
        name=f"{mat.name}-custom", label=f"{mat.label}, user-set ranges",
        storage_modulus_pa=tuple(cfg.modulus_range_pa or mat.storage_modulus_pa),
        loss_factor=tuple(cfg.loss_factor_range or mat.loss_factor), source="user-set ranges")


def design_space(cfg: DesignConfig, thickness_mm: tuple[float, float] | None = None) -> DesignSpace:
    if cfg.material == "direct":
        return direct_space()
    return material_space(design_material(cfg), thickness_mm or cfg.thickness_mm, np.asarray(cfg.area_m2),
                          cfg.per_region_material)


class _Problem(NamedTuple):
    fun: Callable
    cons: Callable
    cons_jac: Callable
    metrics: Callable  # insole | None -> (m (D, A), max|T| (D, A))
    loads_n: np.ndarray


@lru_cache(maxsize=32)
def _compiled(response_fn, to_insole, modulus_pa, target: int, with_risk: bool, with_strain: bool):
    """Jitted objective (value and gradient), constraints and their Jacobian, metrics; data passed as arguments.

    Cached on the (cached) model and design-space functions, so the trade-off's
    re-optimisations and the evaluation reuse one compilation per shape.
    """

    def metrics(insole, data):
        return band_metrics(response_fn, insole, data["thetas"], data["mass"], data["freqs"], data["w2"])

    def objective(x, data):
        mm, _ = metrics(to_insole(x), data)
        return mm[:, target].mean()

    def constraints(x, data):  # each entry ≥ 0 when satisfied
        ins = to_insole(x)
        g = [data["max_compression_mm"] - 1e3 * data["loads"] / ins.k]
        if with_strain:
            g.append(data["max_strain"] - data["loads"] / (data["area"] * modulus_pa(x)))
        if with_risk:
            _, peak = metrics(ins, data)
            g.append(jnp.atleast_1d(data["alpha"] - smooth_exceedance(peak[:, target])))
        return jnp.concatenate(g)

    return (jax.jit(jax.value_and_grad(objective)), jax.jit(constraints), jax.jit(jax.jacfwd(constraints)),
            jax.jit(metrics))


def _problem(run: RunPosterior, cfg: DesignConfig, space: DesignSpace, thetas, freqs) -> _Problem:
    m = get_model(run.model)
    loads = region_loads_n(run.mean_body_mass_kg, LOAD_SHARE)
    vg, cons, jac, metrics = _compiled(design_response_function(run), space.to_insole, space.modulus_pa,
                                       m.outputs.index(cfg.target), cfg.risk_alpha is not None,
                                       space.modulus_pa is not None)
    data = {
        "thetas": jnp.asarray(thetas), "mass": jnp.asarray(run.mean_body_mass_kg), "freqs": jnp.asarray(freqs),
        "w2": jnp.asarray(weighting_magnitude(freqs, cfg.weighting) ** 2), "loads": jnp.asarray(loads),
        "area": jnp.asarray(cfg.area_m2), "max_compression_mm": jnp.asarray(cfg.max_compression_mm),
        "max_strain": jnp.asarray(cfg.max_strain),
        "alpha": jnp.asarray(cfg.risk_alpha if cfg.risk_alpha is not None else 1.0),
    }

    def fun(x):
        v, g = vg(jnp.asarray(x), data)
        return float(v), np.asarray(g, dtype=float)

    return _Problem(fun, lambda x: np.asarray(cons(jnp.asarray(x), data)),
                    lambda x: np.asarray(jac(jnp.asarray(x), data)), lambda ins: metrics(ins, data), loads)


def _starts(space: DesignSpace) -> list[np.ndarray]:
    """Centre, soft-and-thick and stiff-and-thin corners (material), or centre and soft (direct)."""
    lo, hi = space.lower, space.upper
    starts = [0.5 * (lo + hi)]
    if space.kind == "material":
        n_mat = (len(lo) - 3) // 2
        soft = 0.8 * lo + 0.2 * hi
        soft[2 * n_mat:] = 0.2 * lo[2 * n_mat:] + 0.8 * hi[2 * n_mat:]
        stiff = 0.2 * lo + 0.8 * hi
        stiff[2 * n_mat:] = 0.8 * lo[2 * n_mat:] + 0.2 * hi[2 * n_mat:]
        starts += [soft, stiff]
    else:
        starts.append(0.7 * lo + 0.3 * hi)
    return starts


def _optimise(problem: _Problem, space: DesignSpace, starts, max_iter: int = 200):
    best = None
    bounds = list(zip(space.lower, space.upper))
    for x0 in starts:
        res = minimize(problem.fun, x0, jac=True, method="SLSQP", bounds=bounds,
                       constraints=[{"type": "ineq", "fun": problem.cons, "jac": problem.cons_jac}],
                       options={"maxiter": max_iter, "ftol": 1e-9})
        x = np.clip(res.x, space.lower, space.upper)
        feasible = bool(np.all(problem.cons(x) >= -FEASIBILITY_TOL))
        value = problem.fun(x)[0]
        key = (not feasible, value)
        if best is None or key < best[0]:
            best = (key, x, res)
    (infeasible, _), x, res = best
    return x, not infeasible, res


def _summaries(outputs, m_bare, m_ins) -> tuple[tuple[AreaSummary, ...], np.ndarray]:
    red = 1.0 - m_ins / m_bare
    rows = []
    for a, name in enumerate(outputs):
        q05, q50, q95 = np.quantile(red[:, a], [0.05, 0.5, 0.95])
        rows.append(AreaSummary(name, float(np.median(m_bare[:, a])), float(np.median(m_ins[:, a])),
                                100 * float(q50), 100 * float(q05), 100 * float(q95), float(np.mean(red[:, a] > 0))))
    return tuple(rows), red


@float64
def design_insole(
    run_path: str | os.PathLike | RunPosterior, cfg: DesignConfig, posture: str | None = None,
    expect_model: str | None = None, log: Callable[[str], None] = print, accept_failed_run: bool = False,
) -> DesignResult:
    """Choose the insole that minimises the posterior expected band metric at ``cfg.target``.

    A run file that failed its convergence checks is refused unless ``accept_failed_run``.
    """
    run = (run_path if isinstance(run_path, RunPosterior)
           else load_run_posterior(run_path, posture, expect_model, accept_failed_run))
    m = get_model(run.model)
    check_config(cfg, m.outputs)
    freqs = band_grid(cfg.band_hz, run.band_hz, cfg.step_hz)
    space = design_space(cfg)
    thetas = new_subject_thetas(run, cfg.n_draws, cfg.seed)
    problem = _problem(run, cfg, space, thetas, freqs)
    log(f"optimising {len(space.names)} insole variables over {cfg.n_draws} posterior new-subject draws "
        f"({m.name}, {run.posture}, {cfg.target} {cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz) ...")
    x, feasible, res = _optimise(problem, space, _starts(space))
    if not feasible:
        g = problem.cons(x)
        raise BayesfootError(
            f"no insole in the design space meets the constraints (worst constraint violated by {-g.min():.3g}); "
            "relax --max-compression / --max-strain / --risk-alpha or widen --thickness")
    return evaluate_design(run, cfg, space, x, freqs, iterations=int(res.nit), message=str(res.message))


@float64
def evaluate_design(run: RunPosterior, cfg: DesignConfig, space: DesignSpace, x, freqs, iterations: int = 0,
                    message: str = "") -> DesignResult:
    """Posterior reductions of design ``x`` on independent new-subject draws."""
    m = get_model(run.model)
    target = m.outputs.index(cfg.target)
    thetas = new_subject_thetas(run, cfg.n_eval, cfg.seed + 1)
    problem = _problem(run, cfg, space, thetas, freqs)
    ins = space.to_insole(jnp.asarray(x))
    m_bare, pk_bare = (np.asarray(v) for v in problem.metrics(None))
    m_ins, pk_ins = (np.asarray(v) for v in problem.metrics(ins))
    areas, red = _summaries(m.outputs, m_bare, m_ins)
    k = np.asarray(ins.k)
    strain = None
    if space.modulus_pa is not None:
        strain = problem.loads_n / (np.asarray(cfg.area_m2) * np.asarray(space.modulus_pa(jnp.asarray(x))))
    return DesignResult(
        config=cfg, run=run, space=space, x=np.asarray(x), design=space.describe(x),
        objective_barefoot=float(m_bare[:, target].mean()), objective_insole=float(m_ins[:, target].mean()),
        compression_mm=1e3 * problem.loads_n / k, strain=strain,
        p_exceed_barefoot=float(np.mean(pk_bare[:, target] > 1)), p_exceed_insole=float(np.mean(pk_ins[:, target] > 1)),
        areas=areas, reduction_draws=red, iterations=iterations, message=message,
    )


def thickness_tradeoff(result: DesignResult, max_thickness_mm, log: Callable[[str], None] = print) -> list[dict]:
    """Re-optimise with the thickness capped at each value; reductions per area on the evaluation draws."""
    cfg, run = result.config, result.run
    if cfg.material == "direct":
        raise BayesfootError("a thickness trade-off needs a material design (not --material direct)")
    freqs = band_grid(cfg.band_hz, run.band_hz, cfg.step_hz)
    thetas = new_subject_thetas(run, cfg.n_draws, cfg.seed)
    rows, x_prev = [], None
    for i, h_max in enumerate(sorted(float(h) for h in max_thickness_mm)):
        log(f"trade-off {i + 1}/{len(max_thickness_mm)}: thickness <= {h_max:g} mm")
        space = design_space(cfg, (cfg.thickness_mm[0], max(h_max, cfg.thickness_mm[0])))
        problem = _problem(run, cfg, space, thetas, freqs)
        starts = _starts(space) + ([np.clip(x_prev, space.lower, space.upper)] if x_prev is not None else [])
        x, feasible, _ = _optimise(problem, space, starts)
        x_prev = x
        ev = evaluate_design(run, cfg, space, x, freqs)
        row = {"max_thickness_mm": h_max, "feasible": feasible,
               "thickness_mm": ev.design.get("thickness_mm"), "max_compression_mm": float(ev.compression_mm.max())}
        for a in ev.areas:
            row |= {f"{a.area}_reduction_median_pct": a.reduction_median_pct,
                    f"{a.area}_reduction_q05_pct": a.reduction_q05_pct,
                    f"{a.area}_reduction_q95_pct": a.reduction_q95_pct, f"{a.area}_p_helps": a.p_helps}
        rows.append(row)
    return rows


def predictive_bands(result: DesignResult, freqs_hz, quantiles=(0.05, 0.5, 0.95)) -> tuple[np.ndarray, np.ndarray]:
    """Quantiles of |T| over the evaluation draws, barefoot and with the insole: each (Q, F, A)."""
    run, cfg = result.run, result.config
    fn = jax.jit(jax.vmap(design_response_function(run), in_axes=(0, None, None, None)))
    thetas = jnp.asarray(new_subject_thetas(run, cfg.n_eval, cfg.seed + 1))
    f = jnp.asarray(freqs_hz, dtype=float)
    ins = result.space.to_insole(jnp.asarray(result.x))
    bare = np.abs(np.asarray(fn(thetas, run.mean_body_mass_kg, f, None)[0]))
    shod = np.abs(np.asarray(fn(thetas, run.mean_body_mass_kg, f, ins)[0]))
    q = np.asarray(quantiles)
    return np.quantile(bare, q, axis=0), np.quantile(shod, q, axis=0)


__all__ = ["AreaSummary", "DesignConfig", "DesignResult", "design_insole", "evaluate_design",
           "predictive_bands", "thickness_tradeoff"]
