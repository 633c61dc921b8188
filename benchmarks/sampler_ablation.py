"""Benchmark: the default sampler against itself without one of its parts, side by side, one cohort.

Fits one SYNTHETIC cohort with the package's default configuration (``calibrate``, 4 chains in parallel), as
``bayesfoot sample`` does ("default"), and again without one part of the sampler:

- "per-chain": each chain adapts its own mass matrix (``run_chunked(..., pool=False)``, as
  ``numpyro.infer.MCMC`` does) instead of the chains pooling their Welford statistics before each slow window's
  end (:mod:`bayesfoot.inference.chunked`);
- "no-pairs": every subject's log-values sampled as they are, without the additive pairs'
  coordinates (:func:`bayesfoot.inference.layout.additive_pairs`).

Neither changes the model. Prints per fit the sampling time, the stored convergence diagnostics (max R-hat, min
bulk ESS and where, divergences, share of draws at the maximum tree depth) and the mean leapfrog steps per draw,
as a Markdown table.

The cohort is a calibration-bench variant (``bayesfoot.data.generators.FAMILY``) and seed, or ``bundled`` (the
package's default SYNTHETIC cohort, the quick start's data).

Usage:
    python benchmarks/sampler_ablation.py n8 0
    python benchmarks/sampler_ablation.py well_specified 1 --only default no-pairs --draws 500
    python benchmarks/sampler_ablation.py bundled 0
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time

if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()

import bayesfoot.inference.layout as layout  # noqa: E402
import bayesfoot.inference.sampling as sampling  # noqa: E402
from bayesfoot._jax import use_float64  # noqa: E402
from bayesfoot.data.default_cohort import load_default_cohort
from bayesfoot.data.generators import FAMILY, simulate  # noqa: E402
from bayesfoot.inference.calibration import calibrate
from bayesfoot.inference.config import RunConfig  # noqa: E402

use_float64()  # the physics in float64 (bayesfoot._jax)

MODES = ("default", "per-chain", "no-pairs")


def cohort(variant: str, seed: int):
    """(dataset, model, posture) of a bench variant and seed, or of the bundled cohort."""
    if variant == "bundled":
        return load_default_cohort(), "fas8", "backward"
    spec = FAMILY[variant]
    ds, _ = simulate(spec, seed)
    return ds, spec.model, spec.posture


def fit(ds, model: str, posture: str, seed: int, mode: str = "default", draws: int | None = None) -> dict:
    """One default fit (``draws`` per chain, default the package's), or without the part ``mode`` names (module
    docstring); its diagnostics and timings."""
    original_chunked, original_pairs = sampling.run_chunked, layout.additive_pairs
    if mode == "per-chain":
        sampling.run_chunked = functools.partial(original_chunked, pool=False)
    elif mode == "no-pairs":
        layout.additive_pairs = lambda *args, **kwargs: ()
    try:
        t0 = time.perf_counter()
        cfg = RunConfig(model=model, posture=posture, seed=seed, **({} if draws is None else {"draws": draws}))
        idata = calibrate(ds, cfg, progress=False, log=lambda _: None)
        wall = time.perf_counter() - t0
    finally:
        sampling.run_chunked, layout.additive_pairs = original_chunked, original_pairs
    diag = json.loads(idata.sample_stats.attrs["diagnostics"])
    return diag | {"sampling_s": float(idata.posterior.attrs["sampling_seconds"]), "wall_s": wall,
                   "mean_steps": float(idata.sample_stats["n_steps"].mean())}


def row(label: str, mode: str, r: dict) -> str:
    """One Markdown table row of :func:`fit`'s result."""
    return (f"| {label} | {mode} | {r['sampling_s']:.0f} | {r['max_rhat']:.2f} | {r['min_ess_bulk']:.0f} "
            f"({r['worst']}) | {r['divergences']} | {100 * r['tree_depth_saturation']:.1f} % | {r['mean_steps']:.0f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variant", help="a calibration-bench variant, or 'bundled'")
    ap.add_argument("seed", type=int)
    ap.add_argument("--only", choices=MODES, nargs="+", help="fit these ways only")
    ap.add_argument("--draws", type=int, help="draws per chain (default: the package's)")
    args = ap.parse_args(argv)
    if args.variant != "bundled" and args.variant not in FAMILY:
        ap.error(f"unknown variant {args.variant!r}; choose from bundled, {', '.join(FAMILY)}")
    ds, model, posture = cohort(args.variant, args.seed)
    label = f"{args.variant}/{args.seed} (SYNTHETIC)"
    print("| cohort | sampler | sampling (s) | max R-hat | min bulk ESS | divergences | draws at max depth "
          "| mean steps per draw |")
    print("|---|---|---|---|---|---|---|---|")
    for mode in MODES:
        if args.only is None or mode in args.only:
            print(row(label, mode, fit(ds, model, posture, args.seed, mode, args.draws)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
