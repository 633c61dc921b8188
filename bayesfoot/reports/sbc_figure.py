"""SBC figures: rank histograms and ECDF differences with simultaneous bands (reads ranks, never refits).

Histogram band: per-bin binomial limits, Bonferroni over bins (simultaneous ≥ 1 − α).
ECDF-difference band: Säilynoja, Bürkner & Vehtari (2022), Statistics and Computing
32:32, pointwise level tuned by simulation for simultaneous coverage 1 − α.
"""

from __future__ import annotations

import numpy as np

from bayesfoot.orchestration.sbc_stats import default_bins, ecdf_band, ecdf_difference, histogram_band, rank_histogram
from bayesfoot.reports.model_figure import save_figure_atomic


def _grid(n: int, ncols: int = 6):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncols = min(ncols, n)
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.3 * ncols, 1.9 * nrows), squeeze=False,
                             constrained_layout=True)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return plt, fig, axes.ravel()


def _title(name: str, verdicts: dict | None) -> tuple[str, str]:
    if not verdicts or name not in verdicts:
        return name, "k"
    v = verdicts[name]
    return f"{name}  p={v['ecdf_p']:.2f}  n={v['n']}", ("firebrick" if v["uniform"] is False else "k")


def plot_rank_histograms(ranks: dict[str, np.ndarray], n_draws: int, path: str, *, alpha: float = 0.05,
                         verdicts: dict | None = None, suptitle: str = "") -> None:
    """One panel per parameter: rank counts, expected count and the simultaneous band."""
    plt, fig, axes = _grid(len(ranks))
    for ax, (name, r) in zip(axes, ranks.items()):
        bins = default_bins(len(r), n_draws)
        counts, expected, edges = rank_histogram(r, n_draws, bins)
        lo, hi = histogram_band(len(r), n_draws, bins, alpha)
        ax.stairs(hi, edges, baseline=lo, fill=True, color="0.85", label=f"{100 * (1 - alpha):.0f}% band")
        ax.stairs(counts, edges, color="C0", lw=1.5)
        ax.stairs(expected, edges, color="0.4", ls="--", lw=0.8)
        title, color = _title(name, verdicts)
        ax.set_title(title, fontsize=8, color=color)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("count", fontsize=8)
    fig.suptitle(suptitle or f"SBC rank histograms (SYNTHETIC), L = {n_draws}", fontsize=10)
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


def plot_ecdf_differences(ranks: dict[str, np.ndarray], n_draws: int, path: str, *, alpha: float = 0.05,
                          verdicts: dict | None = None, suptitle: str = "") -> None:
    """One panel per parameter: ECDF(rank) − uniform CDF with the simultaneous (1 − α) band."""
    plt, fig, axes = _grid(len(ranks))
    bands: dict[int, object] = {}
    for ax, (name, r) in zip(axes, ranks.items()):
        band = bands.setdefault(len(r), ecdf_band(len(r), n_draws, alpha))
        z, diff = ecdf_difference(r, n_draws)
        ax.fill_between(band.z, band.lower, band.upper, color="0.85", step="post")
        ax.step(z, diff, where="post", color="C0", lw=1.2)
        ax.axhline(0, color="0.4", lw=0.6)
        title, color = _title(name, verdicts)
        ax.set_title(title, fontsize=8, color=color)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("ECDF − z", fontsize=8)
    fig.suptitle(suptitle or f"SBC ECDF differences (SYNTHETIC), {100 * (1 - alpha):.0f}% simultaneous bands",
                 fontsize=10)
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)
