"""Report figures (matplotlib, Agg): posterior predictive bands, parameters, diagnostics, posture changes.

Every function takes run-file groups and returns a matplotlib Figure; the caller
saves it (:func:`bayesfoot.reports.model_figure.save_figure_atomic`) and closes it.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import xarray as xr  # noqa: E402

from bayesfoot.reports.runfile import SAMPLE_DIMS, PostureView, complex_var, draws  # noqa: E402
from bayesfoot.reports.tables import (  # noqa: E402
    HALFNORMAL_SD,
    Z90,
    population_draws,
    reference_posture,
    thesis_log_values,
)

COHORT = "#1f5fa8"  # posterior predictive of the cohort-mean response
NEW = "#e07b00"  # posterior predictive of a new subject from the population
DATA = "0.25"
AREA_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e")
POSTURE_COLOURS = {"neutral": "#1f5fa8", "forward": "#d95f02", "backward": "#1b9e77"}
#: quantiles of a 90 % and a 50 % central band and the median
QS = (0.05, 0.25, 0.5, 0.75, 0.95)


def _style(ax) -> None:
    ax.grid(alpha=0.3, lw=0.6)
    ax.tick_params(labelsize=8)


def bands(x: np.ndarray) -> np.ndarray:
    """Quantiles QS over the leading (draw) axis: shape (5, ...)."""
    return np.quantile(x, QS, axis=0)


def phase_deg(z: np.ndarray, axis: int = -1) -> np.ndarray:
    """Phase [deg], unwrapped along the frequency axis."""
    return np.degrees(np.unwrap(np.angle(z), axis=axis))


def _draw_bands(ax, f, q, colour, label, alpha=(0.18, 0.38), zorder: float = 1.0, outline: str | None = None
                ) -> None:
    """50/90 % bands and median of quantiles ``q`` (5, F); ``outline`` a line style for the 90 % band's edges."""
    ax.fill_between(f, q[0], q[4], color=colour, alpha=alpha[0], lw=0, label=f"{label} 90%", zorder=zorder)
    ax.fill_between(f, q[1], q[3], color=colour, alpha=alpha[1], lw=0, label=f"{label} 50%", zorder=zorder + 0.1)
    if outline:
        for k in (0, 4):
            ax.plot(f, q[k], color=colour, lw=0.8, ls=outline, zorder=zorder + 0.2)
    ax.plot(f, q[2], color=colour, lw=1.3, zorder=zorder + 0.3)


def _draw_predictive(ax, f, new_q, cohort_q) -> None:
    """A new subject's bands (light orange, dashed edges) under the cohort mean's (blue, solid edges), so the
    narrower cohort band stays visible inside the wider one."""
    _draw_bands(ax, f, new_q, NEW, "new subject", alpha=(0.16, 0.30), zorder=1.0, outline="--")
    _draw_bands(ax, f, cohort_q, COHORT, "cohort mean", alpha=(0.45, 0.75), zorder=3.0, outline="-")


def _mark_band(ax, f_full, band_hz) -> None:
    lo, hi = band_hz
    if f_full[0] < lo:
        ax.axvspan(f_full[0], lo, color="0.92", zorder=0, lw=0)
    if f_full[-1] > hi:
        ax.axvspan(hi, f_full[-1], color="0.92", zorder=0, lw=0)


def _subject_data(view: PostureView) -> tuple[np.ndarray, np.ndarray]:
    t = complex_var(view.observed, "transmissibility").transpose("subject", "frequency", "area").values
    return view.observed["frequency"].values, t


def area_bands_figure(view: PostureView, band_hz: tuple[float, float], title: str) -> plt.Figure:
    """A row per area, magnitude |T| and phase vs frequency: data mean ± SD (thesis view) and 50/90 % predictive
    bands of the cohort-mean response drawn over those of a new subject."""
    pp = view.predictive
    f_full = pp["frequency_full"].values
    fd, t = _subject_data(view)
    areas = [str(a) for a in pp["area"].values]
    coh = draws(complex_var(pp, "t_cohort_mean").transpose(*SAMPLE_DIMS, "frequency_full", "area"))
    new = draws(complex_var(pp, "t_new_subject").transpose(*SAMPLE_DIMS, "frequency_full", "area"))
    n = len(areas)
    fig, axes = plt.subplots(n, 2, figsize=(6.6, 1.32 * n + 1.1), sharex=True, constrained_layout=True,
                             squeeze=False)
    for i, a in enumerate(areas):
        for col, fn, ylabel in ((0, np.abs, "|T| [-]"), (1, lambda z: phase_deg(z, axis=1), "phase [deg]")):
            ax = axes[i, col]
            _mark_band(ax, f_full, band_hz)
            _draw_predictive(ax, f_full, bands(fn(new[:, :, i])), bands(fn(coh[:, :, i])))
            per_subject = np.abs(t[:, :, i]) if col == 0 else phase_deg(t[:, :, i], axis=1)
            m, s = per_subject.mean(axis=0), per_subject.std(axis=0, ddof=1) if len(t) > 1 else 0 * fd
            ax.fill_between(fd, m - s, m + s, facecolor="none", edgecolor=DATA, hatch="////", lw=0.0,
                            alpha=0.5, label="data mean ± SD", zorder=2)
            mean_curve = np.abs(t[:, :, i].mean(0)) if col == 0 else phase_deg(t[:, :, i].mean(0))
            ax.plot(fd, mean_curve, color="k", lw=1.1, ls="--", label="data cohort mean", zorder=4)
            _style(ax)
            ax.set_ylabel(f"{a}\n{ylabel}" if col == 0 else ylabel, fontsize=8)
            if i == 0:
                ax.set_title("magnitude" if col == 0 else "phase", fontsize=9)
            if i == n - 1:
                ax.set_xlabel("frequency [Hz]", fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=7.5, frameon=False)
    fig.suptitle(title, fontsize=10)
    return fig


#: colour limit of the residual strips: |z| = 3 is three half-widths of the 90 % predictive interval
Z_LIMIT = 3.0


def standardised_residuals(view: PostureView, quantity: str) -> np.ndarray:
    """(subject, frequency, area) z = (datum − predictive median) / half-width of the central 90 % posterior
    predictive interval of the replicated observation, for |T| (``quantity`` "magnitude") or the phase [deg]
    (each replicate's phase relative to the subject's median model curve, so no wrapping); |z| > 1 is outside
    the 90 % interval."""
    dims = ("subject", "frequency", "area")
    obs = complex_var(view.observed, "transmissibility").transpose(*dims).values
    rep = draws(complex_var(view.predictive, "transmissibility").transpose(*SAMPLE_DIMS, *dims))
    if quantity == "magnitude":
        x, r = np.abs(obs), np.abs(rep)
    else:
        ref = np.exp(1j * np.angle(np.median(rep.real, 0) + 1j * np.median(rep.imag, 0)))
        x, r = np.degrees(np.angle(obs / ref)), np.degrees(np.angle(rep / ref[None]))
    lo, med, hi = np.quantile(r, [0.05, 0.5, 0.95], axis=0)
    half = np.where(x >= med, hi - med, med - lo)
    return (x - med) / np.where(half > 0, half, np.inf)


def subjects_figure(view: PostureView, quantity: str, title: str) -> plt.Figure:
    """Residual strips, one panel per area: a row per subject, a column per fitted frequency, coloured by the
    standardised residual of :func:`standardised_residuals` (|T| when ``quantity`` is "magnitude", phase when
    "phase"); white is the predictive median, |z| > 1 (outlined colours) outside the 90 % interval. The share of
    each subject's points inside is written at the right of its row."""
    from matplotlib.colors import BoundaryNorm

    z = standardised_residuals(view, quantity)
    f = view.observed["frequency"].values
    subjects = [str(s) for s in view.observed["subject"].values]
    areas = [str(a) for a in view.observed["area"].values]
    edges = np.concatenate([[f[0] - (f[1] - f[0]) / 2], (f[1:] + f[:-1]) / 2, [f[-1] + (f[-1] - f[-2]) / 2]]) \
        if len(f) > 1 else np.array([f[0] - 0.5, f[0] + 0.5])
    levels = np.array([-Z_LIMIT, -2, -1, -0.5, 0.5, 1, 2, Z_LIMIT])
    norm = BoundaryNorm(levels, 256, extend="both")
    height = max(2.6, 0.2 * len(subjects) + 1.4)
    fig, axes = plt.subplots(1, len(areas), figsize=(2.9 * len(areas), height), sharey=True,
                             constrained_layout=True, squeeze=False)
    for i, (ax, a) in enumerate(zip(axes[0], areas)):
        mesh = ax.pcolormesh(edges, np.arange(len(subjects) + 1) - 0.5, z[:, :, i], cmap="RdBu_r", norm=norm)
        inside = np.mean(np.abs(z[:, :, i]) <= 1, axis=1)
        for k, share in enumerate(inside):
            ax.text(1.01, k, f"{100 * share:.0f}%", transform=ax.get_yaxis_transform(), va="center", fontsize=6,
                    color="k" if share >= 0.8 else "#b00020")
        ax.set_title(f"{a}: {100 * np.mean(np.abs(z[:, :, i]) <= 1):.0f} % inside", fontsize=9)
        ax.set_xlabel("frequency [Hz]", fontsize=8)
        ax.set_yticks(range(len(subjects)), subjects, fontsize=7 if len(subjects) <= 12 else 6)
        ax.tick_params(axis="x", labelsize=7)
    axes[0, 0].invert_yaxis()
    axes[0, 0].set_ylabel("subject", fontsize=8)
    bar = fig.colorbar(mesh, ax=axes[0].tolist(), shrink=0.95, pad=0.01, ticks=levels, aspect=15)
    bar.set_label("z: |z| > 1 outside 90 %", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=11)
    return fig


def apparent_mass_figure(view: PostureView, title: str) -> plt.Figure | None:
    """Normalised apparent mass (modulus and phase): data and 50/90 % bands of the cohort mean and a new
    subject; None when the run has no apparent mass."""
    pp, obs = view.predictive, view.observed
    am_obs = complex_var(obs, "apparent_mass")
    coh, new = complex_var(pp, "am_cohort_mean"), complex_var(pp, "am_new_subject")
    if am_obs is None or coh is None or new is None or pp.sizes.get("frequency_am", 0) == 0:
        return None
    f = pp["frequency_am"].values
    coh, new = draws(coh), draws(new)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for ax, fn, ylabel in ((axes[0], np.abs, "|apparent mass| / (M/2) [-]"),
                           (axes[1], lambda z: phase_deg(z, axis=-1), "phase [deg]")):
        _draw_predictive(ax, f, bands(fn(new)), bands(fn(coh)))
        if "subject" in am_obs.dims:
            z = am_obs.transpose("subject", "frequency_am").values
            per = fn(z)
            m, s = per.mean(0), per.std(0, ddof=1) if len(z) > 1 else 0 * f
            ax.fill_between(f, m - s, m + s, facecolor="none", edgecolor=DATA, hatch="////", lw=0, alpha=0.5,
                            label="data mean ± SD", zorder=2)
            ax.plot(f, fn(z.mean(0)), "k--", lw=1.1, label="data cohort mean", zorder=4)
        else:
            ax.plot(f, fn(am_obs.values), "k--", lw=1.1, label="data (cohort mean curve)", zorder=4)
        ax.set(xlabel="frequency [Hz]", ylabel=ylabel)
        _style(ax)
    axes[0].legend(fontsize=8)
    if "am_delta" in view.posterior:  # am_discrepancy: the bands are the model times its fitted factor
        title += " (model × fitted discrepancy 1 + δ)"
    fig.suptitle(title, fontsize=11)
    return fig


def _interval_row(ax, y, q, colour, label=None) -> None:
    ax.plot([q[0], q[4]], [y, y], color=colour, lw=1.3, solid_capstyle="butt", label=label)
    ax.plot([q[1], q[3]], [y, y], color=colour, lw=4.0, solid_capstyle="butt")
    ax.plot([q[2]], [y], "o", color="white", mec=colour, ms=4.5, zorder=3)


def parameters_figure(views: list[PostureView], title: str) -> plt.Figure:
    """Prior vs posterior, per parameter: μ relative to the posture's thesis value (log axis) and the subject
    spread τ.

    Grey: prior 90 % interval; coloured: posterior 50 % (thick) and 90 % (thin) intervals and median."""
    pars = [str(p) for p in views[0].posterior["parameter"].values]
    n = len(pars)
    fig, (a_mu, a_tau) = plt.subplots(1, 2, figsize=(11, 0.36 * n + 1.6), sharey=True, constrained_layout=True)
    offsets = np.linspace(-0.22, 0.22, len(views)) if len(views) > 1 else [0.0]
    tau = draws(views[0].posterior["tau"])
    tau_scale = views[0].constant["prior_tau_scale"].values
    for v, off in zip(views, offsets):
        thesis = thesis_log_values(v.constant)
        loc = v.constant["prior_mu_loc"].values - thesis
        scale = v.constant["prior_mu_scale"].values
        mu = draws(v.posterior["mu"])
        q = np.exp(bands(mu - thesis[None]))
        colour = POSTURE_COLOURS.get(v.posture, COHORT)
        for j in range(n):
            y = j + off
            a_mu.plot(np.exp([loc[j] - Z90 * scale[j], loc[j] + Z90 * scale[j]]), [y, y], color="0.8",
                      lw=9 / len(views), solid_capstyle="butt", zorder=0,
                      label="prior 90%" if (j == 0 and off == offsets[0]) else None)
            _interval_row(a_mu, y, q[:, j], colour, label=f"posterior ({v.posture})" if j == 0 else None)
    a_mu.axvline(1.0, color="k", lw=0.8, ls=":")
    _log_ratio_axis(a_mu)
    a_mu.set(xlabel="population median exp(μ) / thesis value V0 [-]", yticks=range(n), yticklabels=pars)
    a_mu.invert_yaxis()
    a_mu.legend(fontsize=8, loc="lower left")
    varying = tau.std(axis=0) > 0
    qt = bands(tau)
    # HalfNormal(s) central 90 %: quantiles s·Φ⁻¹(0.525) and s·Φ⁻¹(0.975)
    lo, hi = 0.06270677794321385, 1.959963984540054
    for j in range(n):
        a_tau.plot([lo * tau_scale[j], hi * tau_scale[j]], [j, j], color="0.8", lw=9, solid_capstyle="butt",
                   zorder=0, label="prior 90%" if j == 0 else None)
        if varying[j]:
            _interval_row(a_tau, j, qt[:, j], "k", label="posterior" if j == 0 else None)
        else:
            a_tau.text(0.02, j, "pooled (τ = 0)", va="center", fontsize=7, color="0.35",
                       transform=a_tau.get_yaxis_transform())
    a_tau.set(xlabel="subject spread τ [log units] (≈ relative SD)")
    a_tau.legend(fontsize=8, loc="lower right")
    for ax in (a_mu, a_tau):
        _style(ax)
    fig.suptitle(f"{title} (prior sd of τ: {tau_scale[0] * HALFNORMAL_SD:.2f})", fontsize=11)
    return fig


def _log_ratio_axis(ax) -> None:
    """Log x axis with plain 1-3-10 tick labels (no crowded minor labels)."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator

    ax.set_xscale("log")
    lo, hi = ax.get_xlim()
    ticks = [m * 10.0**e for e in range(-8, 9) for m in (1, 3) if lo <= m * 10.0**e <= hi]
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())


def correlation_figure(view: PostureView, top: pd.DataFrame, title: str) -> plt.Figure:
    """Posterior correlation matrix of population quantities and scatter plots of the strongest pairs."""
    names, x = population_draws(view)
    r = np.corrcoef(x, rowvar=False)
    fig = plt.figure(figsize=(14, 6.2), constrained_layout=True)
    gs = fig.add_gridspec(2, 5, width_ratios=[2.6, 1, 1, 1, 0.001])
    ax = fig.add_subplot(gs[:, 0])
    im = ax.imshow(r, cmap="RdBu_r", vmin=-1, vmax=1)
    ax.set_xticks(range(len(names)), names, rotation=90, fontsize=6)
    ax.set_yticks(range(len(names)), names, fontsize=6)
    fig.colorbar(im, ax=ax, shrink=0.7, label="posterior correlation")
    ax.set_title("population-level posterior correlations", fontsize=9)
    for k, row in enumerate(top.head(6).itertuples()):
        a = fig.add_subplot(gs[k // 3, 1 + k % 3])
        xa, xb = x[:, names.index(row.a)], x[:, names.index(row.b)]
        a.plot(xa, xb, ".", ms=2, alpha=0.4, color=COHORT)
        a.set_xlabel(f"{row.a} [log]", fontsize=8)
        a.set_ylabel(f"{row.b} [log]", fontsize=8)
        a.set_title(f"r = {row.correlation:+.2f}", fontsize=9)
        _style(a)
    fig.suptitle(title, fontsize=11)
    return fig


def quantity_draws(posterior: xr.Dataset, label: str) -> np.ndarray:
    """(chain, draw) draws of one scalar quantity named as ArviZ labels it, e.g. ``mu[k_a]``,
    ``mu[neutral, k_a]`` or ``sigma_am``."""
    name, _, rest = label.partition("[")
    da = posterior[name]
    other = [d for d in da.dims if d not in SAMPLE_DIMS]
    if other:
        keys = [k.strip() for k in rest.rstrip("]").split(",")]
        da = da.sel({d: _coord_value(da[d], k) for d, k in zip(other, keys)})
    return da.transpose(*SAMPLE_DIMS).values


def _coord_value(coord: xr.DataArray, key: str):
    for v in coord.values:
        if str(v) == key:
            return v
    return type(coord.values[0])(key)


def diagnostics_figure(posterior: xr.Dataset, sample_stats: xr.Dataset, labels: list[str],
                       title: str, names: dict[str, str] | None = None) -> plt.Figure:
    """Trace (divergent draws marked) and per-chain rank histograms of the given (worst) quantities (ArviZ
    labels; ``names`` the labels to show for them)."""
    div = sample_stats["diverging"].transpose(*SAMPLE_DIMS).values.astype(bool)
    fig, axes = plt.subplots(len(labels), 2, figsize=(11, 1.9 * len(labels) + 0.8), constrained_layout=True,
                             squeeze=False, gridspec_kw={"width_ratios": [2.2, 1]})
    for k, label in enumerate(labels):
        x = quantity_draws(posterior, label)
        n_chain, n_draw = x.shape
        ranks = np.argsort(np.argsort(x.ravel())).reshape(x.shape)
        bins = np.linspace(0, x.size, min(20, max(n_draw // 5, 4)) + 1)
        at, ar = axes[k]
        for c in range(n_chain):
            colour = f"C{c}"
            at.plot(x[c], lw=0.6, color=colour, alpha=0.8)
            d = np.flatnonzero(div[c])
            if len(d):
                at.plot(d, np.full(len(d), np.min(x)), "|", color="red", ms=8, label="divergent" if c == 0 else None)
            hist, _ = np.histogram(ranks[c], bins=bins)
            ar.stairs(hist, bins, color=colour, lw=1.2)
        ar.axhline(n_draw / (len(bins) - 1), color="k", ls=":", lw=0.8)
        at.set_ylabel((names or {}).get(label, label), fontsize=8)
        ar.set_ylabel("count", fontsize=8)
        at.set_xlabel("draw", fontsize=8)
        ar.set_xlabel("rank of draw among all chains", fontsize=8)
        for ax in (at, ar):
            _style(ax)
    axes[0, 0].set_title("trace per chain (red ticks: divergent transitions)", fontsize=9)
    axes[0, 1].set_title("rank histogram per chain (flat = mixed)", fontsize=9)
    fig.suptitle(title, fontsize=11)
    return fig


def change_figure(table: pd.DataFrame, idata, title: str) -> plt.Figure:
    """Forest plot of each parameter's % change of the population median vs the reference posture:
    50/90 % intervals, P(change > 0) written beside each row, the thesis Table 17 change as a cross.

    Drawn on a log-ratio axis (ticks labelled in %), so that halving and doubling are equally far from 0."""
    ch = idata.posterior["change_pct"]
    ref = reference_posture(idata)
    contrasts = [str(c) for c in ch["contrast"].values]
    pars = [str(p) for p in ch["parameter"].values]
    fig, ax = plt.subplots(figsize=(9, 0.42 * len(pars) + 1.6), constrained_layout=True)
    offsets = np.linspace(-0.18, 0.18, len(contrasts)) if len(contrasts) > 1 else [0.0]
    for c, off in zip(contrasts, offsets):
        colour = POSTURE_COLOURS.get(c, COHORT)
        sub = table[table["contrast"] == f"{c} vs {ref}"].set_index("parameter")
        for j, p in enumerate(pars):
            x = 1.0 + draws(ch.sel(contrast=c, parameter=p)).ravel() / 100.0
            _interval_row(ax, j + off, bands(x), colour, label=f"{c} vs {ref}" if j == 0 else None)
            if np.isfinite(sub.loc[p, "thesis %"]):
                ax.plot(1.0 + sub.loc[p, "thesis %"] / 100.0, j + off, "x", color="k", ms=4,
                        label="thesis Table 17" if (j == 0 and c == contrasts[0]) else None)
            ax.text(1.01, j + off, f"P(>0) = {sub.loc[p, 'P(change > 0)']:.2f}", color=colour, fontsize=7,
                    va="center", transform=ax.get_yaxis_transform())
    ax.axvline(1.0, color="k", lw=0.8)
    _percent_ratio_axis(ax)
    ax.set(yticks=range(len(pars)), yticklabels=pars, xlabel=f"change of the population median vs {ref} [%]")
    ax.invert_yaxis()
    ax.legend(fontsize=8, loc="lower left")
    _style(ax)
    fig.suptitle(title, fontsize=11)
    return fig


def _percent_ratio_axis(ax) -> None:
    """Log x axis of ratios 1 + change/100, ticks labelled as % change."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator

    ax.set_xscale("log")
    lo, hi = ax.get_xlim()
    candidates = [0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 0.8, 1.0, 1.25, 2, 5, 10, 20, 50, 100]
    ticks = [t for t in candidates if lo <= t <= hi]
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda r, _: f"{100 * (r - 1):+.0f}"))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())
