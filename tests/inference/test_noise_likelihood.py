"""The white-noise likelihood of the transmissibility: each area's residuals are N(0, σ_a) per part."""

import numpy as np
from scipy.stats import norm

from bayesfoot.inference import RunConfig
from bayesfoot.inference.hierarchical import model_inputs, posture_loglik
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.models import get_model

AREAS = get_model("fas8").outputs
#: options that leave the likelihood to the transmissibility alone: no toe factor, no apparent mass
PLAIN = {"toe_resonance": False, "am_discrepancy": False, "use_apparent_mass": False}
#: the white-noise likelihood (the gain discrepancy integrated out: test_likelihood.py)
WHITE = {"discrepancy": "none", **PLAIN}


def _obs(dataset_factory):
    ds, _ = dataset_factory(n_subjects=2, noise=0.02)
    return observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS)


def _fixed_prediction(obs, rng):
    t_pred = obs.t * (1 + 0.03 * (rng.normal(size=obs.t.shape) + 1j * rng.normal(size=obs.t.shape)))

    def batched(theta, mass, freqs):
        return t_pred, np.zeros((obs.t.shape[0], len(freqs)))

    return t_pred, batched


def test_loglik_is_the_normal_density_of_the_data(dataset_factory):
    """posture_loglik without a discrepancy = Σ N(re; 0, σ_a) + N(im; 0, σ_a) over the data's residuals."""
    obs = _obs(dataset_factory)
    cfg = RunConfig(**WHITE)
    inputs = model_inputs(obs, cfg, np.ones(16), np.arange(16))
    t_pred, batched = _fixed_prediction(obs, np.random.default_rng(1))
    sigma = np.array([0.01, 0.02, 0.03, 0.04, 0.05])
    ll_subject, total = posture_loglik(batched, None, inputs, cfg.model_options(), {"sigma_t": sigma})
    sd = np.broadcast_to(sigma, obs.t.shape)  # (S, F, A)
    r = obs.t - t_pred
    want = np.array([sum(norm.logpdf(part[s], scale=sd[s]).sum() for part in (r.real, r.imag))
                     for s in range(obs.t.shape[0])])
    np.testing.assert_allclose(np.asarray(ll_subject), want, rtol=1e-10)
    np.testing.assert_allclose(float(total), want.sum(), rtol=1e-10)
