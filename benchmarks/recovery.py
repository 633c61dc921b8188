"""Parameter recovery of a run on the synthetic cohort: truth vs posterior of the population medians.

For every log-parameter: the true population median (from the cohort's stored
truth, for the run's posture), the posterior median and 90 % interval of μ, whether
the truth lies inside, and the prior-to-posterior contraction 1 − Var_post/Var_prior.
A parameter counts as *informed* when the data inform its population median by the
run's own judgement before sampling (``constant_data.mu_informed``: the median subject
least-squares Laplace sd over √subjects below half the prior sd,
``bayesfoot.inference.start.population_informed``). Runs made before that was recorded fall
back to a contraction above 0.5, which judges by the posterior itself and so counts a
confidently biased posterior as informed.

The last column is the realised cohort: the mean over the 21 subjects of their true
log-parameters. It differs from the population median by the luck of the draw (its
sd is about τ/√21 ≈ 0.04 log units), and a hierarchical posterior of μ centres on
it when the subjects' values are well determined. It is printed to tell a biased
posterior from an unlucky cohort; the recovery criterion stays the population truth.
"z" is that luck in standard errors: (cohort mean − population median) / (sd of the
subjects' true values / √subjects). Where |z| > 1.645 the cohort itself lies outside the
central 90 % of cohorts drawn from the population, and a posterior of μ that centres on
the cohort, as it should, is likely to leave the population median outside its interval.
"subj. rms" is the root mean square over subjects of (posterior median of θ_s − true θ_s):
how well each subject's own value is recovered (pooled parameters share one value).
"subj. 90%" is the share of subjects whose true θ_s lies inside the 90 % interval of their own
θ_s: a calibration check with 21 pairs per parameter rather than one, and the subjects'
intervals are set by the noise model, so an overconfident likelihood shows there first. Its
total over the random-effect parameters is printed with a 90 % Clopper–Pearson interval
(the subjects' pairs are not independent, so read that interval as a guide).

Usage: python benchmarks/recovery.py RUN.nc [--data COHORT.nc]   (default data: the bundled cohort)
"""

from __future__ import annotations

import argparse
import sys

import arviz as az
import numpy as np
import xarray as xr
from scipy.stats import binomtest

from bayesfoot._jax import use_float64
from bayesfoot.data import default_cohort_path, load_measurements, read_truth
from bayesfoot.reports.tables import Z90

use_float64()  # the physics in float64 (bayesfoot._jax)


def cohort_luck_z(true_theta: np.ndarray, true_mu: np.ndarray) -> np.ndarray:
    """(P,) how far the realised cohort's mean of the true log-parameters (S, P) lies from the population
    median, in standard errors of a cohort mean (the subjects' own sd, ddof = 1, over √S); 0 where they agree."""
    se = true_theta.std(axis=0, ddof=1) / np.sqrt(true_theta.shape[0])
    diff = true_theta.mean(axis=0) - true_mu
    return np.divide(diff, se, out=np.zeros_like(diff), where=se > 0)


def subject_inside(theta: xr.DataArray, true_theta: np.ndarray) -> np.ndarray:
    """(S, P) whether each subject's true log-parameter lies inside the 90 % interval of its posterior θ
    (``theta``: dims subject, parameter, chain, draw in any order)."""
    q = theta.quantile([0.05, 0.95], dim=("chain", "draw")).transpose("quantile", "subject", "parameter").values
    return (q[0] <= true_theta) & (true_theta <= q[1])


def recovery_table(mu: np.ndarray, prior_sd: np.ndarray, true_mu: np.ndarray, names: list[str],
                   true_theta: np.ndarray, theta_median: np.ndarray, varies: np.ndarray | None = None,
                   data_informed: np.ndarray | None = None,
                   theta_inside: np.ndarray | None = None) -> None:
    """Print truth vs posterior of μ (P, n_draws) for one posture; subjects' true θ and posterior medians (S, P);
    ``theta_inside``: (S, P) whether each subject's truth is inside its own 90 % interval (:func:`subject_inside`);
    ``varies`` (P,): the run's random-effect layout (True: a subject random effect; False: pooled);
    ``data_informed`` (P,): the run's ``mu_informed`` (None: judge by contraction > 0.5)."""
    cohort_mean = true_theta.mean(axis=0)
    cohort_z = cohort_luck_z(true_theta, true_mu)
    subject_rms = np.sqrt(np.mean((theta_median - true_theta) ** 2, axis=0))
    print(f"{'param':6s} {'truth':>9s} {'median':>9s} {'90% interval (log)':>22s} {'inside':>6s} "
          f"{'contr.':>7s} informed {'cohort':>8s} {'z':>5s} inside subj. rms"
          + (" subj. 90%" if theta_inside is not None else ""))
    inside_informed, n_informed, inside_all = 0, 0, 0
    for j, n in enumerate(names):
        lo, med, hi = np.quantile(mu[j], [0.05, 0.5, 0.95])
        contraction = 1 - mu[j].var() / prior_sd[j] ** 2
        inside = lo <= true_mu[j] <= hi
        informed = contraction > 0.5 if data_informed is None else bool(data_informed[j])
        inside_all += inside
        if informed:
            n_informed += 1
            inside_informed += inside
        c_inside = "yes" if lo <= cohort_mean[j] <= hi else "NO"
        print(f"{n:6s} {true_mu[j]:9.3f} {med:9.3f} [{lo:9.3f}, {hi:9.3f}] {'yes' if inside else 'NO':>6s} "
              f"{contraction:7.2f} {'yes' if informed else 'no':8s} {cohort_mean[j]:8.3f} {cohort_z[j]:+5.1f} "
              f"{c_inside:6s} {subject_rms[j]:9.3f}"
              + (f" {theta_inside[:, j].mean():9.0%}" if theta_inside is not None else ""))
    basis = "contraction > 0.5" if data_informed is None else "the data inform mu, by the run's least-squares start"
    print(f"informed: {basis}")
    print(f"truth inside the 90% interval: {inside_informed}/{n_informed} informed parameters, "
          f"{inside_all}/{len(names)} overall; posterior tighter than prior for "
          f"{int(np.sum(mu.var(axis=1) < prior_sd**2))}/{len(names)}")
    unlucky = [f"{n} ({z:+.1f})" for n, z in zip(names, cohort_z) if abs(z) > Z90]
    print("realised cohort outside the central 90% of cohorts (|z| > 1.645): " + (", ".join(unlucky) or "none"))
    if varies is not None:
        lo, hi = np.quantile(mu, [0.05, 0.95], axis=1)
        inside = (lo <= true_mu) & (true_mu <= hi)
        for label, sel in (("with a random effect (each subject's data resolve them)", varies), ("pooled", ~varies)):
            print(f"  {label}: {int(inside[sel].sum())}/{int(sel.sum())} inside"
                  + (f"; outside: {', '.join(n for n, s, i in zip(names, sel, inside) if s and not i)}"
                     if (sel & ~inside).any() else ""))
        if theta_inside is not None and varies.any():
            k, n = int(theta_inside[:, varies].sum()), int(theta_inside[:, varies].size)
            ci = binomtest(k, n).proportion_ci(confidence_level=0.9)
            print(f"  subjects' true values inside their own 90% intervals (random-effect parameters): {k}/{n} = "
                  f"{k / n:.1%} [{ci.low:.0%}, {ci.high:.0%}]")


def change_recovery(idata: az.InferenceData, truth: dict, names: list[str], order: list[int]) -> None:
    """Joint runs: true % change vs the reference posture against the posterior of ``change_pct``."""
    post = idata.posterior
    ref = str(post["posture"].values[0])
    true_ref = np.asarray(truth["population_log_median"][ref])[order]
    n_inside = n_all = 0
    print(f"% change vs {ref}: truth, posterior median and 90% interval")
    for contrast in post["contrast"].values:
        true_p = np.asarray(truth["population_log_median"][str(contrast)])[order]
        ch = post["change_pct"].sel(contrast=contrast).stack(s=("chain", "draw")).transpose("parameter", "s").values
        for j, n in enumerate(names):
            t = 100 * np.expm1(true_p[j] - true_ref[j])
            lo, med, hi = np.quantile(ch[j], [0.05, 0.5, 0.95])
            inside = lo <= t <= hi
            n_inside += inside
            n_all += 1
            flag = "yes" if inside else "NO"
            print(f"  {contrast!s:9s} {n:6s} {t:+8.1f} {med:+8.1f} [{lo:+8.1f}, {hi:+8.1f}] {flag}")
    print(f"true change inside the 90% interval: {n_inside}/{n_all}")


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
    postures = [str(p) for p in idata.posterior["posture"].values] if posture == "all" else [posture]
    print(f"run {args.run}: posture {posture}; SYNTHETIC cohort truth")
    for p in postures:
        sel = {"posture": p} if posture == "all" else {}
        true_mu = np.asarray(truth["population_log_median"][p])[order]
        mu = idata.posterior["mu"].sel(sel).stack(s=("chain", "draw")).transpose("parameter", "s").values
        prior_sd = idata.constant_data["prior_mu_scale"].sel(sel).values
        if posture == "all":
            print(f"-- posture {p} --")
        true_theta = np.asarray(truth["subject_log_params"])[:, truth["postures"].index(p)][:, order]
        theta_draws = idata.posterior["theta"].sel(sel)
        theta = theta_draws.median(("chain", "draw")).transpose("subject", "parameter")
        const = idata.constant_data
        varies = const["random_effect"].values.astype(bool) if "random_effect" in const else None
        informed = const["mu_informed"].sel(sel).values.astype(bool) if "mu_informed" in const else None
        recovery_table(mu, prior_sd, true_mu, names, true_theta, theta.values, varies, informed,
                       subject_inside(theta_draws, true_theta))
    if posture == "all":
        change_recovery(idata, truth, names, order)
    return 0


if __name__ == "__main__":
    sys.exit(main())
