"""Benchmark: cost and accuracy of the NUTS kernel's work unit, the log posterior and its gradient.

NUTS spends nearly all its time in value-and-gradient calls of the potential energy
U = −log posterior (one per leapfrog step), so the cost of one call, times the steps
per draw, is the sampler's cost. This script times that call for four kernel
variants on the *same* posterior (default SYNTHETIC cohort, fas8, band 10–100 Hz,
apparent mass per subject, the default random-effect layout) at the same points
(the least-squares start and small perturbations of it), side by side in one run:

  1. default      structure-exploiting unrolled LDLᵀ solve (bayesfoot.models.solve), float64
  2. dense        batched dense ``jnp.linalg.solve`` of the same systems, float64
  3. default f32  the default solve in float32 / complex64
  4. dense f32    the dense solve in float32 / complex64

and reports each call's median time, the speed-ups (1 vs 2: the structured solve;
3 vs 1: float32), and the error of U and ∇U against variant 1. float32 is switched
on by turning JAX's x64 mode off and rebuilding the model, so every array and
constant of the traced computation is float32.

With --nuts-draws N (default 500) the two structured-solve variants also run one NUTS chain
(N warm-up + N draws) each, to compare their speed and posterior means (float32 accuracy).

Usage: python benchmarks/bench_kernel.py [--posture backward] [--subjects N] [--repeats 30] [--points 8]
       [--nuts-draws 500]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pickle
import platform
import shlex
import subprocess
import sys
import tempfile
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_response import dense_response  # noqa: E402

from bayesfoot._jax import use_float64  # noqa: E402
from bayesfoot.data import load_default_cohort  # noqa: E402
from bayesfoot.data.schema import is_synthetic  # noqa: E402
from bayesfoot.inference.config import RunConfig  # noqa: E402
from bayesfoot.inference.hierarchical import make_numpyro_model, model_inputs  # noqa: E402
from bayesfoot.inference.run import prepare_sampler  # noqa: E402
from bayesfoot.models import get_model  # noqa: E402

use_float64()  # the physics in float64 (bayesfoot._jax)


def median_time(fn, x, repeats: int) -> float:
    """Median wall time [s] of ``fn(x)`` over ``repeats`` calls after one warm-up (compilation) call."""
    jax.block_until_ready(fn(x))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(x))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def build_model(state: dict, solver: str):
    """The NumPyro model of the default run, with the default or a dense solve, from host arrays."""
    cfg = state["cfg"]
    m = get_model(cfg.model)
    inputs = model_inputs(state["obs"], cfg, state["centring"], state["varying"], state["pairs"],
                          state["whiten"])  # as prepare_sampler builds them
    response = m.response_function(cfg.posture) if solver == "default" else dense_response(
        m.linear_model(cfg.posture))
    return make_numpyro_model(response, state["prior"], inputs, cfg.model_options())


def potential_value_and_grad(state: dict, solver: str):
    """Jitted value-and-gradient of U on a flat vector, and its ``unravel``, for one kernel variant.

    The model is built here from host (numpy) arrays, so it is traced in the dtype mode in force.
    """
    from numpyro.infer import init_to_value
    from numpyro.infer.util import initialize_model

    model_fn = build_model(state, solver)
    info = initialize_model(jax.random.PRNGKey(0), model_fn, init_strategy=init_to_value(values=state["init"]))
    _, unravel = ravel_pytree(info.param_info.z)
    potential = info.potential_fn
    return jax.jit(jax.value_and_grad(lambda v: potential(unravel(v))))


def measure_variant(state_file: str, solver: str, dtype: str, repeats: int, out_file: str, nuts_draws: int) -> None:
    """Child process: one variant, in a fresh JAX whose x64 mode is set before anything is traced."""
    jax.config.update("jax_enable_x64", dtype == "float64")
    warnings.filterwarnings("ignore", message="Explicitly requested dtype")  # float32 mode truncates on purpose
    with open(state_file, "rb") as fh:
        state = pickle.load(fh)
    vg = potential_value_and_grad(state, solver)
    xs = [jnp.asarray(p, dtype=dtype) for p in state["points"]]
    vals = [vg(x) for x in xs]
    t = float(np.median([median_time(vg, x, repeats) for x in xs[:2]]))
    out = {"u": np.array([float(v) for v, _ in vals]), "g": np.array([np.asarray(gr, dtype=np.float64)
                                                                      for _, gr in vals]),
           "t": t, "dtype": str(np.asarray(vals[0][1]).dtype)}
    if nuts_draws:
        out.update(nuts_run(state, solver, nuts_draws))
    np.savez(out_file, **out)


def nuts_run(state: dict, solver: str, draws: int) -> dict:
    """One chain of the default sampler (LSQ start, the default mass matrix) on this variant's model."""
    import arviz as az

    from bayesfoot.inference.sampling import run_nuts

    cfg = dataclasses.replace(state["cfg"], chains=1, warmup=draws, draws=draws)
    t0 = time.perf_counter()
    mcmc = run_nuts(build_model(state, solver), cfg, init_values=state["init"], inverse_mass=state["inverse_mass"],
                    progress=False)
    mu = np.asarray(jax.block_until_ready(mcmc.get_samples()["mu"]), dtype=np.float64)
    seconds = time.perf_counter() - t0
    extra = mcmc.get_extra_fields()
    ess = az.ess(az.convert_to_dataset({"mu": mu[None]}))["mu"].values
    return {"nuts_s": seconds, "mu_mean": mu.mean(0), "mu_sd": mu.std(0), "mu_min_ess": float(ess.min()),
            "divergences": int(np.asarray(extra["diverging"]).sum()),
            "steps": float(np.asarray(extra["num_steps"]).mean())}


VARIANTS = (("1 default f64", "default", "float64"), ("2 dense f64", "dense", "float64"),
            ("3 default f32", "default", "float32"), ("4 dense f32", "dense", "float32"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--posture", default="backward")
    ap.add_argument("--subjects", type=int, default=None, help="use only the first N subjects")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--points", type=int, default=8, help="evaluation points: the start and N−1 perturbations")
    ap.add_argument("--nuts-draws", type=int, default=500,
                    help="also run one NUTS chain of N warm-up + N draws for the structured-solve variants (0: no)")
    ap.add_argument("--child", nargs=4, metavar=("STATE", "SOLVER", "DTYPE", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        state_file, solver, dtype, out_file = args.child
        measure_variant(state_file, solver, dtype, args.repeats, out_file, args.nuts_draws)
        return 0
    print("command: " + shlex.join([os.path.basename(sys.executable)] + sys.argv))

    cfg = RunConfig(posture=args.posture)
    ds = load_default_cohort()
    if args.subjects:
        ds = ds.isel(subject=slice(0, args.subjects))
    t0 = time.perf_counter()
    setup = prepare_sampler(ds, cfg, source="default cohort", log=lambda s: None)
    n_sub = len(setup.obs.subjects)
    print(f"data: {'SYNTHETIC ' if is_synthetic(ds) else ''}default cohort, {n_sub} subjects, posture {cfg.posture}, "
          f"{len(setup.obs.freqs)} band frequencies x {len(setup.obs.areas)} areas + "
          f"{len(setup.obs.freqs_am) if setup.use_am else 0} apparent-mass frequencies; least-squares start "
          f"{time.perf_counter() - t0:.0f} s")
    print(f"jax {jax.__version__}, {jax.devices()[0].platform}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores; each variant in its own fresh process; median of {args.repeats} calls per "
          "point (2 points) after a compile call")

    centring = setup.centring[setup.varying]
    state = {"cfg": cfg, "obs": setup.obs, "centring": centring, "varying": setup.varying, "pairs": setup.pairs,
             "whiten": setup.inputs.whiten,
             "prior": jax.tree.map(np.asarray, setup.prior), "init": jax.tree.map(np.asarray, setup.init),
             "inverse_mass": jax.tree.map(np.asarray, setup.inverse_mass)}
    start, _ = ravel_pytree(initialize_start(setup))
    rng = np.random.default_rng(1)
    start = np.asarray(start)
    state["points"] = [start] + [start + 0.01 * rng.standard_normal(start.shape) for _ in range(args.points - 1)]
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        state_file = os.path.join(tmp, "state.pkl")
        with open(state_file, "wb") as fh:
            pickle.dump(state, fh)
        for label, solver, dtype in VARIANTS:
            out_file = os.path.join(tmp, f"{solver}_{dtype}.npz")
            nuts = args.nuts_draws if solver == "default" else 0  # dense: same trajectories, only slower
            subprocess.run([sys.executable, os.path.abspath(__file__), "--repeats", str(args.repeats),
                            "--nuts-draws", str(nuts), "--child", state_file, solver, dtype, out_file], check=True)
            with np.load(out_file) as r:
                results[label] = {k: r[k] for k in r.files}

    ref = results["1 default f64"]
    print(f"\nU at the start point: {float(ref['u'][0]):.6e}; {len(state['points'])} points, {start.size} "
          "unconstrained dims")
    print(f"{'variant':16s} {'dtype':8s} {'time/call':>11s} {'vs 2 dense f64':>15s} {'max |dU|':>10s} "
          f"{'max rel. grad err':>18s}")
    dense_t = float(results["2 dense f64"]["t"])
    for label, r in results.items():
        du = np.max(np.abs(r["u"] - ref["u"]))
        rel = np.max(np.linalg.norm(r["g"] - ref["g"], axis=1) / np.linalg.norm(ref["g"], axis=1))
        print(f"{label:16s} {str(r['dtype']):8s} {float(r['t']) * 1e3:8.2f} ms {dense_t / float(r['t']):14.2f}x "
              f"{du:10.2e} {rel:18.2e}")
    r1, r2, r3 = (float(results[k]["t"]) for k in ("1 default f64", "2 dense f64", "3 default f32"))
    print(f"\nstructured solve vs dense (float64): {r2 / r1:.2f}x faster per gradient call")
    print(f"float32 vs float64 (structured solve): {r1 / r3:.2f}x faster per gradient call")
    a, b = results["1 default f64"], results["3 default f32"]
    if "nuts_s" in a and "nuts_s" in b:
        n = args.nuts_draws
        mass = "Fisher-started dense mass blocks" if cfg.dense_mass else "diagonal mass"
        print(f"\nNUTS, 1 chain x ({n} warm-up + {n} draws), LSQ start, {mass}:")
        for label, r in (("float64", a), ("float32", b)):
            print(f"  {label}: {float(r['nuts_s']):.1f} s, min ESS(mu) {float(r['mu_min_ess']):.0f}, "
                  f"ESS/s {float(r['mu_min_ess']) / float(r['nuts_s']):.2f}, {int(r['divergences'])} divergences, "
                  f"{float(r['steps']):.1f} leapfrog steps/draw")
        z = np.abs(b["mu_mean"] - a["mu_mean"]) / a["mu_sd"]
        mc = 1 / np.sqrt(min(float(a["mu_min_ess"]), float(b["mu_min_ess"])))
        names = get_model(cfg.model).param_names
        print(f"  float32 vs float64 posterior means of mu: max |difference| = {z.max():.2f} posterior sd "
              f"({names[int(z.argmax())]}), median {np.median(z):.2f}; Monte Carlo error of one mean ~ {mc:.2f} sd; "
              f"sd ratio f32/f64 in [{(b['mu_sd'] / a['mu_sd']).min():.2f}, {(b['mu_sd'] / a['mu_sd']).max():.2f}]")
        print(f"  sampler ESS/s ratio float32/float64: "
              f"{(float(b['mu_min_ess']) / float(b['nuts_s'])) / (float(a['mu_min_ess']) / float(a['nuts_s'])):.2f}")
    return 0


def initialize_start(setup):
    """The least-squares start in NUMPyro's unconstrained coordinates (a dict like ``param_info.z``)."""
    from numpyro.infer import init_to_value
    from numpyro.infer.util import initialize_model

    info = initialize_model(jax.random.PRNGKey(0), setup.model_fn, init_strategy=init_to_value(values=setup.init))
    return info.param_info.z


if __name__ == "__main__":
    sys.exit(main())
