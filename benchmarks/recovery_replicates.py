"""Coverage of the population medians' 90 % intervals over several SYNTHETIC cohorts.

One cohort is one draw of 21 subjects: with 9 or more informed parameters, a
calibrated posterior leaves at least one truth outside its 90 % interval in most
cohorts (1 − 0.9⁹ ≈ 0.61). So recovery is judged here by coverage: over runs on
cohorts simulated with different seeds (the same population truth), the share of
(run, parameter) pairs whose truth lies inside. It is printed with a 90 %
Clopper–Pearson interval, for the informed parameters (the run's ``mu_informed``, as in
``recovery.py``; contraction > 0.5 for runs made before it was recorded) split into those with
subject random effects and pooled ones, and against the realised cohort mean as well as the
population median. The last line is the subjects' own coverage: the share of (subject,
random-effect parameter) pairs whose true θ_s lies inside the 90 % interval of that subject's θ_s
(pairs within one run are not independent, so read its interval as a guide).

Each run file names its data file (attribute ``data_source``; a relative path is looked
up from the current directory, then beside the run file), so the truth is read from there.

Usage: python benchmarks/recovery_replicates.py RUN.nc [RUN.nc ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

import arviz as az
import numpy as np
from recovery import subject_inside
from scipy.stats import binomtest

import bayesfoot._jax  # noqa: F401  (float64 in JAX)
from bayesfoot.data import load_measurements, read_truth
from bayesfoot.inference import RunConfig
from bayesfoot.inference.verdict import diagnostics_dict, stored_diagnostics


@dataclass
class Tally:
    """Inside / total counts of one group of (run, parameter) pairs."""

    inside: int = 0
    total: int = 0
    names: list[str] = field(default_factory=list)  # parameters that missed, as "name (seed)"

    def add(self, inside: bool, label: str) -> None:
        self.inside += int(inside)
        self.total += 1
        if not inside:
            self.names.append(label)

    def line(self, title: str, with_names: bool = True) -> str:
        if not self.total:
            return f"{title:44s} -"
        ci = binomtest(self.inside, self.total).proportion_ci(confidence_level=0.9)
        missed = ", ".join(self.names) if self.names else "none"
        return (f"{title:44s} {self.inside:3d}/{self.total:<3d} = {self.inside / self.total:5.1%} "
                f"[{ci.low:.0%}, {ci.high:.0%}]" + (f"  missed: {missed}" if with_names else ""))


def run_data_path(run_path: str, source: str) -> Path:
    """The data file a run names (``data_source``), relative paths taken from where the run was made, else beside
    the run file."""
    p = Path(source)
    beside = Path(run_path).parent / p
    return p if p.is_absolute() or p.exists() or not beside.exists() else beside


def run_rows(path: str) -> tuple[str, list[tuple[str, bool, bool, bool, bool]], np.ndarray]:
    """(header line, per parameter (name, informed, random effect, truth inside, cohort mean inside), and
    (S, random-effect parameters) whether each subject's true θ lies inside its own 90 % interval)."""
    idata = az.from_netcdf(path)
    post = idata.posterior
    posture = post.attrs["posture"]
    if posture == "all":
        raise SystemExit(f"{path}: joint runs are not supported here; use recovery.py")
    ds = load_measurements(run_data_path(path, post.attrs["data_source"]))
    truth = read_truth(ds)
    names = [str(n) for n in post["parameter"].values]
    order = [truth["param_names"].index(n) for n in names]
    true_mu = np.asarray(truth["population_log_median"][posture])[order]
    true_theta = np.asarray(truth["subject_log_params"])[:, truth["postures"].index(posture)][:, order]
    cohort_mean = true_theta.mean(axis=0)
    mu = post["mu"].stack(s=("chain", "draw")).transpose("parameter", "s").values
    prior_sd = idata.constant_data["prior_mu_scale"].values
    random_effect = idata.constant_data["random_effect"].values.astype(bool)
    const = idata.constant_data
    mu_informed = const["mu_informed"].values.astype(bool) if "mu_informed" in const else None
    diag = diagnostics_dict(stored_diagnostics(idata, str(path)))
    seed = ds.attrs.get("seed", "?")
    header = (f"{path}: seed {seed}, max R-hat {diag.get('max_rhat', float('nan')):.3f}, "
              f"min bulk ESS {diag.get('min_ess_bulk', float('nan')):.0f}, "
              f"divergences {diag.get('divergences', '?')}")
    rows = []
    for j, n in enumerate(names):
        lo, hi = np.quantile(mu[j], [0.05, 0.95])
        informed = (1 - mu[j].var() / prior_sd[j] ** 2 > 0.5) if mu_informed is None else bool(mu_informed[j])
        rows.append((f"{n} ({seed})", informed, bool(random_effect[j]), bool(lo <= true_mu[j] <= hi),
                     bool(lo <= cohort_mean[j] <= hi)))
    return header, rows, subject_inside(post["theta"], true_theta)[:, random_effect]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run files of single-posture runs on SYNTHETIC cohorts")
    args = ap.parse_args()
    groups = {k: Tally() for k in ("re", "pooled", "re_cohort", "pooled_cohort", "all")}
    configs = {path: dataclasses.asdict(RunConfig.from_json(az.from_netcdf(path).posterior.attrs["run_config"]))
               for path in args.runs}  # options a run file predates take their defaults
    first = configs[args.runs[0]]
    for path, c in configs.items():
        # ``defaulted`` records which options were left to their defaults, not what they were: compare the values
        differ = sorted(k for k in (set(c) | set(first)) - {"defaulted"} if c.get(k) != first.get(k))
        if differ:
            raise SystemExit(f"{path}: run options differ from {args.runs[0]} ({', '.join(differ)}); "
                             "pool runs of one configuration")
    subjects = Tally()
    for path in args.runs:
        header, rows, subject_inside = run_rows(path)
        print(header)
        subjects.inside += int(subject_inside.sum())
        subjects.total += int(subject_inside.size)
        for label, informed, re, inside, inside_cohort in rows:
            groups["all"].add(inside, label)
            if informed:
                groups["re" if re else "pooled"].add(inside, label)
                groups["re_cohort" if re else "pooled_cohort"].add(inside_cohort, label)
    print("coverage of the 90 % intervals of μ (nominal 90 %), share [90 % Clopper–Pearson interval]:")
    print(groups["re"].line("informed, random effect: population median"))
    print(groups["re_cohort"].line("informed, random effect: cohort mean"))
    print(groups["pooled"].line("informed, pooled: population median"))
    print(groups["pooled_cohort"].line("informed, pooled: cohort mean"))
    print(groups["all"].line("all 16 parameters: population median"))
    print(subjects.line("subjects' own θ, random-effect parameters", with_names=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
