"""SBC rank statistics and uniformity tests; a mis-specified sampler/prior shows as non-uniform."""

import numpy as np
import pytest

from bayesfoot.orchestration.sbc_config import SbcConfig
from bayesfoot.orchestration.sbc_simulate import run_replication
from bayesfoot.orchestration.sbc_stats import (
    chi2_uniformity,
    ecdf_band,
    ecdf_difference,
    ecdf_p_value,
    rank_histogram,
    rank_of_truth,
    thin,
    uniformity_verdict,
)

pytestmark = pytest.mark.timeout(120)
L = 49


def test_rank_of_truth_counts_draws_below():
    draws = np.array([[0.1, 5.0], [0.4, 6.0], [0.9, 7.0]])
    assert rank_of_truth(draws, np.array([0.5, 4.0])).tolist() == [2, 0]
    assert rank_of_truth(draws[:, 0], 1.0) == 3


def test_thin_keeps_evenly_spaced_draws():
    x = np.arange(200)
    assert thin(x, 50).tolist() == list(range(0, 200, 4))
    with pytest.raises(ValueError):
        thin(x, 201)


def test_histogram_expected_counts_use_exact_bin_widths():
    counts, expected, edges = rank_histogram(np.arange(L + 1), L, 7)
    assert counts.sum() == L + 1 and expected.sum() == pytest.approx(L + 1)
    assert np.allclose(counts, expected)  # one of each rank → exactly the expected count in every bin


def test_uniform_ranks_pass_and_nonuniform_ranks_fail():
    rng = np.random.default_rng(1)
    uniform = rng.integers(0, L + 1, 200)
    assert uniformity_verdict(uniform, L).uniform is True
    assert uniformity_verdict(uniform[:5], L).uniform is None  # too few ranks: no verdict
    assert chi2_uniformity(uniform, L)[1] > 0.05
    overdispersed_posterior = rng.binomial(L, 0.5, 200)  # truth always central: posterior too wide
    overconfident_posterior = np.where(rng.random(200) < 0.5, rng.integers(0, 5, 200), rng.integers(45, 50, 200))
    biased_posterior = np.minimum(L, rng.integers(0, L + 1, 200) + 15)  # truth above the draws too often
    for ranks in (overdispersed_posterior, overconfident_posterior, biased_posterior):
        v = uniformity_verdict(ranks, L)
        assert v.uniform is False and v.ecdf_p < 0.01 and v.chi2_p < 0.01


def test_ecdf_test_has_its_nominal_level():
    """Under uniformity the simultaneous test rejects about α of the time (Säilynoja et al. 2022)."""
    rng = np.random.default_rng(7)
    p = np.array([ecdf_p_value(rng.integers(0, L + 1, 40), L, n_sim=500, seed=s) for s in range(150)])
    assert 0.01 <= np.mean(p < 0.05) <= 0.12
    band = ecdf_band(40, L, alpha=0.05, n_sim=2000, seed=3)
    inside = [np.all((d >= band.lower - 1e-12) & (d <= band.upper + 1e-12))
              for d in (ecdf_difference(rng.integers(0, L + 1, 40), L)[1] for _ in range(300))]
    assert 0.90 <= np.mean(inside) <= 0.99
    assert 0 < band.gamma < 0.05  # simultaneous coverage needs a stricter pointwise level


def _toy_ranks(n: int, **kw) -> np.ndarray:
    cfg = SbcConfig(fit="toy", n_rank_draws=L, seed=11, **kw)
    return np.array([run_replication(cfg.to_json(), i)["ranks"]["mu"] for i in range(n)])


def test_correct_toy_sbc_is_uniform():
    assert uniformity_verdict(_toy_ranks(300), L).uniform is True


@pytest.mark.parametrize("kw", [{"toy_posterior_scale": 0.5}, {"toy_posterior_scale": 2.0},
                                {"toy_prior_scale": 0.2}])
def test_misspecified_sampler_or_prior_is_detected(kw):
    """Too narrow / too wide a 'sampler', or a fit prior narrower than the generator: SBC flags it."""
    v = uniformity_verdict(_toy_ranks(300, **kw), L)
    assert v.uniform is False and v.ecdf_p < 0.01
