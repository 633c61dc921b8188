"""Rank statistics and uniformity tests for simulation-based calibration (pure numpy/scipy).

A replication's rank is the number of the L thinned posterior draws below the
true value, r ∈ {0, …, L}; for a calibrated posterior r is discrete uniform
(Talts, Betancourt, Simpson, Vehtari & Gelman 2018, "Validating Bayesian
inference algorithms with simulation-based calibration", arXiv:1804.06788).

Two tests per parameter:
- chi-square on the rank histogram (expected counts from the exact bin widths);
- the ECDF simultaneous-band test of Säilynoja, Bürkner & Vehtari (2022),
  "Graphical test for discrete uniformity and its applications in goodness-of-fit
  evaluation and multiple sample comparison", Statistics and Computing 32:32:
  the band's pointwise level γ is set by simulation so that a uniform sample stays
  inside the whole band with probability 1 − α. Here ``ecdf_p_value`` returns
  the corresponding simultaneous p-value (the share of uniform samples whose
  smallest pointwise binomial p-value is at most the observed one).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import stats


def thin(draws: np.ndarray, n_keep: int) -> np.ndarray:
    """``n_keep`` evenly spaced draws from ``draws`` (first axis = draws, chains already flattened)."""
    draws = np.asarray(draws)
    if n_keep < 1 or n_keep > draws.shape[0]:
        raise ValueError(f"cannot keep {n_keep} of {draws.shape[0]} draws")
    step = draws.shape[0] // n_keep
    return draws[::step][:n_keep]


def rank_of_truth(draws: np.ndarray, truth: np.ndarray | float) -> np.ndarray:
    """Number of draws strictly below the truth, per component: ints in 0..L (draws: (L, ...))."""
    return np.sum(np.asarray(draws) < np.asarray(truth), axis=0)


def rank_histogram(ranks: np.ndarray, n_draws: int, bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(counts, expected counts, integer bin edges) of ranks in 0..n_draws in ``bins`` near-equal bins."""
    ranks = np.asarray(ranks, dtype=int)
    bins = max(1, min(bins, n_draws + 1))
    edges = np.unique(np.round(np.linspace(0, n_draws + 1, bins + 1)).astype(int))
    counts = np.histogram(ranks, bins=edges)[0]
    expected = len(ranks) * np.diff(edges) / (n_draws + 1)
    return counts, expected, edges


def default_bins(n_replications: int, n_draws: int) -> int:
    """About 5 expected counts per bin (2 to 20 bins), as the chi-square approximation needs."""
    return int(np.clip(n_replications // 5, 2, min(20, n_draws + 1)))


def chi2_uniformity(ranks: np.ndarray, n_draws: int, bins: int | None = None) -> tuple[float, float]:
    """Chi-square statistic and p-value of the rank histogram against discrete uniformity."""
    ranks = np.asarray(ranks, dtype=int)
    bins = default_bins(len(ranks), n_draws) if bins is None else bins
    counts, expected, _ = rank_histogram(ranks, n_draws, bins)
    res = stats.chisquare(counts, expected)
    return float(res.statistic), float(res.pvalue)


def ecdf_points(n_draws: int, max_points: int = 50) -> np.ndarray:
    """Rank thresholds c (0..L−1) where the ECDF is compared; F(c) = (c + 1)/(L + 1) under uniformity."""
    k = min(n_draws, max_points)
    return np.unique(np.round(np.linspace(0, n_draws - 1, k)).astype(int))


def _min_pointwise_p(counts_below: np.ndarray, n: int, z: np.ndarray) -> np.ndarray:
    """Smallest two-sided binomial p-value over evaluation points (counts_below: (..., K))."""
    lo = stats.binom.cdf(counts_below, n, z)
    hi = stats.binom.sf(counts_below - 1, n, z)
    return np.minimum(1.0, 2.0 * np.minimum(lo, hi)).min(axis=-1)


def _ecdf_counts(ranks: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Number of ranks ≤ each threshold (ranks: (..., N)) → (..., K)."""
    return (np.asarray(ranks)[..., None] <= thresholds).sum(axis=-2)


def _null_min_p(n: int, n_draws: int, n_sim: int, seed: int) -> np.ndarray:
    thresholds = ecdf_points(n_draws)
    z = (thresholds + 1) / (n_draws + 1)
    sims = np.random.default_rng(seed).integers(0, n_draws + 1, size=(n_sim, n))
    return _min_pointwise_p(_ecdf_counts(sims, thresholds), n, z)


def ecdf_p_value(ranks: np.ndarray, n_draws: int, n_sim: int = 2000, seed: int = 20220332) -> float:
    """Simultaneous ECDF test p-value (Säilynoja et al. 2022), by simulation of uniform ranks."""
    ranks = np.asarray(ranks, dtype=int)
    thresholds = ecdf_points(n_draws)
    z = (thresholds + 1) / (n_draws + 1)
    observed = _min_pointwise_p(_ecdf_counts(ranks, thresholds), len(ranks), z)
    null = _null_min_p(len(ranks), n_draws, n_sim, seed)
    return float((np.sum(null <= observed) + 1) / (n_sim + 1))


class EcdfBand(NamedTuple):
    """ECDF-difference band: z = (c+1)/(L+1) and the simultaneous (1 − α) limits of ECDF(c) − z."""

    z: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    gamma: float  # pointwise level that gives simultaneous coverage 1 − α


def ecdf_band(n: int, n_draws: int, alpha: float = 0.05, n_sim: int = 2000, seed: int = 20220332) -> EcdfBand:
    """Simultaneous band for the ECDF difference of n uniform ranks in 0..n_draws."""
    thresholds = ecdf_points(n_draws)
    z = (thresholds + 1) / (n_draws + 1)
    gamma = float(np.quantile(_null_min_p(n, n_draws, n_sim, seed), alpha))
    lower = stats.binom.ppf(gamma / 2, n, z) / n - z
    upper = stats.binom.ppf(1 - gamma / 2, n, z) / n - z
    return EcdfBand(z, lower, upper, gamma)


def ecdf_difference(ranks: np.ndarray, n_draws: int) -> tuple[np.ndarray, np.ndarray]:
    """(z, ECDF(c) − z) at the evaluation thresholds."""
    thresholds = ecdf_points(n_draws)
    z = (thresholds + 1) / (n_draws + 1)
    return z, _ecdf_counts(np.asarray(ranks, dtype=int), thresholds) / len(ranks) - z


def histogram_band(n: int, n_draws: int, bins: int, alpha: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Per-bin count limits covering all bins together with probability ≥ 1 − α (Bonferroni over bins)."""
    edges = rank_histogram(np.zeros(0, int), n_draws, bins)[2]
    p = np.diff(edges) / (n_draws + 1)
    a = alpha / len(p)
    return stats.binom.ppf(a / 2, n, p), stats.binom.ppf(1 - a / 2, n, p)


#: Fewer ranks than this give no verdict (a parameter that rarely gets a random effect, for τ).
MIN_RANKS = 10


class Verdict(NamedTuple):
    """Uniformity verdict of one parameter's ranks."""

    n: int
    chi2: float
    chi2_p: float
    ecdf_p: float
    uniform: bool | None  # ECDF simultaneous test not rejected at α; None: fewer than MIN_RANKS ranks

    def as_dict(self) -> dict:
        return self._asdict()


def uniformity_verdict(ranks: np.ndarray, n_draws: int, alpha: float = 0.05) -> Verdict:
    """Chi-square and ECDF tests; the verdict is the ECDF simultaneous-band test at level α."""
    ranks = np.asarray(ranks, dtype=int)
    if len(ranks) < MIN_RANKS:
        return Verdict(len(ranks), float("nan"), float("nan"), float("nan"), None)
    chi2, chi2_p = chi2_uniformity(ranks, n_draws)
    p = ecdf_p_value(ranks, n_draws)
    return Verdict(len(ranks), chi2, chi2_p, p, bool(p >= alpha))
