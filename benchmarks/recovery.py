"""Parameter recovery of a run on the synthetic cohort: truth vs posterior of the population medians.

For every log-parameter: the true population median (from the cohort's stored
truth, for the run's posture), the posterior median and 90 % interval of μ, whether
the truth lies inside, and the prior-to-posterior contraction 1 − Var_post/Var_prior.
A parameter counts as *informed* when its contraction exceeds 0.5.

Usage: python benchmarks/recovery.py RUN.nc [--data COHORT.nc]   (default data: the bundled cohort)
"""

from __future__ import annotations

import argparse
import sys

import arviz as az
import numpy as np

import bayesfoot  # noqa: F401
from bayesfoot.data import default_cohort_path, load_measurements, read_truth


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--data", default=None)
    args = ap.parse_args()
    idata = az.from_netcdf(args.run)
    posture = idata.posterior.attrs["posture"]
    truth = read_truth(load_measurements(args.data or default_cohort_path()))
    names = list(idata.posterior["parameter"].values)
    order = [truth["param_names"].index(n) for n in names]
    true_mu = np.asarray(truth["population_log_median"][posture])[order]
    mu = idata.posterior["mu"].stack(s=("chain", "draw")).transpose("parameter", "s").values
    prior_sd = idata.constant_data["prior_mu_scale"].values
    print(f"run {args.run}: posture {posture}; SYNTHETIC cohort truth")
    print(f"{'param':6s} {'truth':>9s} {'median':>9s} {'90% interval (log)':>22s} {'inside':>6s} "
          f"{'contr.':>7s} informed")
    inside_informed, n_informed, inside_all = 0, 0, 0
    for j, n in enumerate(names):
        lo, med, hi = np.quantile(mu[j], [0.05, 0.5, 0.95])
        contraction = 1 - mu[j].var() / prior_sd[j] ** 2
        inside = lo <= true_mu[j] <= hi
        informed = contraction > 0.5
        inside_all += inside
        if informed:
            n_informed += 1
            inside_informed += inside
        print(f"{n:6s} {true_mu[j]:9.3f} {med:9.3f} [{lo:9.3f}, {hi:9.3f}] {'yes' if inside else 'NO':>6s} "
              f"{contraction:7.2f} {'yes' if informed else 'no'}")
    print(f"truth inside the 90% interval: {inside_informed}/{n_informed} informed parameters, "
          f"{inside_all}/{len(names)} overall; posterior tighter than prior for "
          f"{int(np.sum(mu.var(axis=1) < prior_sd**2))}/{len(names)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
