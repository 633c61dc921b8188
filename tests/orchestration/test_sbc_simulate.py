"""SBC generator: prior draws and SYNTHETIC datasets in the measurement schema with the likelihood's noise."""

import numpy as np
import pytest

from bayesfoot.data.schema import is_synthetic, transmissibility
from bayesfoot.inference.priors import population_prior
from bayesfoot.models import get_model
from bayesfoot.orchestration.sbc_config import SbcConfig
from bayesfoot.orchestration.sbc_simulate import (
    draw_population,
    draw_subjects,
    frequency_grid,
    replication_rng,
    run_replication,
    simulate_dataset,
)

pytestmark = pytest.mark.timeout(600)  # stall guard, with room for a loaded machine


def test_prior_draws_follow_the_fitted_prior():
    prior = population_prior("fas8", "backward", 2.0, 0.2)
    draws = [draw_population(prior, 5, 0.05, replication_rng(0, i)) for i in range(2000)]
    mu = np.array([d["mu"] for d in draws])
    tau = np.array([d["tau"] for d in draws])
    assert np.allclose(mu.mean(0), prior.loc, atol=4 * prior.scale / np.sqrt(2000))
    assert np.allclose(mu.std(0), prior.scale, rtol=0.1)
    assert np.all(tau >= 0) and np.allclose(tau.mean(0), 0.2 * np.sqrt(2 / np.pi), rtol=0.1)


def test_simulated_dataset_is_schema_valid_synthetic_with_the_likelihood_noise():
    prior = population_prior("fas8", "backward", 2.0, 0.2)
    rng = replication_rng(3, 0)
    truth = draw_population(prior, 5, 0.05, rng)
    truth["sigma_t"] = np.array([0.01, 0.02, 0.03, 0.04, 0.05])
    theta, mass = draw_subjects(truth, 4, (75.0, 10.0), rng)
    freqs, fam = frequency_grid((10.0, 100.0, 2.0)), frequency_grid((2.0, 20.0, 2.0))
    ds = simulate_dataset("fas8", "backward", theta, mass, truth, freqs, fam, rng, "SYNTHETIC test")
    assert is_synthetic(ds) and ds.attrs["synthetic"] == 1 and "SYNTHETIC" in ds.attrs["title"]
    fn = get_model("fas8").response_function("backward")
    clean = np.stack([np.asarray(fn(theta[s], mass[s], freqs)[0]) for s in range(4)])  # (S, F, A)
    resid = transmissibility(ds).sel(posture="backward").transpose("subject", "frequency", "location").values - clean
    sd = np.sqrt(0.5 * np.mean(np.abs(resid) ** 2, axis=(0, 1)))  # per area, real and imaginary parts pooled
    assert np.allclose(sd, truth["sigma_t"], rtol=0.15)


@pytest.mark.slow
def test_one_model_replication_runs_the_sample_code_path():
    """A tiny real replication (minutes under load; run with -m slow)."""
    cfg = SbcConfig(n_subjects=2, warmup=20, draws=20, n_rank_draws=10, freq_hz=(10.0, 100.0, 30.0),
                    freq_am_hz=(5.0, 20.0, 5.0))
    res = run_replication(cfg.to_json(), 0)
    assert res["status"] == "ok", res.get("error")
    ranks = res["ranks"]
    assert all(0 <= r <= 10 for r in ranks.values() if r is not None)
    assert len([k for k in ranks if k.startswith("mu[")]) == 16


def test_mass_matrix_is_part_of_the_configuration():
    """The fit's mass matrix follows SbcConfig, and changes its hash (no resuming across samplers)."""
    assert SbcConfig().run_config(0).dense_mass is False
    assert SbcConfig(dense_mass=True).run_config(0).dense_mass is True
    assert SbcConfig(dense_mass=True).sha256() != SbcConfig().sha256()
