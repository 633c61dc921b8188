"""``bayesfoot report``: one self-contained HTML uncertainty report (plus PNG figures and CSV tables)
built from a run file alone."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import matplotlib.pyplot as plt
import pandas as pd

from bayesfoot.inference.sampling import diagnose
from bayesfoot.models import get_model
from bayesfoot.reports import figures, tables
from bayesfoot.reports.html import Section, check_output_dir, new_temp_dir, render_page, replace_directory
from bayesfoot.reports.model_figure import save_figure_atomic
from bayesfoot.reports.runfile import is_joint, load_run, posture_view, postures, run_attrs

REPORT_HTML = "report.html"
DPI = 110
SYNTHETIC_BANNER = ("SYNTHETIC DATA: this report was made from simulated data (the bundled synthetic cohort or "
                    "another generated file), not from measurements of people.")
#: how many of the worst-mixing quantities get trace and rank plots
N_WORST = 4


def default_report_dir(run_path: str | os.PathLike) -> Path:
    """``RUN_report`` beside the run file."""
    p = Path(run_path)
    return p.with_name(f"{p.stem}_report")


class _Writer:
    """Collects the files of one report in a temporary directory."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.files: list[str] = []

    def figure(self, fig, name: str) -> bytes:
        path = self.tmp / name
        try:
            save_figure_atomic(fig, str(path), dpi=DPI)
        finally:
            plt.close(fig)
        self.files.append(name)
        return path.read_bytes()

    def table(self, df: pd.DataFrame, name: str) -> str:
        df.to_csv(self.tmp / name, index=False, float_format="%.6g")
        self.files.append(name)
        return name


def _run_section(attrs: dict, joint: bool) -> Section:
    cfg = attrs["run_config"]
    rows = [
        ("model", attrs["model"]), ("posture", attrs["posture"]),
        ("band [Hz]", f"{attrs['band_hz'][0]:g}–{attrs['band_hz'][1]:g}"),
        ("data", attrs.get("data_title", "")), ("data file", attrs.get("data_source", "")),
        ("data sha256", attrs.get("data_sha256", "")), ("synthetic", "yes" if attrs["synthetic"] else "no"),
        ("bayesfoot version", attrs.get("bayesfoot_version", "")),
        ("chains × (warm-up + draws)", f"{cfg.get('chains')} × ({cfg.get('warmup')} + {cfg.get('draws')})"),
        ("likelihood", cfg.get("likelihood", "")), ("random effects", cfg.get("random_effects", "")),
        ("discrepancy", cfg.get("discrepancy", "")), ("prior bound factor n", cfg.get("prior_n", "")),
        ("apparent mass fitted", cfg.get("use_apparent_mass", "")),
        ("transmissibility noise scale", cfg.get("noise_scale", "absolute")),
        ("sampling time [s]", attrs.get("sampling_seconds", "")), ("total time [s]", attrs.get("total_seconds", "")),
    ]
    s = Section("Run", "run")
    s.table(pd.DataFrame(rows, columns=["setting", "value"]), "From the run file's attributes.")
    if joint:
        s.p("Joint run over postures (--posture all): population medians per posture, subject spread τ shared.")
    return s


def _how_to_read() -> Section:
    s = Section("How to read this report", "read")
    s.p("Blue bands: posterior predictive of the cohort-mean response (the mean of the subjects' model curves) — "
        "where the population's average curve lies given the data. Orange bands: a new subject drawn from the "
        "population (its parameters from μ and τ) — where one more person's curve would lie. Dark band 50 %, "
        "light band 90 %, line the median. Hatched grey: data mean ± SD over subjects, the thesis's view; dashed "
        "black: the data's complex cohort mean. Grey background: outside the band that was fitted "
        "(extrapolation).")
    s.p("Coverage: the share of observed points (real and imaginary parts) inside the 90 % posterior predictive "
        "interval of the replicated observations (model plus noise). Near 90 % is calibrated; much lower means "
        "the model or the noise model misses structure (the bands are too narrow); much higher means the noise "
        "scale is inflated. Compare the 50 % and 90 % columns: 90 % right but 50 % well above 50 % means the "
        "residuals are heavier-tailed than the normal noise model (a few large systematic misfits inflate the "
        "noise scale; try --likelihood student or look at the per-subject figures). "
        "Thesis error ε = sqrt(mean_f |T̃ − T|²) (thesis §2.4.4), for the posterior-mean curve "
        "and as a posterior distribution.")
    s.p("Contraction 1 − posterior var / prior var: near 1 the data determine the quantity; near 0 the posterior is "
        "the prior (the data say nothing about it). Pooled parameters have no subject random effect (τ ≡ 0).")
    s.p("Diagnostics: R-hat ≤ 1.01, bulk ESS ≥ 400, no divergent transitions, E-BFMI ≥ 0.3. If a run fails them, "
        "do not interpret it: rerun with more --warmup/--draws, check the rank plots for a stuck chain, and "
        "see docs/guide.md.")
    return s


def _posture_sections(view, attrs: dict, w: _Writer, suffix: str, tag: str) -> tuple[list[Section], dict]:
    model, band = attrs["model"], attrs["band_hz"]
    head = f"{model}, {view.posture}" + (" — SYNTHETIC DATA" if attrs["synthetic"] else "")
    out: list[Section] = []
    key: dict = {}

    s = Section(f"Transmissibility per area{tag}", f"areas{suffix}")
    png = w.figure(figures.area_bands_figure(view, band, f"Transmissibility per area: {head}"),
                   f"fig_areas{suffix}.png")
    s.figure(png, "Magnitude and phase per area: data mean ± SD and posterior predictive 50/90 % bands of the "
             "cohort mean (blue) and of a new subject (orange).", f"fig_areas{suffix}.png")
    out.append(s)

    s = Section(f"Error and coverage{tag}", f"errors{suffix}")
    cov = tables.coverage_table(view)
    eps = tables.epsilon_table(view)
    s.table(cov, "Posterior predictive coverage of the observed band points (real and imaginary parts).",
            w.table(cov, f"table_coverage{suffix}.csv"))
    s.table(eps, "Thesis error ε per area in the band: cohort-mean curve vs the data's cohort mean, and each "
            "subject's curve vs its own data (mean over subjects); posterior mean curve and posterior "
            "distribution over draws.", w.table(eps, f"table_epsilon{suffix}.csv"))
    key["coverage90"] = float(cov.loc[cov["area"] == "all areas", "coverage 90%"].iloc[0])
    out.append(s)

    s = Section(f"Subjects{tag}", f"subjects{suffix}")
    for q in ("magnitude", "phase"):
        name = f"fig_subjects_{q}{suffix}.png"
        png = w.figure(figures.subjects_figure(view, q, f"Per subject, {q}: {head}"), name)
        s.figure(png, f"Per subject {q}: data (dots) and the 50/90 % posterior bands of the subject's "
                 "noise-free model curve, one colour per area.", name)
    out.append(s)

    fig = figures.apparent_mass_figure(view, f"Apparent mass: {head}")
    if fig is not None:
        s = Section(f"Apparent mass{tag}", f"am{suffix}")
        name = f"fig_apparent_mass{suffix}.png"
        s.figure(w.figure(fig, name), "Normalised apparent mass (by M/2): data and posterior 50/90 % bands of the "
                 "cohort mean (blue) and of a new subject (orange); noise-free curves.", name)
        out.append(s)

    s = Section(f"Parameters{tag}", f"parameters{suffix}")
    pop = tables.population_table(view, model)
    s.table(pop, "Population medians exp(μ) with 90 % intervals next to the thesis values (prior centre, thesis "
            "Table 17) and the prior 90 % interval; subject spread τ (log units), and with --posture-deviation "
            "the spread ω of a subject's deviation from posture to posture (log units); prior-to-posterior "
            "contraction 1 − var_post/var_prior; whether the data inform μ (median subject least-squares sd "
            "/ √subjects below half the prior sd).", w.table(pop, f"table_parameters{suffix}.csv"))
    noise = tables.noise_table(view)
    s.table(noise, "Noise scales (sd of the real and imaginary residual parts; with the relative "
            "transmissibility noise scale of the Run table, sigma_t is that sd over the datum's gain |T|).",
            w.table(noise, f"table_noise{suffix}.csv"))
    top = tables.strongest_correlations(view)
    s.table(top, "Strongest posterior correlations between population-level quantities.",
            w.table(top, f"table_correlations{suffix}.csv"))
    name = f"fig_correlations{suffix}.png"
    s.figure(w.figure(figures.correlation_figure(view, top, f"Posterior dependencies: {head}"), name),
             "Correlation matrix of μ and log τ, and the six strongest pairs.", name)
    key["contraction"] = pop[["parameter", "contraction mu", "data inform mu"]]
    out.append(s)
    return out, key


def build_report(run_path: str | os.PathLike, out_dir: str | os.PathLike | None = None,
                 log: Callable[[str], None] = print) -> Path:
    """Write ``out_dir`` (default ``RUN_report`` beside the run) holding report.html, PNGs and CSVs.

    The directory is assembled under a temporary name and renamed into place, so a failure never leaves a
    half-written report; an existing earlier report at ``out_dir`` is replaced whole.
    """
    idata = load_run(run_path)
    out = Path(out_dir) if out_dir is not None else default_report_dir(run_path)
    check_output_dir(out, REPORT_HTML)
    attrs = run_attrs(idata)
    get_model(attrs["model"])  # unknown model: clear error before any work
    joint = is_joint(idata)
    tmp = new_temp_dir(out)
    try:
        w = _Writer(tmp)
        sections = [_run_section(attrs, joint)]
        summary = Section("Summary", "summary")
        sections.append(summary)
        keys = {}
        views = [posture_view(idata, p) for p in postures(idata)]
        for v in views:
            log(f"report: figures and tables for posture {v.posture} ...")
            suffix, tag = (f"_{v.posture}", f" ({v.posture})") if joint else ("", "")
            secs, keys[v.posture] = _posture_sections(v, attrs, w, suffix, tag)
            sections.extend(secs)

        s = Section("Prior vs posterior", "prior")
        name = "fig_prior_posterior.png"
        s.figure(w.figure(figures.parameters_figure(views, f"Prior vs posterior: {attrs['model']}"), name),
                 "Left: population median relative to the thesis value (log axis); grey the prior 90 % interval, "
                 "coloured the posterior 50 % (thick) and 90 % (thin) intervals. Right: subject spread τ.", name)
        sections.append(s)

        change = tables.change_table(idata)
        if change is not None:
            s = Section("Posture effects", "postures")
            s.table(change, "Change of each population median vs the reference posture: posterior median, "
                    "90 % interval and P(change > 0), next to the change between the thesis Table 17 values "
                    "(the prior centres).",
                    w.table(change, "table_posture_change.csv"))
            name = "fig_posture_change.png"
            s.figure(w.figure(figures.change_figure(change, idata, "Posture effects"), name),
                     "Posterior % change vs the reference posture, 50/90 % intervals, P(change > 0); crosses: "
                     "thesis Table 17.", name)
            sections.append(s)

        log("report: diagnostics ...")
        diag_sec, verdict = _diagnostics_section(idata, attrs, w)
        sections.append(diag_sec)
        sections.append(_how_to_read())
        _fill_summary(summary, verdict, keys, attrs)

        title = f"bayesfoot uncertainty report: {attrs['model']}, posture {attrs['posture']}"
        page = render_page(title, SYNTHETIC_BANNER if attrs["synthetic"] else None, sections)
        (tmp / REPORT_HTML).write_text(page, encoding="utf-8")
        (tmp / "run.json").write_text(json.dumps({"run_file": str(Path(run_path).resolve()),
                                                  "files": sorted(w.files + [REPORT_HTML])}, indent=1))
        replace_directory(tmp, out, REPORT_HTML)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _diagnostics_section(idata, attrs: dict, w: _Writer) -> tuple[Section, object]:
    max_depth = attrs["run_config"].get("max_tree_depth")
    verdict = diagnose(idata, SimpleNamespace(max_tree_depth=max_depth or 10))
    s = Section("Diagnostics", "diagnostics")
    if verdict.ok:
        s.p("Convergence checks passed (R-hat ≤ 1.01, bulk ESS ≥ 400, no divergences, E-BFMI ≥ 0.3).", "ok")
    else:
        s.p("CONVERGENCE CHECKS FAILED: " + "; ".join(verdict.failures) + ". Do not interpret these results; "
            "see 'How to read this report'.", "fail")
    dt = tables.diagnostics_table(idata)
    s.table(dt, "R-hat, effective sample sizes and Monte Carlo standard errors of the population-level "
            "quantities, worst R-hat first (pooled τ ≡ 0 omitted).", w.table(dt, "table_diagnostics.csv"))
    st = tables.sampler_table(idata, max_depth)
    s.table(st, "Sampler statistics per chain.", w.table(st, "table_sampler.csv"))
    sub = tables.subject_diagnostics(idata)
    s.p(f"Subject-level values θ: worst R-hat {sub['max R-hat']:.3f}, lowest bulk ESS {sub['min ESS bulk']:.0f}.")
    worst = list(dt["quantity"].head(N_WORST))
    name = "fig_diagnostics.png"
    s.figure(w.figure(figures.diagnostics_figure(idata.posterior, idata.sample_stats, worst,
                                                 "Worst-mixing population quantities (highest R-hat)"), name),
             "Trace and rank histograms of the quantities with the highest R-hat.", name)
    return s, verdict


def _fill_summary(summary: Section, verdict, keys: dict, attrs: dict) -> None:
    if attrs["synthetic"]:
        summary.p("Made from SYNTHETIC data: the numbers describe a simulated cohort.", "fail")
    if verdict.ok:
        summary.p("Convergence checks passed.", "ok")
    else:
        summary.p("Convergence checks FAILED: " + "; ".join(verdict.failures), "fail")
    for p, k in keys.items():
        decided = k["contraction"][k["contraction"]["contraction mu"] > 0.9]["parameter"].tolist()
        prior_only = k["contraction"][k["contraction"]["contraction mu"] < 0.2]["parameter"].tolist()
        free = k["contraction"][k["contraction"]["data inform mu"] == "no"]["parameter"].tolist()
        summary.p(f"Posture {p}: {100 * k['coverage90']:.1f} % of observed points inside the 90 % posterior "
                  f"predictive band (target 90 %). Data determine the population value of "
                  f"{', '.join(decided) or 'none'} (contraction > 0.9); the posterior is mostly the prior for "
                  f"{', '.join(prior_only) or 'none'} (contraction < 0.2)."
                  + (f" The subjects' least-squares fits leave {', '.join(free)} free, so the data do not inform "
                     "their population values: their intervals are the prior's, shaped by the model's misfit, "
                     "and are not measurements." if free else "")
                  + ("" if verdict.ok else " The run failed its convergence checks: these numbers are not reliable."))
