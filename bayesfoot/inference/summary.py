"""Console summary of a run: population medians with 90 % intervals next to the thesis values."""

from __future__ import annotations

from functools import lru_cache

import arviz as az
import numpy as np
import xarray as xr

from bayesfoot.inference import am_discrepancy, components
from bayesfoot.inference.config import GAIN_PRIOR_SCALE, RunConfig
from bayesfoot.inference.labels import readable_text
from bayesfoot.inference.sampling import Diagnostics
from bayesfoot.models import get_model


def _at_posture(da, posture: str | None):
    return da.sel(posture=posture) if posture is not None and "posture" in da.dims else da


def population_table(idata: az.InferenceData, posture: str | None = None) -> list[dict]:
    """Per parameter: posterior median and 90 % interval of exp(μ), thesis value, τ, contraction, and whether
    the data inform μ (``mu_informed``, from the least-squares start: ``start.population_informed``).

    ``posture`` selects one posture of a joint (``--posture all``) run.
    """
    post = idata.posterior
    model = get_model(post.attrs["model"])
    const = idata.constant_data
    prior_sd = _at_posture(const["prior_mu_scale"], posture).values
    thesis = _at_posture(const["thesis_log_value"] if "thesis_log_value" in const else const["prior_mu_loc"],
                         posture).values
    mu = _at_posture(post["mu"], posture).stack(sample=("chain", "draw")).values  # (P, n)
    tau = post["tau"].stack(sample=("chain", "draw")).values
    omega = post["omega"].stack(sample=("chain", "draw")).values if "omega" in post else None
    # run files from before the criterion existed have no mu_informed: every row then counts as informed
    informed = _at_posture(const["mu_informed"], posture).values if "mu_informed" in const else np.ones(len(mu))
    rows = []
    for j, p in enumerate(model.parameters):
        q5, q50, q95 = np.exp(np.quantile(mu[j], [0.05, 0.5, 0.95]))
        rows.append({
            "parameter": p.name, "alias": p.alias, "units": p.units,
            "median": q50, "q05": q5, "q95": q95, "thesis": float(np.exp(thesis[j])),
            "tau_median": float(np.median(tau[j])),
            "contraction": float(1 - np.var(mu[j]) / prior_sd[j] ** 2),
            "data_informed": bool(informed[j]),
        } | ({} if omega is None else {"omega_median": float(np.median(omega[j]))}))
    return rows


def change_table(idata: az.InferenceData) -> list[dict]:
    """Joint runs: % change of each parameter vs the reference posture (median, 90 % interval, P(> 0))."""
    post = idata.posterior
    if "change_pct" not in post:
        return []
    rows = []
    for contrast in post["contrast"].values:
        ch = post["change_pct"].sel(contrast=contrast).stack(sample=("chain", "draw"))
        for name in post["parameter"].values:
            v = ch.sel(parameter=name).values
            q5, q50, q95 = np.quantile(v, [0.05, 0.5, 0.95])
            rows.append({"contrast": str(contrast), "parameter": str(name), "median_pct": q50, "q05_pct": q5,
                         "q95_pct": q95, "p_increase": float(np.mean(v > 0))})
    return rows


def _table_lines(idata: az.InferenceData, posture: str | None) -> list[str]:
    rows = population_table(idata, posture)
    with_omega = bool(rows) and "omega_median" in rows[0]
    lines = [f"{'param':6s} {'median':>11s} {'90% interval':>25s} {'thesis V0':>11s} {'units':10s} "
             f"{'tau':>6s} " + (f"{'omega':>6s} " if with_omega else "") + f"{'contr.':>6s}"]
    for r in rows:
        tau = f"{r['tau_median']:6.3f}" if r["tau_median"] > 0 else "pooled"
        omega = (f"{r['omega_median']:6.3f} " if r["tau_median"] > 0 else f"{'':6s} ") if with_omega else ""
        lines.append(f"{r['parameter']:6s} {r['median']:11.4g} [{r['q05']:11.4g}, {r['q95']:11.4g}] "
                     f"{r['thesis']:11.4g} {r['units']:10s} {tau:>6s} {omega}{r['contraction']:6.2f}"
                     + ("" if r["data_informed"] else " *"))
    if with_omega:
        lines.append("omega: sd of a subject's own deviation in each posture about its shared effect "
                     "(posture_deviation)")
    if any(r["tau_median"] == 0 for r in rows):
        lines.append("pooled: one value for every subject; its interval ignores the subjects' real differences and "
                     "was too narrow in the synthetic-cohort recovery (BENCHMARKS.md)")
    if not all(r["data_informed"] for r in rows):
        lines.append("*: the data do not inform this population median (the subjects' least-squares fits leave it "
                     "free): its interval is the prior's, shaped by the model's misfit; not a measurement")
    return lines


#: a lag-one residual correlation at or above this is reported as a misfit or correlated noise
CORRELATED_RESIDUALS = 0.3


def lag_correlation(r: np.ndarray, lag: int = 1) -> float:
    """Mean over series of the lag-``lag`` autocorrelation of real series ``r`` (..., n), each centred on its mean
    (the textbook estimator: Σ x_k x_(k+lag) / Σ x_k², biased by about −(1 + 4ρ)/n for a short AR(1) series)."""
    x = r - r.mean(axis=-1, keepdims=True)
    num = np.sum(x[..., lag:] * x[..., :-lag], axis=-1)
    den = np.sum(x * x, axis=-1)
    return float(np.mean(np.divide(num, den, out=np.zeros_like(num), where=den > 0)))


def residual_correlation(idata: az.InferenceData, posture: str | None = None) -> dict[str, float]:
    """Per area: the lag-one correlation over the fitted frequencies of the residual, data minus the posterior
    median of the subject's noise-free expectation (``t_expected``, what the H1 estimator measures of the model,
    where the run modelled it; else the noise-free curve itself; real and imaginary parts, averaged over
    subjects). Near 0 where the noise model's independence holds; empty when the run file lacks the curves."""
    pp, od = getattr(idata, "posterior_predictive", None), idata.observed_data
    if pp is None or "t_subject_re" not in pp or "transmissibility_re" not in od:
        return {}
    f = od["frequency"].values

    def expected(part: str) -> xr.DataArray:
        if f"t_expected_{part}" in pp:
            return _at_posture(pp[f"t_expected_{part}"], posture).median(("chain", "draw"))
        return (_at_posture(pp[f"t_subject_{part}"], posture).median(("chain", "draw"))
                .sel(frequency_full=f).rename(frequency_full="frequency").assign_coords(frequency=f))

    resid = [(_at_posture(od[f"transmissibility_{part}"], posture) - expected(part))
             .transpose("area", "subject", "frequency").values for part in ("re", "im")]
    return {str(a): lag_correlation(np.concatenate([r[i] for r in resid]))
            for i, a in enumerate(od["area"].values)}


def _residual_correlation_lines(idata: az.InferenceData, posture: str | None) -> list[str]:
    rho = residual_correlation(idata, posture)
    if not rho:
        return []
    lines = ["residual correlation between neighbouring fitted frequencies per area: "
             + ", ".join(f"{a} {r:+.2f}" for a, r in rho.items())]
    const, post = getattr(idata, "constant_data", None), getattr(idata, "posterior", None)
    fitted = const["area_fitted"] if const is not None and "area_fitted" in const else None
    high = [f"{a} ({r:+.2f})" for a, r in rho.items()
            if r >= CORRELATED_RESIDUALS and (fitted is None or bool(np.any(fitted.sel(area=a))))]
    cfg = _run_config(post)
    discrepancy = cfg.discrepancy if cfg is not None else "none"
    if high and discrepancy != "none":
        lines.append(f"  correlated (>= {CORRELATED_RESIDUALS}) in {', '.join(high)}; this run's discrepancy "
                     f"{discrepancy} models residuals that are not independent")
    elif high:
        lines.append(f"  correlated (>= {CORRELATED_RESIDUALS}) in {', '.join(high)}: a misfit the model cannot "
                     "follow, or noise correlated over frequency; the likelihood counts these residuals as "
                     "independent and overstates what they tell (frequency_stride; BENCHMARKS.md section 2)")
    return lines


def _run_config(post) -> RunConfig | None:
    """The run's configuration from a posterior group's attributes, or None without one."""
    return RunConfig.from_json(post.attrs["run_config"]) if post is not None and "run_config" in post.attrs else None


def _noise_lines(idata: az.InferenceData, posture: str | None) -> list[str]:
    post = idata.posterior
    sig = _at_posture(post["sigma_t"], posture).median(("chain", "draw")).values
    areas = [str(a) for a in post["area"].values]
    lines = ["noise scale (median) per area: " + ", ".join(f"{a} {s:.4f}" for a, s in zip(areas, sig))]
    if "sigma_am" in post:
        lines.append(f"noise scale apparent mass: {float(_at_posture(post['sigma_am'], posture).median()):.4f}")
    if "toe_fr_hz" in post:
        fr, zeta = (_at_posture(post[k], posture) for k in ("toe_fr_hz", "toe_zeta"))
        q = [float(v) for v in fr.quantile([0.05, 0.5, 0.95]).values]
        line = (f"toe soft-tissue resonance: f_r {q[1]:.1f} Hz [{q[0]:.1f}, {q[2]:.1f}], damping ratio "
                f"{float(zeta.median()):.3f}")
        if "toe_fr_sd" in post:
            sd_fr, sd_z = (float(post[k].median()) for k in ("toe_fr_sd", "toe_zeta_sd"))
            line += f"; spread over subjects (sd of log) f_r {sd_fr:.3f}, damping ratio {sd_z:.3f}"
        lines.append(line)
    if am_discrepancy.SITE in post and "frequency_am" in idata.observed_data.coords:
        lines.append(_am_discrepancy_line(idata, posture))
    return lines + _gain_lines(post, posture) + _residual_correlation_lines(idata, posture)


#: a gain-discrepancy sd whose posterior median lies above this is flagged: the HalfNormal(0.1) prior's 95th
#: percentile, where the prior, not the data, bounds how large the systematic error may be
GAIN_EDGE = 1.96 * GAIN_PRIOR_SCALE


def _gain_lines(post, posture: str | None) -> list[str]:
    """The gain discrepancy's sds per area (posterior medians, in %), and a warning where one is at its prior's
    edge."""
    if "gain_sd" not in post:
        return []
    areas = [str(a) for a in post["area"].values]
    g0, g1 = (_at_posture(post[k], posture).median(("chain", "draw")).values for k in ("gain_sd", "gain_slope_sd"))
    lines = ["systematic gain/phase error per area (sd over subjects, median): "
             + ", ".join(f"{a} {100 * a0:.1f} %" for a, a0 in zip(areas, g0))
             + "; its drift over the band: " + ", ".join(f"{a} {100 * a1:.1f} %" for a, a1 in zip(areas, g1))]
    edge = [a for a, a0, a1 in zip(areas, g0, g1) if max(a0, a1) > GAIN_EDGE]
    if edge:
        lines.append(f"  at its prior's edge (> {100 * GAIN_EDGE:.0f} %) in {', '.join(edge)}: the model misfits "
                     "there by more than a gain and a drift; the intervals of what those areas inform are too narrow")
    return lines


def _am_discrepancy_line(idata: az.InferenceData, posture: str | None) -> str:
    """Range of the posterior-median gain |1 + δ(f)| of the apparent-mass discrepancy."""
    w = _at_posture(idata.posterior[am_discrepancy.SITE], posture).stack(s=("chain", "draw"))
    w = w.transpose("s", ...).values  # (draws, K, 2)
    f = idata.observed_data["frequency_am"].values
    gain = np.median(np.abs(np.asarray(am_discrepancy.factor(am_discrepancy.spline_basis(f, w.shape[1]), w))),
                     axis=0)
    lo, hi = int(np.argmin(gain)), int(np.argmax(gain))
    line = (f"apparent-mass discrepancy: model gain |1 + delta| from {gain[lo]:.3f} ({f[lo]:g} Hz) to "
            f"{gain[hi]:.3f} ({f[hi]:g} Hz)")
    return line


def diagnostics_line(diag: Diagnostics) -> str:
    return (f"diagnostics: max R-hat {diag.max_rhat:.3f}, min bulk ESS {diag.min_ess_bulk:.0f} ({diag.worst}), "
            f"min tail ESS {diag.min_ess_tail:.0f}, divergences {diag.divergences}, "
            f"tree-depth saturation {100 * diag.tree_depth_saturation:.1f}%, min E-BFMI {diag.min_ebfmi:.2f}")


@lru_cache(maxsize=1)
def bundled_cohort_sha256() -> str | None:
    """sha256 of the cohort file the package ships (None where it ships none; nothing is generated here)."""
    from bayesfoot.data.default_cohort import shipped_cohort_path
    from bayesfoot.inference.run_file import file_sha256

    path = shipped_cohort_path()
    return file_sha256(path) if path.is_file() else None


def synthetic_banner(attrs: dict, bundled_sha256: str | None) -> str | None:
    """The console's first line for a run of synthetic data (attrs ``synthetic``), naming what the data are: the
    bundled cohort (same sha256 as ``bundled_sha256``) or a file marked synthetic, with its title; else None."""
    if not int(attrs.get("synthetic", 0)):
        return None
    sha = str(attrs.get("data_sha256", ""))
    if bundled_sha256 is not None and sha == bundled_sha256:
        what = "the bundled synthetic cohort"
    else:
        source = str(attrs.get("data_source", "")) or "the data file"
        title = str(attrs.get("data_title", "")).strip()
        what = f"a file marked synthetic, {source}" + (f" ('{title}')" if title else "")
    return f"*** SYNTHETIC DATA: results describe {what}, not real subjects ***"


def format_summary(idata: az.InferenceData, diag: Diagnostics) -> str:
    post = idata.posterior
    lines = []
    if int(post.attrs.get("synthetic", 0)):
        lines.append(synthetic_banner(post.attrs, bundled_cohort_sha256()))
    lines.append(f"model {post.attrs['model']}, posture {post.attrs['posture']}, band {post.attrs['band_hz']} Hz")
    if (choice := components.stored_choice(post.attrs)) is not None and (line := components.describe(choice)):
        lines.append(line)
    postures = [str(p) for p in post["posture"].values] if "posture" in post["mu"].dims else [None]
    for p in postures:
        if p is not None:
            lines.append(f"-- posture {p} --")
        lines += _table_lines(idata, p) + _noise_lines(idata, p)
    changes = change_table(idata)
    if changes:
        lines.append(f"% change vs {postures[0]} (median [90% interval], P(increase)):")
        for r in changes:
            lines.append(f"  {r['contrast']:9s} {r['parameter']:6s} {r['median_pct']:+8.1f} "
                         f"[{r['q05_pct']:+8.1f}, {r['q95_pct']:+8.1f}]  P(>0) {r['p_increase']:.2f}")
    lines.append(readable_text(diagnostics_line(diag), idata))  # frequencies rounded to the data's grid
    if diag.ok:
        lines.append("convergence checks passed (R-hat <= 1.01, bulk ESS >= 400, no divergences)")
    else:
        lines.append("!!! CONVERGENCE CHECKS FAILED: " + "; ".join(readable_text(f, idata) for f in diag.failures))
        lines.append("!!! do not use these results before rerunning with more --warmup/--draws or checking the model")
    return "\n".join(lines)
