"""``bayesfoot compare``: PSIS-LOO comparison of runs fitted to the same observations.

The run files store the log-likelihood per subject (summed over that subject's
points), so LOO here leaves out one whole subject at a time: it measures how
well each model predicts a new participant. Pareto k above the threshold flags
subjects for which the importance-sampling estimate is unreliable. Each run's
convergence verdict (its stored diagnostics) is shown beside it: an unconverged
run's elpd is no basis for choosing a model.
"""

from __future__ import annotations

import os
import shutil
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import arviz as az
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bayesfoot.errors import BayesfootError
from bayesfoot.reports.html import Section, check_output_dir, new_temp_dir, render_page, replace_directory
from bayesfoot.reports.model_figure import save_figure_atomic
from bayesfoot.reports.runfile import is_synthetic_run, load_run, run_attrs

COMPARE_HTML = "compare.html"
LOG_LIK = "log_lik"


class Comparison(NamedTuple):
    table: pd.DataFrame  # az.compare output, one row per run, best first
    pareto_k: pd.DataFrame  # subject × run
    k_threshold: float
    warnings: list[str]
    verdicts: dict[str, str] | None = None  # run → its convergence verdict (verdict.verdict_line)


def run_verdicts(runs: dict[str, az.InferenceData]) -> dict[str, str]:
    """Each run's convergence verdict from its stored diagnostics (recomputed for an older file)."""
    from bayesfoot.inference.verdict import stored_diagnostics, verdict_line

    return {name: verdict_line(stored_diagnostics(idata, name, missing_ok=True)) for name, idata in runs.items()}


def failed_runs(verdicts: dict[str, str]) -> list[str]:
    """The runs whose verdict is a failure (or missing): their elpd compares unconverged posteriors."""
    return [n for n, v in verdicts.items() if not v.startswith("passed")]


def _label(paths: list[Path]) -> list[str]:
    names = [p.stem for p in paths]
    return [n if names.count(n) == 1 else f"{n}#{i + 1}" for i, n in enumerate(names)]


def check_comparable(runs: dict[str, az.InferenceData]) -> None:
    """Raise a one-line BayesfootError unless every run has a per-subject log-likelihood and was fitted to
    the same observations (same data hash, posture, subjects and observed points)."""
    first_name, first = next(iter(runs.items()))
    for name, idata in runs.items():
        if "log_likelihood" not in idata.groups() or LOG_LIK not in idata.log_likelihood:
            raise BayesfootError(f"{name}: run file has no log_likelihood/{LOG_LIK}; cannot compute PSIS-LOO")
        if "subject" not in idata.log_likelihood[LOG_LIK].dims:
            raise BayesfootError(f"{name}: log_likelihood/{LOG_LIK} has no subject dimension")
    a0 = run_attrs(first)
    subj0 = [str(s) for s in first.log_likelihood["subject"].values]
    for name, idata in list(runs.items())[1:]:
        a = run_attrs(idata)
        why = None
        if a.get("data_sha256", "") != a0.get("data_sha256", ""):
            why = (f"different data files (sha256 {str(a0.get('data_sha256', ''))[:12] or '?'} vs "
                   f"{str(a.get('data_sha256', ''))[:12] or '?'})")
        elif a["posture"] != a0["posture"]:
            why = f"different postures ({a0['posture']} vs {a['posture']})"
        elif [str(s) for s in idata.log_likelihood["subject"].values] != subj0:
            why = "different subjects"
        elif tuple(a["band_hz"]) != tuple(a0["band_hz"]):
            why = (f"different bands ({a0['band_hz'][0]:g}-{a0['band_hz'][1]:g} vs {a['band_hz'][0]:g}-"
                   f"{a['band_hz'][1]:g} Hz), so different observed points")
        elif set(idata.observed_data.data_vars) != set(first.observed_data.data_vars):
            why = "different observed variables (apparent mass fitted in one run only?)"
        if why:
            raise BayesfootError(f"runs {first_name} and {name} are not comparable: {why}; LOO compares models "
                                 "on the same observations only")


def compare_runs_data(runs: dict[str, az.InferenceData]) -> Comparison:
    """PSIS-LOO per run (leave one subject out) and ``arviz.compare``; Pareto-k warnings by subject."""
    check_comparable(runs)
    loos, ks, notes = {}, {}, []
    with warnings.catch_warnings():  # arviz warns about high k; we report it per subject instead
        warnings.simplefilter("ignore")
        for name, idata in runs.items():
            loos[name] = az.loo(idata, pointwise=True, var_name=LOG_LIK)
            ks[name] = np.asarray(loos[name].pareto_k)
        table = az.compare(loos, ic="loo")
    threshold = float(getattr(next(iter(loos.values())), "good_k", 0.7))
    subjects = [str(s) for s in next(iter(runs.values())).log_likelihood["subject"].values]
    pk = pd.DataFrame(ks, index=pd.Index(subjects, name="subject"))
    for name in runs:
        bad = pk.index[pk[name] > threshold].tolist()
        if bad:
            worst = ", ".join(f"{s} ({pk.loc[s, name]:.2f})" for s in bad[:8]) + (" ..." if len(bad) > 8 else "")
            notes.append(f"{name}: Pareto k > {threshold:.2f} for {len(bad)} of {len(subjects)} subjects: {worst}; "
                         "PSIS-LOO is unreliable there (leaving one subject out changes the posterior too much); "
                         "treat the elpd difference as indicative, or refit leaving those subjects out")
    table = table.reset_index().rename(columns={"index": "run"})
    verdicts = run_verdicts(runs)
    table["convergence"] = ["pass" if verdicts[r].startswith("passed") else
                            "FAILED" if verdicts[r].startswith("FAILED") else "unknown" for r in table["run"]]
    return Comparison(table, pk, threshold, notes, verdicts)


def compare_figure(cmp: Comparison) -> plt.Figure:
    """Left: elpd_loo ± SE per run and the difference to the best ± its SE. Right: Pareto k per subject."""
    t = cmp.table
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 0.5 * len(t) + 3.2), constrained_layout=True)
    y = np.arange(len(t))
    a.errorbar(t["elpd_loo"], y, xerr=t["se"], fmt="o", color="k", capsize=3, label="elpd_loo ± SE")
    best = float(t["elpd_loo"].iloc[0])
    a.errorbar(best - t["elpd_diff"].iloc[1:], y[1:] + 0.2, xerr=t["dse"].iloc[1:], fmt="^", color="#d95f02",
               capsize=3, label="best − difference ± SE of difference")
    a.axvline(best, color="0.6", ls=":")
    a.set(yticks=y, yticklabels=t["run"], xlabel="expected log predictive density, leave one subject out")
    a.invert_yaxis()
    a.legend(fontsize=8)
    pk = cmp.pareto_k
    x = np.arange(len(pk))
    for i, name in enumerate(pk.columns):
        b.plot(x + 0.1 * (i - (len(pk.columns) - 1) / 2), pk[name], "o", ms=4, label=name)
    b.axhline(cmp.k_threshold, color="#b00020", ls="--", lw=1, label=f"k = {cmp.k_threshold:.2f}")
    b.axhline(1.0, color="#b00020", ls=":", lw=1)
    b.set_xticks(x, pk.index, rotation=90, fontsize=7)
    b.set(ylabel="Pareto k", xlabel="subject left out")
    b.legend(fontsize=8)
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.suptitle("PSIS-LOO model comparison", fontsize=11)
    return fig


def default_compare_dir() -> Path:
    return Path("compare_report")


def compare_runs(paths: list[str | os.PathLike], out_dir: str | os.PathLike | None = None,
                 log: Callable[[str], None] = print) -> tuple[Path, Comparison]:
    """Compare two or more run files; write compare.html, fig_compare.png and CSV tables to ``out_dir``."""
    if len(paths) < 2:
        raise BayesfootError("compare needs at least two run files")
    paths = [Path(p) for p in paths]
    out = Path(out_dir) if out_dir is not None else default_compare_dir()
    check_output_dir(out, COMPARE_HTML)
    runs = {name: load_run(p) for name, p in zip(_label(paths), paths)}
    check_comparable(runs)
    log(f"compare: PSIS-LOO for {len(runs)} runs ...")
    cmp = compare_runs_data(runs)
    synthetic = any(is_synthetic_run(r) for r in runs.values())
    tmp = new_temp_dir(out)
    try:
        cmp.table.to_csv(tmp / "table_compare.csv", index=False, float_format="%.6g")
        cmp.pareto_k.to_csv(tmp / "table_pareto_k.csv", float_format="%.4g")
        fig = compare_figure(cmp)
        try:
            save_figure_atomic(fig, str(tmp / "fig_compare.png"), dpi=110)
        finally:
            plt.close(fig)
        s = Section("PSIS-LOO comparison", "loo")
        s.p("Leave-one-subject-out expected log predictive density (higher is better); elpd_diff and dse: "
            "difference to the best run and its standard error. A difference smaller than about 2 dse is "
            "not decisive.")
        for n in failed_runs(cmp.verdicts):
            s.p(f"WARNING {n} {cmp.verdicts[n]}: its elpd is that of an unconverged posterior; do not choose "
                "between models on it", "fail")
        for n in cmp.warnings:
            s.p("WARNING " + n, "fail")
        if not cmp.warnings:
            s.p(f"All Pareto k ≤ {cmp.k_threshold:.2f}: the PSIS estimates are reliable.", "ok")
        s.table(cmp.table, "arviz.compare (ic=loo).", "table_compare.csv")
        s.figure((tmp / "fig_compare.png").read_bytes(), "Left: elpd_loo ± SE and differences. Right: Pareto k per "
                 "subject left out.", "fig_compare.png")
        s.table(cmp.pareto_k.reset_index(), "Pareto k per subject and run.", "table_pareto_k.csv")
        files = pd.DataFrame({"run": list(runs), "file": [str(p) for p in paths],
                              "model": [run_attrs(r)["model"] for r in runs.values()],
                              "convergence": [cmp.verdicts[n] for n in runs]})
        s.table(files, "Run files compared.")
        banner = "SYNTHETIC DATA: these runs were fitted to simulated data, not measurements." if synthetic else None
        (tmp / COMPARE_HTML).write_text(render_page("bayesfoot model comparison", banner, [s]), encoding="utf-8")
        replace_directory(tmp, out, COMPARE_HTML)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out, cmp
