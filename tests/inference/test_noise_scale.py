"""The relative transmissibility noise scale (``noise_scale="relative"``): each datum's sd is σ_a·|T_obs|."""

import numpy as np
import pytest
from scipy.stats import norm

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig
from bayesfoot.inference.hierarchical import model_inputs, posture_loglik, transmissibility_noise_scale
from bayesfoot.inference.lsq import fit_lsq, thesis_epsilon
from bayesfoot.inference.observations import RELATIVE_SCALE_FLOOR, observations_from_dataset, relative_noise_scale
from bayesfoot.models import get_model

AREAS = get_model("fas8").outputs
#: options that leave the likelihood to the transmissibility alone: no toe factor, no apparent mass
PLAIN = {"toe_resonance": False, "am_discrepancy": False, "use_apparent_mass": False}
#: the white-noise likelihood (the gain discrepancy integrated out is tested in test_gain_discrepancy-style tests)
WHITE = {"discrepancy": "none", **PLAIN}


def _obs(dataset_factory):
    ds, _ = dataset_factory(n_subjects=2, noise=0.02)
    return observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS)


def _fixed_prediction(obs, rng):
    t_pred = obs.t * (1 + 0.03 * (rng.normal(size=obs.t.shape) + 1j * rng.normal(size=obs.t.shape)))

    def batched(theta, mass, freqs):
        return t_pred, np.zeros((obs.t.shape[0], len(freqs)))

    return t_pred, batched


def test_relative_scale_is_the_gain_with_a_floor():
    t = np.array([[1.0 + 1.0j, 0.5], [1e-6, 2.0j], [0.3, 1.0]])  # (F, A)
    got = relative_noise_scale(t)
    floor0 = RELATIVE_SCALE_FLOOR * np.median(np.abs(t[:, 0]))
    np.testing.assert_allclose(got[:, 0], [np.sqrt(2), floor0, 0.3])
    np.testing.assert_allclose(got[:, 1], [0.5, 2.0, 1.0])


def test_noise_scale_absolute_is_one(dataset_factory):
    obs = _obs(dataset_factory)
    np.testing.assert_array_equal(transmissibility_noise_scale(obs, RunConfig(**WHITE)), np.ones(obs.t.shape))


@pytest.mark.parametrize("scale", ["absolute", "relative"])
def test_loglik_is_the_normal_density_of_the_data(dataset_factory, scale):
    """posture_loglik = Σ N(re; 0, σ_a·s) + N(im; 0, σ_a·s), s = |T_obs| (relative) or 1: a density of T_obs."""
    obs = _obs(dataset_factory)
    cfg = RunConfig(noise_scale=scale, **WHITE)
    inputs = model_inputs(obs, cfg, np.ones(16), np.arange(16))
    t_pred, batched = _fixed_prediction(obs, np.random.default_rng(1))
    sigma = np.array([0.01, 0.02, 0.03, 0.04, 0.05])
    ll_subject, total = posture_loglik(batched, None, inputs, cfg, {"sigma_t": sigma})
    sd = sigma * (np.abs(obs.t) if scale == "relative" else np.ones(obs.t.shape))  # (S, F, A)
    r = obs.t - t_pred
    want = np.array([sum(norm.logpdf(part[s], scale=sd[s]).sum() for part in (r.real, r.imag))
                     for s in range(obs.t.shape[0])])
    np.testing.assert_allclose(np.asarray(ll_subject), want, rtol=1e-10)
    np.testing.assert_allclose(float(total), want.sum(), rtol=1e-10)


def test_relative_gain_discrepancy_matches_dense_covariance(dataset_factory):
    """With --discrepancy gain the residual is CN(0, 2σ²·diag|T_obs|² + U Γ Uᴴ), U = [T, x⊙T]."""
    obs = _obs(dataset_factory)
    cfg = RunConfig(noise_scale="relative", discrepancy="gain", **PLAIN)
    inputs = model_inputs(obs, cfg, np.ones(16), np.arange(16))
    t_pred, batched = _fixed_prediction(obs, np.random.default_rng(2))
    n_a = len(AREAS)
    noise = {"sigma_t": np.full(n_a, 0.02), "gain_sd": np.full(n_a, 0.05), "gain_slope_sd": np.full(n_a, 0.03)}
    ll_subject, _ = posture_loglik(batched, None, inputs, cfg, noise)
    x = np.asarray(inputs.x_band)
    want = np.zeros(obs.t.shape[0])
    for s in range(obs.t.shape[0]):
        for a in range(n_a):
            u = np.stack([t_pred[s, :, a], x * t_pred[s, :, a]], axis=1)
            cov = (2 * 0.02**2 * np.diag(np.abs(obs.t[s, :, a]) ** 2)
                   + u @ np.diag([0.05**2, 0.03**2]) @ u.conj().T)
            r = obs.t[s, :, a] - t_pred[s, :, a]
            _, logdet = np.linalg.slogdet(cov)
            want[s] += -len(r) * np.log(np.pi) - logdet - np.real(np.conj(r) @ np.linalg.solve(cov, r))
    np.testing.assert_allclose(np.asarray(ll_subject), want, rtol=1e-9)


def test_lsq_start_measures_relative_residuals(dataset_factory):
    """With relative_noise the start's ε in noise units is the r.m.s. of (model − data)/|data| at its fit."""
    obs = _obs(dataset_factory)
    res = fit_lsq(obs, "fas8", "backward", bound_factor=3.0, use_apparent_mass=False, noise_passes=1,
                  relative_noise=True)
    fn = get_model("fas8").response_function("backward")
    for s, fit in enumerate(res.subjects):
        t, _ = fn(fit.theta, float(obs.body_mass[s]), obs.freqs)
        gain = relative_noise_scale(obs.t[s])
        np.testing.assert_allclose(fit.epsilon_noise, thesis_epsilon(np.asarray(t) / gain, obs.t[s] / gain),
                                   rtol=1e-8)
        np.testing.assert_allclose(fit.epsilon, thesis_epsilon(np.asarray(t), obs.t[s]), rtol=1e-8)
    plain = fit_lsq(obs, "fas8", "backward", bound_factor=3.0, use_apparent_mass=False, noise_passes=1)
    for fit in plain.subjects:
        np.testing.assert_array_equal(fit.epsilon_noise, fit.epsilon)


def test_unknown_noise_scale_one_line():
    with pytest.raises(BayesfootError, match="noise scale must be one of relative, absolute, got 'bogus'"):
        RunConfig(noise_scale="bogus")
