"""Run NUTS (NumPyro) and check its diagnostics."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from typing import NamedTuple

import arviz as az
import jax
import numpy as np
from numpyro.infer import NUTS, init_to_median, init_to_value

from bayesfoot.errors import BayesfootError
from bayesfoot.inference.chunked import ChunkedRun, run_chunked
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.hierarchical import SUBJECT_SITE_PREFIX, subject_site, toe_subject_site
from bayesfoot.inference.progress import ChainMonitor, Report, progress_mode

POPULATION_SITES = ("mu", "tau", "sigma_t", "sigma_am", "gain_sd", "gain_slope_sd", "toe_fr_hz",
                    "toe_zeta", "toe_fr_sd", "toe_zeta_sd", "am_delta", "omega")
POPULATION_BLOCK = ("mu", "tau_re", "sigma_t")
#: further sites of the dense population block, in this order, when the model has them
OPTIONAL_POPULATION_SITES = ("sigma_am", "gain_sd", "gain_slope_sd", "toe_fr_hz", "toe_zeta",
                             "toe_fr_sd", "toe_zeta_sd", "am_delta", "delta",
                             "omega_re")


def configure_host_devices(chains: int) -> None:
    """Expose one XLA CPU device per chain so chains run in parallel (before JAX starts)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={max(chains, 1)}".strip()


def mass_blocks(model_fn, cfg: RunConfig, trace: dict | None = None) -> list[tuple[str, ...]] | bool:
    """Dense mass blocks: one over the population-level sites (unless ``cfg.dense_population`` is False: then
    they are diagonal), one per subject (:func:`subject_block`). ``trace``: the model's :func:`model_trace`,
    if already made."""
    if not cfg.dense_mass:
        return False
    latent = latent_sites(model_fn, trace)
    pop = POPULATION_BLOCK + tuple(s for s in OPTIONAL_POPULATION_SITES if s in latent)
    n_sub = sum(k.startswith(SUBJECT_SITE_PREFIX) for k in latent)
    return ([pop] if cfg.dense_population else []) + [subject_block(s, latent) for s in range(n_sub)]


def model_trace(model_fn) -> dict:
    """One trace of the model, made as NumPyro's initialisation makes it (values from ``init_to_uniform``), so a
    site with an improper prior, which cannot be sampled (the sheared subject sites with non-centred
    components), is traced too."""
    from numpyro import handlers
    from numpyro.infer import init_to_uniform

    return handlers.trace(handlers.substitute(handlers.seed(model_fn, 0), substitute_fn=init_to_uniform)).get_trace()


def latent_sites(model_fn, trace: dict | None = None) -> list[str]:
    """Names of the model's sampled (unobserved) sites (from ``trace``, or a new :func:`model_trace`)."""
    trace = model_trace(model_fn) if trace is None else trace
    return [k for k, v in trace.items() if v["type"] == "sample" and not v.get("is_observed", False)]


def subject_block(s: int, sites) -> tuple[str, ...]:
    """Subject s's dense mass block: its θ̃ site, and its toe log-values when ``sites`` has them
    (``toe_resonance_per_subject``), which trade off against its front-of-foot parameters."""
    return (subject_site(s),) + ((toe_subject_site(s),) if toe_subject_site(s) in sites else ())


def diagonal_outside(inverse_mass: dict, dense: list[tuple[str, ...]]) -> dict:
    """``inverse_mass`` with each block that is not in ``dense`` reduced to its diagonal."""
    return {k: (v if k in dense else np.diagonal(v) if np.ndim(v) == 2 else v) for k, v in inverse_mass.items()}


def check_mass_windows(blocks: list[tuple[tuple[str, ...], int]], warmup: int) -> None:
    """Refuse unregularised dense blocks that the warm-up's shortest mass window cannot estimate.

    ``blocks``: (sites, number of values) per dense block. NumPyro adapts the mass matrix in the slow windows of
    :func:`numpyro.infer.hmc_util.build_adaptation_schedule` (the shortest has 25 draws at 150, 200, 500, 1000
    and 5000 warm-up iterations); a window of n draws gives a covariance of rank at most n − 1, so a block of n or
    more values is singular without the regularisation. A ``posture_deviation`` run so made (blocks of 30
    values) had a step size of 1e-213 and every transition divergent (BENCHMARKS.md §2b).
    """
    from numpyro.infer.hmc_util import build_adaptation_schedule

    slow = build_adaptation_schedule(warmup)[1:-1]
    if not slow:
        return
    shortest = min(w.end - w.start + 1 for w in slow)
    for sites, size in blocks:
        if size >= shortest:
            raise BayesfootError(
                f"regularize_mass = false: the dense mass block of {', '.join(sites)} holds {size} values, but "
                f"the warm-up's shortest mass window has {shortest} draws, so its covariance estimate would be "
                f"singular: keep the regularisation (regularize_mass) or use smaller blocks")


def run_nuts(
    model_fn, cfg: RunConfig, init_values: dict | None = None, inverse_mass: dict | None = None,
    progress: Report | bool | None = None, log: Callable[[str], None] | None = None,
) -> ChunkedRun:
    """Sample the posterior: diagonal mass, or (``cfg.dense_mass``) dense blocks per subject and population.

    ``inverse_mass``: a start by blocks of sites; a block the sampler keeps diagonal starts at its diagonal.
    ``progress``: called on the host with each chain's progress between chunks of iterations
    (:mod:`~bayesfoot.inference.chunked`); True: shown by a :class:`~bayesfoot.inference.progress.ChainMonitor`
    (bars on a terminal); None or False: not reported. The draws do not depend on it, and are those of
    ``numpyro.infer.MCMC`` for the seed. After ``cfg.draws`` the chains go on while :func:`more_draws` asks for
    more, up to ``cfg.max_draws``; each extension is announced through ``log``.
    """
    trace = model_trace(model_fn) if cfg.dense_mass else None  # one trace for the blocks and their sizes
    dense = mass_blocks(model_fn, cfg, trace)
    if inverse_mass is not None:
        dense = dense or []  # NumPyro reads a start by blocks only with a list of dense ones
        inverse_mass = diagonal_outside(inverse_mass, dense)
    if dense and not cfg.regularize_mass:
        sizes = {k: int(np.size(v["value"])) for k, v in trace.items()}
        check_mass_windows([(b, sum(sizes[k] for k in b)) for b in dense], cfg.warmup)
    init = init_to_value(values=init_values) if init_values else init_to_median(num_samples=15)
    options = dict(inverse_mass_matrix=inverse_mass, target_accept_prob=cfg.target_accept,
                   max_tree_depth=cfg.max_tree_depth, dense_mass=dense, regularize_mass_matrix=cfg.regularize_mass,
                   init_strategy=init)
    kernel = NUTS(model_fn, **options)
    parallel = jax.local_device_count() >= cfg.chains
    monitor = ChainMonitor(cfg.chains, cfg.warmup, cfg.draws, progress_mode(True)) if progress is True else None
    report = monitor or progress or None
    try:
        return run_chunked(kernel, cfg.seed, cfg.chains, cfg.warmup, cfg.draws, parallel, report,
                           more=lambda draws: more_draws(draws, cfg.max_draws, log))
    finally:
        if monitor is not None:
            monitor.close()


class Diagnostics(NamedTuple):
    """Convergence summary over population-level parameters."""

    max_rhat: float
    min_ess_bulk: float
    min_ess_tail: float
    divergences: int
    tree_depth_saturation: float  # share of draws that hit max tree depth
    min_ebfmi: float
    worst: str  # the population parameter with the lowest bulk ESS
    failures: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.failures


def population_summary(idata: az.InferenceData, sites: tuple[str, ...] = POPULATION_SITES, **summary_options):
    """``az.summary`` of those of ``sites`` the run holds that vary over the draws (``summary_options`` passed on),
    unrounded (ArviZ rounds to two decimals by default, which would pass an R-hat of 1.0149 as 1.01).

    Pooled parameters have τ ≡ 0: their R-hat is 0/0, and there is nothing to diagnose or compare.
    """
    post = idata.posterior
    names = [v for v in sites if v in post]
    with warnings.catch_warnings():  # the 0/0 R-hats of τ ≡ 0, dropped below
        warnings.simplefilter("ignore", RuntimeWarning)
        summ = az.summary(idata, var_names=names, **({"round_to": "none"} | summary_options))
    spread = np.concatenate([post[v].std(("chain", "draw")).values.ravel() for v in names])
    return summ[spread > 0]


#: the convergence checks' limits: worst R-hat, lowest bulk ESS, share of draws at the maximum tree depth, lowest E-BFMI
RHAT_MAX, ESS_MIN, DEPTH_SHARE_MAX, EBFMI_MIN = 1.01, 400.0, 0.05, 0.3
#: an extension of the draws aims at this multiple of the bulk ESS the checks need, and adds at least this share of
#: the draws so far (:func:`more_draws`)
EXTEND_MARGIN, EXTEND_MIN_SHARE = 1.1, 0.25


def draws_convergence(draws: dict) -> tuple[float, float, str] | None:
    """(max R-hat, min bulk ESS, the site of the lowest ESS) of the population sites in ``draws`` (chain, draw,
    ...), as :func:`diagnose` computes them from a run file (a joint model's ``mu`` is ``mu_posture``); None for a
    model without them."""
    post = {k: np.asarray(draws["mu_posture" if k == "mu" and "mu_posture" in draws else k])
            for k in POPULATION_SITES if k in draws}
    if not post:
        return None
    summ = population_summary(az.from_dict(posterior=post), kind="diagnostics")
    return float(summ["r_hat"].max()), float(summ["ess_bulk"].min()), str(summ["ess_bulk"].idxmin())


def more_draws(draws: dict, max_draws: int, log: Callable[[str], None] | None = None,
               rhat_max: float = RHAT_MAX, ess_min: float = ESS_MIN) -> int:
    """How many more draws each chain takes before the checks on R-hat and bulk ESS (:func:`draws_convergence`)
    are judged again: 0 when they pass, when ``max_draws`` per chain are drawn or when the model has no population
    sites. Else, with n draws so far and bulk ESS e, n·(ess_min/e)·:data:`EXTEND_MARGIN` − n (the ESS grows in
    proportion to the draws), at least :data:`EXTEND_MIN_SHARE`·n, at most ``max_draws`` − n."""
    n = next(iter(draws.values())).shape[1]
    checks = draws_convergence(draws) if n < max_draws else None
    if checks is None:
        return 0
    rhat, ess, worst = checks
    if rhat <= rhat_max and ess >= ess_min:
        return 0
    target = n * max(ess_min / max(ess, 1.0), 1.0) * EXTEND_MARGIN
    extra = int(min(max(np.ceil(target - n), np.ceil(EXTEND_MIN_SHARE * n)), max_draws - n))
    if log is not None:
        log(f"stage: after {n} draws per chain R-hat {rhat:.3f}, bulk ESS {ess:.0f} ({worst}): "
            f"going on to {n + extra} (max_draws {max_draws})")
    return extra


def diagnose(idata: az.InferenceData, cfg: RunConfig, rhat_max: float = RHAT_MAX, ess_min: float = ESS_MIN
             ) -> Diagnostics:
    summ = population_summary(idata, kind="diagnostics")
    stats = idata.sample_stats
    div = int(stats["diverging"].sum())
    depth = np.log2(stats["n_steps"].values + 1)
    sat = float(np.mean(depth >= cfg.max_tree_depth - 1e-9))
    bfmi = np.atleast_1d(az.bfmi(idata))
    fails = []
    max_rhat = float(summ["r_hat"].max())
    min_bulk = float(summ["ess_bulk"].min())
    min_tail = float(summ["ess_tail"].min())
    if max_rhat > rhat_max:
        fails.append(f"R-hat {max_rhat:.3f} > {rhat_max} ({summ['r_hat'].idxmax()})")
    if min_bulk < ess_min:
        fails.append(f"bulk ESS {min_bulk:.0f} < {ess_min:.0f} ({summ['ess_bulk'].idxmin()})")
    if div:
        fails.append(f"{div} divergent transitions")
    if sat > DEPTH_SHARE_MAX:
        fails.append(f"{100 * sat:.0f}% of draws hit the maximum tree depth {cfg.max_tree_depth}")
    if np.min(bfmi) < EBFMI_MIN:
        fails.append(f"E-BFMI {np.min(bfmi):.2f} < {EBFMI_MIN}")
    return Diagnostics(
        max_rhat=max_rhat,
        min_ess_bulk=min_bulk,
        min_ess_tail=min_tail,
        divergences=div,
        tree_depth_saturation=sat,
        min_ebfmi=float(np.min(bfmi)),
        worst=str(summ["ess_bulk"].idxmin()),
        failures=tuple(fails),
    )
