"""``bayesfoot report``: one self-contained HTML uncertainty report (plus PNG figures and CSV tables)
built from a run file alone."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from bayesfoot.errors import BayesfootError
from bayesfoot.inference.summary import bundled_cohort_sha256, synthetic_banner
from bayesfoot.models import get_model
from bayesfoot.reports import figures, settings, tables, verdict
from bayesfoot.reports.html import Section, check_output_dir, new_temp_dir, render_page, replace_directory
from bayesfoot.reports.model_figure import save_figure_atomic
from bayesfoot.reports.runfile import is_joint, load_run, posture_view, postures, run_attrs

REPORT_HTML = "report.html"
DPI = 110
#: how many of the worst-mixing quantities get trace and rank plots
N_WORST = 4
#: how many of the worst-mixing quantities the diagnostics section lists (the CSV has them all)
N_WORST_ROWS = 8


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


def _run_section(attrs: dict, joint: bool, w: _Writer) -> Section:
    s = Section("Run settings", "run")
    try:
        table = settings.run_settings_table(attrs)
        note = ("Generated from the run configuration stored in the run file (every option as resolved for this "
                "run), the data's name and sha256, and the run's provenance.")
    except BayesfootError as exc:
        table = pd.DataFrame(settings.data_rows(attrs) + settings.provenance_rows(attrs), columns=settings.COLUMNS)
        note = f"Data and provenance only: {exc}."
    s.table(table, note, w.table(table, "table_run.csv"))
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
        "(extrapolation). The blue bands are drawn over the orange ones, with solid edges (orange: dashed), so "
        "the narrower cohort band stays visible inside the new subject's.")
    s.p("Residual strips (Subjects): one row per subject and one column per fitted frequency, per area, coloured "
        "by the datum's distance from the posterior predictive median in units of the half-width of its 90 % "
        "interval: pale within ±0.5, deeper colours beyond ±1 (outside the interval), red above, blue below. "
        "Scattered colours are noise; a stretch of one colour along a row is that subject's systematic misfit.")
    s.p("Coverage: the share of observed points (real and imaginary parts) inside the 90 % posterior predictive "
        "interval of the replicated observations (model plus noise). Near 90 % is calibrated; much lower means "
        "the model or the noise model misses structure (the bands are too narrow); much higher means the noise "
        "scale is inflated. Compare the 50 % and 90 % columns: 90 % right but 50 % well above 50 % means the "
        "residuals are heavier-tailed than the normal noise model (a few large systematic misfits inflate the "
        "noise scale; try likelihood = 'student' (--config) or look at the per-subject figures). "
        "Thesis error ε = sqrt(mean_f |T̃ − T|²) (thesis §2.4.4), for the posterior-mean curve "
        "and as a posterior distribution.")
    s.p("Contraction 1 − posterior var / prior var: near 1 the data determine the quantity; near 0 the posterior is "
        "the prior (the data say nothing about it). Pooled parameters have no subject random effect (τ ≡ 0).")
    s.p("Diagnostics: R-hat ≤ 1.01, bulk ESS ≥ 400, no divergent transitions, E-BFMI ≥ 0.3. If a run fails them, "
        "do not interpret it: rerun with more --warmup/--draws, check the rank plots for a stuck chain, and "
        "see docs/guide.md.")
    return s


def _posture_sections(view, attrs: dict, w: _Writer, suffix: str, tag: str) -> tuple[list[Section], dict]:
    model = attrs["model"]
    head = f"{model}, {view.posture}" + (" — SYNTHETIC DATA" if attrs["synthetic"] else "")
    out: list[Section] = []
    key: dict = {}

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
        png = w.figure(figures.subjects_figure(view, q, f"Each subject's fit, {q}: {head}"), name)
        s.figure(png, f"Residual strips of the {q}: per area, a row per subject and a column per fitted "
                 "frequency, coloured by (datum − posterior predictive median) / half-width of the 90 % posterior "
                 "predictive interval of the replicated datum. White: on the median; |value| > 1 (the deeper "
                 "colours): outside the 90 % interval; red above, blue below. Right of each row: the share of the "
                 "subject's points inside the interval. A run of one colour along a row is a systematic misfit "
                 "of that subject.", name)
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
    csv = w.table(pop, f"table_parameters{suffix}.csv")
    medians, spread = tables.split_population_table(pop)
    s.table(medians, "Population medians exp(μ) with 90 % intervals next to the thesis values (prior centre, "
            "thesis Table 17) and the prior 90 % interval; prior-to-posterior contraction 1 − var_post/var_prior; "
            "whether the data inform μ (median subject least-squares sd / √subjects below half the prior sd). "
            "The CSV holds this table and the next in one.", csv)
    s.table(spread, "Subject spread τ (log units; pooled: one value for every subject, τ ≡ 0) with its "
            "contraction" + (", and the spread ω of a subject's deviation from posture to posture (log units, "
                             "posture_deviation)" if "omega median" in spread else "") + ".", csv)
    noise = tables.noise_table(view)
    s.table(noise, "Noise scales (sd of the real and imaginary residual parts; with the relative "
            "transmissibility noise scale (Run settings), sigma_t is that sd over the datum's gain |T|).",
            w.table(noise, f"table_noise{suffix}.csv"))
    top = tables.strongest_correlations(view)
    s.table(top, "Strongest posterior correlations between population-level quantities.",
            w.table(top, f"table_correlations{suffix}.csv"))
    name = f"fig_correlations{suffix}.png"
    s.figure(w.figure(figures.correlation_figure(view, top, f"Posterior dependencies: {head}"), name),
             "Correlation matrix of μ and log τ, and the six strongest pairs.", name)
    key["contraction"] = pop[["parameter", "contraction mu", "data inform mu"]]
    key["population"] = pop
    out.append(s)
    return out, key


def _answer_section(idata, attrs: dict, views: list, pops: dict, w: _Writer, joint: bool) -> tuple[Section, object]:
    """The first section: the verdict, the population values with 90 % intervals, and the per-area fit."""
    max_depth = attrs["run_config"].get("max_tree_depth")
    diag, source = verdict.run_diagnostics(idata)
    s = Section("Verdict and population values", "answer")
    left = Section("", "")
    left.p(verdict.verdict_text(diag, idata), "ok verdict" if diag.ok else "fail verdict")
    left.table(verdict.checks_table(diag, max_depth),
               "Convergence checks (" + ("as stored in the run file" if source == "stored" else "from the draws")
               + "; see Diagnostics).")
    answer = tables.answer_table(pops)
    left.table(answer, "Population median exp(μ), 90 % interval" + ("" if joint else ", thesis value V0")
               + "; subject spread τ (log units). *: not informed by the data. More in Parameters.")
    right = Section("", "")
    model = attrs["model"]
    for v in views:
        suffix, tag = (f"_{v.posture}", f" ({v.posture})") if joint else ("", "")
        head = f"{model}, {v.posture}" + (" — SYNTHETIC DATA" if attrs["synthetic"] else "")
        name = f"fig_areas{suffix}.png"
        png = w.figure(figures.area_bands_figure(v, attrs["band_hz"], f"Fit per area: {head}"), name)
        right.figure(png, f"Fit per area{tag}: magnitude and phase; data mean ± SD (hatched) and the data's "
                     "cohort mean (dashed); posterior predictive 50/90 % bands of the cohort mean (blue, solid "
                     "edges) over those of a new subject from the population (orange, dashed edges). Grey: "
                     "outside the fitted band.", name)
    s.columns(left, right)
    return s, diag


def build_report(run_path: str | os.PathLike, out_dir: str | os.PathLike | None = None,
                 log: Callable[[str], None] = print) -> Path:
    """Write ``out_dir`` (default ``RUN_report`` beside the run) holding report.html, PNGs and CSVs.

    The page opens with the verdict, the population values and the per-area fit; the run settings come after
    the results. The directory is assembled under a temporary name and renamed into place, so a failure never
    leaves a half-written report; an existing earlier report at ``out_dir`` is replaced whole.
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
        views = [posture_view(idata, p) for p in postures(idata)]
        pops = {v.posture: tables.population_table(v, attrs["model"]) for v in views}
        log("report: verdict, population values and the fit per area ...")
        answer, diag = _answer_section(idata, attrs, views, pops, w, joint)
        sections = [answer]
        summary = Section("Summary", "summary")
        sections.append(summary)
        keys = {}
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
        sections.append(_diagnostics_section(idata, attrs, w, diag))
        sections.append(_run_section(attrs, joint, w))
        sections.append(_how_to_read())
        _fill_summary(summary, diag, keys, attrs)

        title = f"bayesfoot uncertainty report: {attrs['model']}, posture {attrs['posture']}"
        page = render_page(title, synthetic_banner_text(attrs), sections)
        (tmp / REPORT_HTML).write_text(page, encoding="utf-8")
        (tmp / "run.json").write_text(json.dumps({"run_file": str(Path(run_path).resolve()),
                                                  "files": sorted(w.files + [REPORT_HTML])}, indent=1))
        replace_directory(tmp, out, REPORT_HTML)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def synthetic_banner_text(attrs: dict) -> str | None:
    """The report's banner for a run of synthetic data, naming them (the bundled cohort, or a file marked synthetic
    with its title, as the console summary does); None for a run of measured data."""
    line = synthetic_banner(attrs, bundled_cohort_sha256())
    return None if line is None else line.strip("* ")


def _diagnostics_section(idata, attrs: dict, w: _Writer, diag) -> Section:
    max_depth = attrs["run_config"].get("max_tree_depth")
    s = Section("Diagnostics", "diagnostics")
    s.p(verdict.verdict_text(diag, idata), "ok" if diag.ok else "fail")
    dt = tables.diagnostics_table(idata)
    csv = w.table(dt, "table_diagnostics.csv")
    by_site = tables.diagnostics_by_site(dt)
    s.table(by_site, "Per site (variable): worst R-hat and lowest bulk and tail ESS over its quantities "
            "(pooled τ ≡ 0 omitted). The CSV lists every quantity.", csv)
    worst = tables.worst_quantities(dt, N_WORST_ROWS)
    s.table(worst, f"The {len(worst)} quantities with the highest R-hat, with their effective sample sizes and "
            "Monte Carlo standard errors.", csv)
    st = tables.sampler_table(idata, max_depth)
    s.table(st, "Sampler statistics per chain.", w.table(st, "table_sampler.csv"))
    sub = tables.subject_diagnostics(idata)
    s.p(f"Subject-level values θ: worst R-hat {sub['max R-hat']:.3f}, lowest bulk ESS {sub['min ESS bulk']:.0f}.")
    top = list(dt["quantity"].head(N_WORST))
    name = "fig_diagnostics.png"
    s.figure(w.figure(figures.diagnostics_figure(idata.posterior, idata.sample_stats, top,
                                                 "Worst-mixing population quantities (highest R-hat)",
                                                 names=dict(zip(dt["quantity"], dt["label"]))), name),
             "Trace and rank histograms of the quantities with the highest R-hat.", name)
    return s


def _fill_summary(summary: Section, diag, keys: dict, attrs: dict) -> None:
    if attrs["synthetic"]:
        summary.p("Made from SYNTHETIC data: the numbers describe a simulated cohort.", "fail")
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
                  + ("" if diag.ok else " The run failed its convergence checks: these numbers are not reliable."))
