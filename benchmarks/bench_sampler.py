"""Benchmark: ESS per second of the slowest population-level parameter, three samplers, one posterior.

All three configurations sample the same hierarchical posterior (default synthetic
cohort, one posture, band 10-100 Hz, model fas8) with the same number of chains,
warm-up and draws, and the same chain method:

  1. ``bayesfoot``  - what ``bayesfoot.inference.calibrate`` does (``prepare_sampler`` then
     ``sample_posterior``): least-squares start, the package's default random-effect layout, mass
     matrix (``RunConfig.dense_mass``) and target acceptance, float64, max_tree_depth 8.
  2. ``numpyro``    - plain NumPyro NUTS defaults on the same model (same random effects),
     written non-centred, ``NUTS(model)`` with default arguments (diagonal mass,
     init_to_uniform, target_accept 0.8, max_tree_depth 10).
  3. ``blackjax``   - blackjax NUTS with Stan-style window adaptation on the *same* log
     density as 1 (same layout, same least-squares start, NumPyro's potential_fn),
     the target acceptance and max_num_doublings 8 of 1; it
     samples in float64; blackjax has no block-dense mass matrix, so it adapts a diagonal one
     (``--blackjax-mass dense`` for a full one).

Variants on the same model and layout (``--configs 1,4,5,6``), measured side by side; 4-6 vary
configuration 1's sampler call:
  4. ``dense-identity`` - dense mass blocks per subject and over the population sites,
                          adapted from the identity;
  5. ``dense-fisher``   - the same blocks started from the least-squares Gauss-Newton
                          information (``--dense-mass``; the default before the ablation);
  6. ``median-init``    - as 1, but chains start at init_to_median: no least-squares start.

Score: the minimum bulk ESS (ArviZ) over mu, tau, sigma_t and sigma_am, divided by the
sampler's wall time. The sampler wall time covers everything the sampler call does:
initialisation, JIT compilation, warm-up and draws (progress bars off). The
least-squares start of 1 and 3 is timed separately and counted in the "incl. start" column.

Usage:
  python benchmarks/bench_sampler.py                      # full benchmark (4 chains x 500 + 500)
  python benchmarks/bench_sampler.py --subjects 3 --chains 1 --warmup 30 --draws 30   # smoke test
  python benchmarks/bench_sampler.py --configs 1,4,5,6  # ablations
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import platform
import shlex
import sys
import time
import traceback
import warnings
from dataclasses import dataclass, field

CONFIGS = ("bayesfoot", "numpyro", "blackjax", "dense-identity", "dense-fisher", "median-init")
ALIASES = {"1": "bayesfoot", "2": "numpyro", "3": "blackjax", "4": "dense-identity", "5": "dense-fisher",
           "6": "median-init"}
DEFAULT_CONFIGS = CONFIGS[:3]
POP_SITES = ("mu", "tau", "sigma_t", "sigma_am")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--chains", type=int, default=4)
    ap.add_argument("--warmup", type=int, default=500)
    ap.add_argument("--draws", type=int, default=500)
    ap.add_argument("--posture", default="backward")
    ap.add_argument("--model", default="fas8")
    ap.add_argument("--band", type=float, nargs=2, default=(10.0, 100.0), metavar=("LO", "HI"))
    ap.add_argument("--subjects", type=int, default=None, help="use only the first N subjects (smoke tests)")
    ap.add_argument("--configs", default=",".join(DEFAULT_CONFIGS),
                    help="comma-separated subset of " + ",".join(CONFIGS) + " (or 1-7); default 1,2,3. "
                         "4-7 are variants of 1 on the same model (mass matrix, start, precision)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chain-method", choices=("sequential", "parallel"), default="sequential",
                    help="run chains one after another (default) or one per XLA host device; the same for all "
                         "configurations")
    ap.add_argument("--blackjax-mass", choices=("diag", "dense"), default="diag",
                    help="mass matrix blackjax adapts (it has no block-dense option)")
    args = ap.parse_args(argv)
    names = []
    for tok in args.configs.split(","):
        tok = tok.strip().lower()
        if not tok:
            continue
        name = ALIASES.get(tok, tok)
        if name not in CONFIGS:
            ap.error(f"--configs: unknown configuration {tok!r}; choose from {', '.join(CONFIGS)} or 1-6")
        if name not in names:
            names.append(name)
    if not names:
        ap.error("--configs: nothing selected")
    args.configs = [c for c in CONFIGS if c in names]
    for name in ("chains", "warmup", "draws"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be at least 1")
    if args.subjects is not None and args.subjects < 1:
        ap.error("--subjects must be at least 1")
    return args


@dataclass
class Result:
    name: str
    settings: str
    sampler_s: float = float("nan")
    start_s: float = 0.0
    min_ess: float = float("nan")
    worst: str = ""
    max_rhat: float = float("nan")
    divergences: int = 0
    steps_per_draw: float = float("nan")
    max_depth_share: float = float("nan")
    accept: float = float("nan")
    step_size: float = float("nan")
    total_steps: float = float("nan")
    error: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def ess_per_s(self) -> float:
        return self.min_ess / self.sampler_s

    @property
    def ess_per_s_incl_start(self) -> float:
        return self.min_ess / (self.sampler_s + self.start_s)

    @property
    def ess_per_kgrad(self) -> float:
        return self.min_ess / (self.total_steps / 1000.0)


def main(argv=None) -> int:
    args = parse_args(argv)
    print("command: " + shlex.join([os.path.basename(sys.executable)] + sys.argv))

    # XLA reads its host-device count when JAX initialises its backend: set it first.
    from bayesfoot.inference.sampling import configure_host_devices

    if args.chain_method == "parallel":
        configure_host_devices(args.chains)

    import arviz as az
    import jax
    import jax.numpy as jnp
    import numpy as np
    import numpyro
    from numpyro.infer import MCMC, NUTS, init_to_value
    from numpyro.infer.util import initialize_model

    from bayesfoot.data import load_default_cohort
    from bayesfoot.data.schema import is_synthetic
    from bayesfoot.inference.config import RunConfig
    from bayesfoot.inference.hierarchical import make_numpyro_model, model_inputs
    from bayesfoot.inference.observations import observations_from_dataset
    from bayesfoot.inference.run import prepare_sampler, sample_posterior
    from bayesfoot.inference.sampling import run_nuts
    from bayesfoot.models import get_model

    jnp.ones(1).block_until_ready()  # initialise the backend outside every timed region
    n_dev = jax.local_device_count()
    # run_nuts (configuration 1) goes parallel exactly when there is a device per chain; follow it everywhere
    parallel = args.chains > 1 and n_dev >= args.chains
    chain_method = "parallel" if parallel else "sequential"
    if args.chain_method == "parallel" and not parallel and args.chains > 1:
        print(f"note: --chain-method parallel asked for, but JAX sees {n_dev} device(s) for {args.chains} chains "
              "(XLA_FLAGS set elsewhere?); running all configurations sequentially")
    if args.chain_method == "sequential" and parallel:
        print(f"note: JAX already exposes {n_dev} devices (XLA_FLAGS), so bayesfoot's run_nuts runs chains in "
              "parallel; running all configurations in parallel for consistency")

    cfg = RunConfig(model=args.model, posture=args.posture, band_hz=tuple(args.band), chains=args.chains,
                    warmup=args.warmup, draws=args.draws, seed=args.seed)
    m = get_model(cfg.model)
    ds = load_default_cohort()
    n_all = ds.sizes["subject"]
    if args.subjects is not None:
        ds = ds.isel(subject=slice(0, args.subjects))
    obs = observations_from_dataset(ds, cfg.posture, cfg.band_hz, m.outputs, source="default cohort",
                                    stride=cfg.frequency_stride)
    use_am = cfg.use_apparent_mass and obs.am is not None
    pop_sites = [s for s in POP_SITES if s != "sigma_am" or use_am]
    n_dim = len(obs.subjects) * m.n_params + 2 * m.n_params + len(obs.areas) + int(use_am)

    label = "SYNTHETIC default cohort" if is_synthetic(ds) else "default cohort"
    print(f"data: {label}, {len(obs.subjects)} of {n_all} subjects, "
          f"posture {cfg.posture}, band {cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz ({len(obs.freqs)} fitted frequencies, "
          f"{len(obs.areas)} areas), apparent mass {'yes' if use_am else 'no'}; model {cfg.model}, "
          f"{n_dim} dimensions in theta, mu, tau and the noise scales (the toe, discrepancy and shear sites besides)")
    print(f"sampler: {args.chains} chain(s) x ({args.warmup} warm-up + {args.draws} draws), chains {chain_method}"
          f"{' (single chain)' if args.chains == 1 else ''}, seed {args.seed}; progress bars off")
    try:
        import blackjax

        bj_version = blackjax.__version__
    except ImportError:
        bj_version = "not installed"
    print(f"versions: python {platform.python_version()}, jax {jax.__version__}, numpyro {numpyro.__version__}, "
          f"blackjax {bj_version}, arviz {az.__version__}; device {jax.devices()[0].platform} x {n_dev}, "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores")
    print(f"score: min bulk ESS over {', '.join(pop_sites)} / sampler wall time (init + JIT compile + warm-up "
          "+ draws)")
    print(flush=True)

    coords = {"parameter": list(m.param_names), "area": list(obs.areas)}
    dims = {"mu": ["parameter"], "tau": ["parameter"], "sigma_t": ["area"]}

    def score(res: Result, samples: dict) -> None:
        post = {k: np.asarray(samples[k]) for k in pop_sites}
        az_log = getattr(az, "_log", None) or logging.getLogger("arviz")  # ArviZ's own (unregistered) logger
        level = az_log.level
        az_log.setLevel(logging.ERROR)  # one chain: "shape validation failed" (R-hat then nan)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                idata = az.from_dict(posterior=post, coords=coords, dims=dims)
                summ = az.summary(idata, var_names=pop_sites, kind="diagnostics")
        finally:
            az_log.setLevel(level)
        ess = summ["ess_bulk"].astype(float)
        res.min_ess = float(ess.min())
        res.worst = str(ess.idxmin())
        res.max_rhat = float(summ["r_hat"].astype(float).max())

    def sampler_stats(res: Result, stats: dict, max_depth: int) -> None:
        """Divergences, steps, depth share, acceptance and final step size from per-draw statistics (chain, draw)."""
        steps = np.asarray(stats["n_steps"], dtype=float)
        res.divergences = int(np.asarray(stats["diverging"]).sum())
        res.steps_per_draw = float(steps.mean())
        res.total_steps = float(steps.sum())
        res.max_depth_share = float(np.mean(steps >= 2**max_depth - 1))
        res.accept = float(np.asarray(stats["acceptance_rate"]).mean())
        if "step_size" in stats:
            res.step_size = float(np.mean(np.asarray(stats["step_size"])[:, -1]))

    def numpyro_stats(res: Result, mcmc: MCMC, max_depth: int) -> None:
        extra = mcmc.get_extra_fields(group_by_chain=True)
        sampler_stats(res, {"n_steps": extra["num_steps"], "diverging": extra["diverging"],
                            "acceptance_rate": extra["accept_prob"]}, max_depth)
        try:
            res.step_size = float(np.mean(np.asarray(mcmc.last_state.adapt_state.step_size)))
        except AttributeError:
            pass

    results: list[Result] = []
    lsq_cache: dict = {}

    def lsq_start():
        """prepare_sampler as calibrate calls it: LSQ start, random-effect layout, model (timed once)."""
        if not lsq_cache:
            t0 = time.perf_counter()
            # with dense_mass on, prepare_sampler also computes the Gauss-Newton inverse mass (config 5);
            # the model, layout and start are the same either way
            setup = prepare_sampler(ds, dataclasses.replace(cfg, dense_mass=True), source="default cohort",
                                    log=lambda s: None)
            lsq_cache.update(setup=setup, seconds=time.perf_counter() - t0)
            pooled = [n for j, n in enumerate(m.param_names) if j not in set(setup.varying.tolist())]
            print(f"  prepare_sampler (least-squares start): {lsq_cache['seconds']:.1f} s; pooled parameters: "
                  f"{', '.join(pooled) or 'none'}", flush=True)
        return lsq_cache

    def run_bayesfoot() -> Result:
        """The package's default sampler call, in its default precision."""
        mass = "dense mass blocks per subject and population" if cfg.dense_mass else "diagonal mass"
        res = Result("1 bayesfoot", f"LSQ init, random effects on informed parameters (centred), {mass}, "
                     f"float64, target {cfg.target_accept}, depth {cfg.max_tree_depth}")
        start = lsq_start()
        res.start_s = start["seconds"]
        setup = start["setup"]
        if not cfg.dense_mass:
            setup = setup._replace(inverse_mass=None)  # lsq_start computed the Gauss-Newton one for config 5
        t0 = time.perf_counter()
        samples, stats, _ = sample_posterior(setup, cfg, progress=False)
        res.sampler_s = time.perf_counter() - t0
        sampler_stats(res, stats, cfg.max_tree_depth)
        score(res, samples)
        return res

    def run_ablation(name: str, settings: str, run_cfg: RunConfig, use_init: bool, use_mass: bool) -> Result:
        """Configuration 1's model and layout with another mass matrix or start."""
        res = Result(name, settings)
        start = lsq_start()
        res.start_s = start["seconds"] if use_init or use_mass else 0.0
        setup = start["setup"]
        t0 = time.perf_counter()
        mcmc = run_nuts(setup.model_fn, run_cfg, init_values=setup.init if use_init else None,
                        inverse_mass=setup.inverse_mass if use_mass else None, progress=False)
        samples = jax.block_until_ready(mcmc.get_samples(group_by_chain=True))
        res.sampler_s = time.perf_counter() - t0
        numpyro_stats(res, mcmc, run_cfg.max_tree_depth)
        score(res, samples)
        return res

    dense_cfg = dataclasses.replace(cfg, dense_mass=True)

    def run_dense_identity() -> Result:
        return run_ablation("4 dense, identity", "as 1's model, dense mass blocks per subject and over the population "
                            "sites, adapted from the identity", dense_cfg, True, False)

    def run_dense_fisher() -> Result:
        return run_ablation("5 dense, Fisher", "as 4, the blocks started from the least-squares Gauss-Newton "
                            "information (--dense-mass)", dense_cfg, True, True)

    def run_median_init() -> Result:
        return run_ablation("6 median init", "as 1's model and sampler settings, but chains start at "
                            "init_to_median: no least-squares start", cfg, False, False)

    def run_numpyro_defaults() -> Result:
        res = Result("2 numpyro defaults", "same model as 1 (same random effects), written non-centred, "
                     "NUTS() defaults: init_to_uniform, diagonal mass, target 0.8, depth 10")
        setup = lsq_start()["setup"]  # only for the model's layout; its start values are not used
        inputs = model_inputs(setup.obs, cfg, np.zeros(len(setup.varying)), setup.varying)
        plain_fn = make_numpyro_model(m.response_function(cfg.posture), setup.prior, inputs, cfg.model_options())
        t0 = time.perf_counter()
        mcmc = MCMC(NUTS(plain_fn), num_warmup=args.warmup, num_samples=args.draws, num_chains=args.chains,
                    chain_method=chain_method, progress_bar=False)
        mcmc.run(jax.random.PRNGKey(args.seed), extra_fields=("diverging", "num_steps", "accept_prob"))
        samples = jax.block_until_ready(mcmc.get_samples(group_by_chain=True))
        res.sampler_s = time.perf_counter() - t0
        numpyro_stats(res, mcmc, 10)
        score(res, samples)
        return res

    def run_blackjax() -> Result:
        import blackjax
        from blackjax.adaptation.base import get_filter_adapt_info_fn

        dense = args.blackjax_mass == "dense"
        target, doublings = cfg.target_accept, cfg.max_tree_depth
        res = Result("3 blackjax", f"same log density, centring and LSQ start as 1; window adaptation, "
                     f"{'dense' if dense else 'diagonal'} mass, target {target}, max_num_doublings {doublings}")
        start = lsq_start()
        res.start_s = start["seconds"]
        model_fn = start["setup"].model_fn
        key = jax.random.PRNGKey(args.seed)

        t0 = time.perf_counter()
        info = initialize_model(key, model_fn, init_strategy=init_to_value(values=start["setup"].init))
        potential_fn, postprocess_fn = info.potential_fn, info.postprocess_fn
        z0 = info.param_info.z

        def logdensity(p):
            return -potential_fn(p)

        def one_chain(chain_key, z):
            k_warm, k_draw = jax.random.split(chain_key)
            warm = blackjax.window_adaptation(
                blackjax.nuts, logdensity, is_mass_matrix_diagonal=not dense, target_acceptance_rate=target,
                adaptation_info_fn=get_filter_adapt_info_fn(), max_num_doublings=doublings)
            (state, params), _ = warm.run(k_warm, z, num_steps=args.warmup)
            step = blackjax.nuts(logdensity, **params).step

            def body(st, k):
                st, inf = step(k, st)
                return st, (st.position, inf.is_divergent, inf.num_integration_steps,
                            inf.num_trajectory_expansions, inf.acceptance_rate)

            _, out = jax.lax.scan(body, state, jax.random.split(k_draw, args.draws))
            return out, params["step_size"]

        chain_keys = jax.random.split(key, args.chains)
        if parallel:
            zb = jax.tree.map(lambda x: jnp.broadcast_to(x, (args.chains,) + jnp.shape(x)), z0)
            out, step_size = jax.block_until_ready(jax.pmap(one_chain)(chain_keys, zb))
        else:
            fn = jax.jit(one_chain)
            per_chain = [jax.block_until_ready(fn(k, z0)) for k in chain_keys]
            out, step_size = jax.tree.map(lambda *xs: jnp.stack(xs), *per_chain)
        res.sampler_s = time.perf_counter() - t0

        positions, diverging, n_steps, n_doublings, accept = out
        flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), positions)
        constrained = jax.jit(jax.vmap(postprocess_fn))(flat)
        samples = {k: np.asarray(constrained[k]).reshape((args.chains, args.draws) + constrained[k].shape[1:])
                   for k in pop_sites}
        steps = np.asarray(n_steps, dtype=float)
        res.divergences = int(np.asarray(diverging).sum())
        res.steps_per_draw = float(steps.mean())
        res.total_steps = float(steps.sum())
        res.max_depth_share = float(np.mean(np.asarray(n_doublings) >= doublings))
        res.accept = float(np.asarray(accept).mean())
        res.step_size = float(np.mean(np.asarray(step_size)))
        score(res, samples)
        return res

    runners = {"bayesfoot": run_bayesfoot, "numpyro": run_numpyro_defaults, "blackjax": run_blackjax,
               "dense-identity": run_dense_identity, "dense-fisher": run_dense_fisher, "median-init": run_median_init}
    for name in args.configs:
        print(f"running {name} ...", flush=True)
        t0 = time.perf_counter()
        try:
            res = runners[name]()
        except Exception as exc:  # report a failed configuration and go on with the others
            traceback.print_exc()
            number = next(k for k, v in ALIASES.items() if v == name)
            res = Result(f"{number} {name}", "", error=f"{type(exc).__name__}: {exc}")
        results.append(res)
        print(f"  done in {time.perf_counter() - t0:.1f} s", flush=True)

    print()
    print("configurations:")
    for r in results:
        print(f"  {r.name:20s} {r.settings}")
    print()
    head = (f"{'config':20s} {'sampler s':>10s} {'start s':>8s} {'min ESS':>8s} {'(worst)':14s} {'ESS/s':>8s} "
            f"{'ESS/s incl':>10s} {'R-hat max':>9s} {'div':>5s} {'steps/draw':>10s} {'max depth':>9s} "
            f"{'accept':>6s} {'step':>8s} {'ESS/1k grad':>11s}")
    print(head)
    print("-" * len(head))
    for r in results:
        if r.error:
            print(f"{r.name:20s} FAILED: {r.error}")
            continue
        print(f"{r.name:20s} {r.sampler_s:10.1f} {r.start_s:8.1f} {r.min_ess:8.1f} {r.worst[:14]:14s} "
              f"{r.ess_per_s:8.3f} {r.ess_per_s_incl_start:10.3f} {r.max_rhat:9.3f} {r.divergences:5d} "
              f"{r.steps_per_draw:10.1f} {100 * r.max_depth_share:8.1f}% {r.accept:6.2f} {r.step_size:8.2e} "
              f"{r.ess_per_kgrad:11.3f}")
        for note in r.notes:
            print(f"{'':20s} note: {note}")
    print()
    print("columns: sampler s = wall time of the sampler call (init, JIT compile, warm-up, draws); start s = "
          "least-squares start (counted in 'ESS/s incl'); min ESS = lowest bulk ESS over the population "
          "parameters, (worst) = which one; steps/draw = mean leapfrog steps per draw (draws only); max depth = "
          "share of draws at the maximum tree depth; ESS/1k grad = min ESS per 1000 leapfrog steps of the draws")

    ok = {r.name[0]: r for r in results if not r.error}
    if "1" in ok:
        for other in "234567":
            if other in ok:
                r1, r2 = ok["1"], ok[other]
                print(f"ratio ESS/s  {r1.name} vs {r2.name}: {r1.ess_per_s / r2.ess_per_s:.2f}x "
                      f"(incl. start: {r1.ess_per_s_incl_start / r2.ess_per_s_incl_start:.2f}x)")
    for r in results:
        if r.error:
            continue
        warn = []
        if r.max_rhat > 1.01:
            warn.append(f"R-hat {r.max_rhat:.3f} > 1.01")
        if r.divergences:
            warn.append(f"{r.divergences} divergences")
        if r.max_depth_share > 0.05:
            warn.append(f"{100 * r.max_depth_share:.0f}% of draws at max tree depth")
        if warn:
            print(f"not converged / unreliable: {r.name}: {'; '.join(warn)} (its ESS/s is reported as measured)")
    if args.chains == 1:
        print("note: one chain - ArviZ reports no R-hat (nan); use --chains >= 2 for R-hat")
    return 1 if any(r.error for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
