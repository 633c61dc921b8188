"""Do two run files hold the same posterior? E.g. two sampler settings on the same data.

For every population-level quantity with spread (μ, the varying τ, the noise scales, the toe
resonance, ...): the difference of the two posterior means in units of its Monte Carlo standard
error, z = (m_B − m_A) / √(mcse_A² + mcse_B²), and the ratio of the posterior sds. If both runs
sample the same posterior, the z are about standard normal: over K quantities the largest |z| is
typically 2–3.5, and the number beyond 2 about 5 % of K. A systematic change (a biased sampler, a
posterior moved by a setting) shows as z far beyond that. Also printed: each run's wall
times (from its attributes), diagnostics, leapfrog steps per draw and final step sizes.

Usage: python benchmarks/compare_runs.py RUN_A.nc RUN_B.nc
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import arviz as az
import numpy as np

from bayesfoot._jax import use_float64
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.run_file import read_run
from bayesfoot.inference.sampling import diagnose, population_summary
from bayesfoot.inference.summary import diagnostics_line

use_float64()  # the physics in float64 (bayesfoot._jax)


def population_frame(idata: az.InferenceData):
    """ArviZ summary (mean, sd, MCSE) of the population-level quantities that have spread."""
    return population_summary(idata, stat_focus="mean")


def run_line(label: str, path: str, idata: az.InferenceData) -> str:
    attrs = idata.posterior.attrs
    cfg = RunConfig.from_json(attrs["run_config"])
    d = diagnose(idata, cfg)
    stats = idata.sample_stats
    step = (f", final step size per chain {np.round(stats['step_size'].values[:, -1], 4).tolist()}"
            if "step_size" in stats else "")
    return (f"{label} {path}: max tree depth {cfg.max_tree_depth}; sampling "
            f"{attrs['sampling_seconds']:.0f} s, total {attrs['total_seconds']:.0f} s; {diagnostics_line(d)}; "
            f"leapfrog steps per draw {stats['n_steps'].values.mean():.1f}{step}; checks "
            f"{'pass' if d.ok else 'FAIL: ' + '; '.join(d.failures)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_a")
    ap.add_argument("run_b")
    args = ap.parse_args(argv)
    a, b = read_run(args.run_a), read_run(args.run_b)
    for label, path, idata in (("A", args.run_a, a), ("B", args.run_b, b)):
        print(run_line(label, path, idata))
    fa, fb = population_frame(a), population_frame(b)
    common = fa.index.intersection(fb.index)
    if len(common) == 0:
        print("the runs share no population-level quantity", file=sys.stderr)
        return 2
    fa, fb = fa.loc[common], fb.loc[common]
    z = (fb["mean"] - fa["mean"]) / np.sqrt(fa["mcse_mean"] ** 2 + fb["mcse_mean"] ** 2)
    ratio = fb["sd"] / fa["sd"]
    print(f"\n{'quantity':<24} {'mean A':>10} {'mean B':>10} {'z':>6} {'sd B/A':>7}")
    for k in common:
        print(f"{k:<24} {fa.loc[k, 'mean']:>10.4f} {fb.loc[k, 'mean']:>10.4f} {z[k]:>6.2f} {ratio[k]:>7.3f}")
    worst = np.abs(z).idxmax()
    print(f"\n{len(common)} quantities: max |z| {np.abs(z).max():.2f} ({worst}), {int((np.abs(z) > 2).sum())} with "
          f"|z| > 2 (about {0.05 * len(common):.1f} expected for one posterior), sd ratio B/A in "
          f"[{ratio.min():.3f}, {ratio.max():.3f}] (median {ratio.median():.3f})")
    wall = b.posterior.attrs["total_seconds"] / a.posterior.attrs["total_seconds"]
    samp = b.posterior.attrs["sampling_seconds"] / a.posterior.attrs["sampling_seconds"]
    print(f"wall time B/A {wall:.2f} (sampling alone {samp:.2f}); "
          f"configs differ in: {', '.join(config_differences(a, b)) or 'nothing'}")
    return 0


def config_differences(a: az.InferenceData, b: az.InferenceData) -> list[str]:
    ca, cb = (dataclasses.asdict(RunConfig.from_json(x.posterior.attrs["run_config"])) for x in (a, b))
    return [f"{k} {ca.get(k)!r} -> {cb.get(k)!r}" for k in sorted(set(ca) | set(cb)) if ca.get(k) != cb.get(k)]


if __name__ == "__main__":
    sys.exit(main())
