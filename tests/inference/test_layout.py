"""The random-effect layout: every parameter varies, centring fixed by the design (bayesfoot.inference.layout)."""

import numpy as np
import pytest

from bayesfoot.errors import BayesfootError
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.layout import (
    HALFNORMAL_MEDIAN,
    NOMINAL_NOISE_SD,
    centring_by_design,
    design_body_mass_kg,
    design_subject_sd,
    pooled_mask,
    random_effect_layout,
)
from bayesfoot.inference.observations import fitted_area_mask, observations_from_dataset
from bayesfoot.models import get_model

FREQS = np.arange(10.0, 101.0, 2.0)


def test_layout_varies_every_parameter_but_the_pooled_ones():
    centring = np.array([1.0, 0.2, 0.9, 0.0])
    varying, c = random_effect_layout(centring, np.zeros(4, bool))
    assert varying.tolist() == [0, 1, 2, 3] and c.tolist() == centring.tolist()
    varying, c = random_effect_layout(centring, np.array([False, False, False, True]))
    assert varying.tolist() == [0, 1, 2] and c.tolist() == [1.0, 0.2, 0.9]


def test_partial_centring_keeps_the_subject_distribution():
    """θ = μ + τ^(1−c)(θ̃ − cμ) with θ̃ ~ N(cμ, τ^c) is N(μ, τ) for every c; c = τ₀²/(τ₀² + sd²)."""
    from bayesfoot.inference.hierarchical import tilde_from_theta

    rng = np.random.default_rng(1)
    mu, tau = 1.3, 0.2
    for c in (0.0, 0.35, 1.0):
        tilde = c * mu + tau**c * rng.standard_normal(200_000)
        theta = mu + tau ** (1 - c) * (tilde - c * mu)
        assert abs(theta.mean() - mu) < 0.003 and abs(theta.std() - tau) < 0.002
        np.testing.assert_allclose(np.asarray(tilde_from_theta(theta, mu, tau, c)), tilde, atol=1e-9)
    tau0 = HALFNORMAL_MEDIAN * 0.5
    np.testing.assert_allclose(centring_by_design(np.array([0.0, tau0, 1e6]), 0.5), [1.0, 0.5, 0.0], atol=1e-9)
    assert abs(HALFNORMAL_MEDIAN - np.median(np.abs(rng.standard_normal(400_000)))) < 0.005


def test_pool_names_must_be_model_parameters():
    names = get_model("fas8").param_names
    assert pooled_mask(names, ("k_c",)).tolist() == [n == "k_c" for n in names]
    with pytest.raises(BayesfootError, match="--pool: unknown parameter k_z"):
        pooled_mask(names, ("k_z",))
    with pytest.raises(BayesfootError, match="--pool names a parameter twice"):
        RunConfig(pooled=("k_c", "k_c"))


def test_design_sd_matches_a_finite_difference_information():
    """The design sd from jax.jacfwd equals the one from central differences of the response, computed here."""
    m = get_model("fas8")
    fn = m.response_function("backward")
    th0 = m.default_log_params("backward")
    mass = design_body_mass_kg()

    def out(theta):
        t, _ = fn(theta, mass, FREQS)
        x = np.asarray(t).ravel()
        return np.concatenate([x.real, x.imag])

    h = 1e-6
    jac = np.stack([(out(th0 + h * e) - out(th0 - h * e)) / (2 * h) for e in np.eye(m.n_params)], axis=1)
    info = jac.T @ jac / NOMINAL_NOISE_SD**2 + np.eye(m.n_params) / 0.5**2
    expected = np.sqrt(np.diag(np.linalg.inv(info)))
    got = design_subject_sd("fas8", "backward", FREQS, np.zeros(0), np.ones(5), 0.5)
    np.testing.assert_allclose(got, expected, rtol=1e-5)


def test_design_centres_what_one_subject_pins_down():
    """With the default band the heel pad is (nearly) centred; the four elements one subject's data barely see
    (design sd near the τ prior's scale) lean to non-centred."""
    m = get_model("fas8")
    tau_scale = RunConfig().tau_scale
    sd = design_subject_sd("fas8", "backward", FREQS, np.arange(0.5, 20.01, 0.5), np.ones(5), tau_scale)
    c = centring_by_design(sd, tau_scale)
    assert c[m.param_index("k_heel_pad")] > 0.95
    weakest = {m.param_names[j] for j in np.argsort(c)[:4]}
    assert weakest == {"k_c", "k_d", "k_g", "c_f"}, weakest
    assert np.all(np.sort(c)[:4] < 0.7) and np.all(np.sort(c)[4:] > 0.8) and c.min() > 0.2


def test_two_cohorts_on_one_design_get_one_layout(dataset_factory):
    """The layout depends on the design (frequencies, areas, apparent mass), not on the cohort's values."""
    from bayesfoot.inference.run import design_layout_sd

    m = get_model("fas8")
    cfg = RunConfig()
    layouts = []
    for seed, noise in ((0, 0.01), (7, 0.05)):
        ds, truth = dataset_factory(n_subjects=3, noise=noise, seed=seed)
        obs = observations_from_dataset(ds, "backward", cfg.band_hz, m.outputs, stride=cfg.frequency_stride)
        sd = design_layout_sd(obs, cfg, fitted_area_mask(obs.areas, ()), use_am=True)
        layouts.append(random_effect_layout(centring_by_design(sd, cfg.tau_scale),
                                            pooled_mask(m.param_names, cfg.pooled)))
    assert not np.allclose(*[dataset_factory(n_subjects=3, seed=s)[1] for s in (0, 7)])
    np.testing.assert_array_equal(layouts[0][0], np.arange(m.n_params))
    for a, b in zip(*layouts):
        np.testing.assert_array_equal(a, b)
