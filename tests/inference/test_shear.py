"""``--shear``: subject sites sampled in coordinates sheared along the pooled parameters."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpyro.infer.util import log_density

from bayesfoot.inference import RunConfig, calibrate
from bayesfoot.inference.hierarchical import make_numpyro_model, model_inputs, subject_site
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.inference.priors import population_prior
from bayesfoot.inference.shear import apply_shear, flat_potential, shear_slopes, sheared_init, sheared_inputs
from bayesfoot.models import get_model

FAS8 = get_model("fas8")
VARYING = np.array([0, 1, 4, 5, 8, 9, 12])  # the other nine are pooled
CENTRED = np.array([1, 1, 1, 0, 1, 0, 1], dtype=float)  # both centrings, to test the shear with each


def _models(ds, cfg=RunConfig()):
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), FAS8.outputs)
    prior = population_prior("fas8", "backward", cfg.prior_n, cfg.tau_scale)
    inputs = model_inputs(obs, cfg, CENTRED, VARYING)

    def build(shear=None):
        inp = inputs if shear is None else sheared_inputs(inputs, shear)
        return make_numpyro_model(FAS8.response_function("backward"), prior, inp, cfg)

    return obs, build


def _start(n_sub, rng):
    mu = FAS8.default_log_params("backward") + 0.1 * rng.normal(size=16)
    init = {"mu": mu, "tau_re": np.full(len(VARYING), 0.2), "sigma_t": np.full(5, 0.05), "sigma_am": 0.05}
    for s in range(n_sub):
        init[subject_site(s)] = np.where(CENTRED > 0, mu[VARYING], 0.0) + 0.1 * rng.normal(size=len(VARYING))
    return init


def test_sheared_model_is_the_same_density(dataset_factory):
    """log p_sheared(u, φ, …) = log p_plain(θ̃ = u + B(φ − φ₀), φ, …) and θ is the same, for arbitrary slopes."""
    ds, _ = dataset_factory(n_subjects=3, noise=0.02)
    obs, build = _models(ds)
    rng = np.random.default_rng(4)
    plain_values = _start(3, rng)
    n_pooled = 16 - len(VARYING)
    shear = type("S", (), {})()  # any slopes and reference: the identity must hold for all of them
    shear.slopes = rng.normal(size=(3, len(VARYING), n_pooled))
    shear.reference = plain_values["mu"][np.setdiff1d(np.arange(16), VARYING)] + rng.normal(size=n_pooled)
    shear.pooled = np.setdiff1d(np.arange(16), VARYING)
    sheared_values = sheared_init(plain_values, shear, 3)
    assert not np.allclose(sheared_values[subject_site(0)], plain_values[subject_site(0)])
    lp_plain, tr_plain = log_density(build(), (), {}, plain_values)
    lp_shear, tr_shear = log_density(build(shear), (), {}, sheared_values)
    np.testing.assert_allclose(float(lp_shear), float(lp_plain), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(tr_shear["theta"]["value"]), np.asarray(tr_plain["theta"]["value"]),
                               rtol=1e-12)


def test_slopes_are_the_conditional_slopes_at_the_mode(dataset_factory):
    """Blockwise finite-difference slopes = −H_ss⁻¹H_sφ from the full autodiff Hessian at the mode given τ."""
    ds, _ = dataset_factory(n_subjects=3, noise=0.02)
    _, build = _models(ds)
    init = _start(3, np.random.default_rng(1))
    model = build()
    shear = shear_slopes(model, init, VARYING, 16, 3)
    potential, _, index = flat_potential(model, init)
    grad = np.asarray(jax.grad(potential)(jnp.asarray(shear.mode)))
    free = np.setdiff1d(np.arange(grad.size), index["tau_re"])
    assert np.abs(grad[free]).max() < 1e-3 * np.abs(np.asarray(jax.grad(potential)(jnp.asarray(
        np.asarray(flat_potential(model, init)[1]))))[free]).max()  # the optimiser reached the mode
    hess = np.asarray(jax.hessian(potential)(jnp.asarray(shear.mode)))
    phi = index["mu"][shear.pooled]
    for s in range(3):
        site = index[subject_site(s)]
        want = -np.linalg.solve(hess[np.ix_(site, site)], hess[np.ix_(site, phi)])
        np.testing.assert_allclose(shear.slopes[s], want, atol=1e-5 * max(1.0, np.abs(want).max()))
        for other in range(3):  # subjects are conditionally independent: the block method's premise
            if other != s:
                assert np.abs(hess[np.ix_(site, index[subject_site(other)])]).max() == 0.0
    np.testing.assert_allclose(shear.reference, shear.mode[phi])
    assert np.abs(shear.slopes).max() > 1e-4  # the pooled parameters do pull the subjects' ones


def test_nothing_to_shear_without_pooled_parameters():
    messages = []
    model, init = apply_shear("model", None, {"mu": 0}, np.arange(16), 16, 3, messages.append)
    assert (model, init) == ("model", {"mu": 0}) and "nothing to shear" in messages[0]


@pytest.mark.parametrize("postures", [["backward"], ["neutral", "backward"]])
def test_sheared_run_end_to_end(dataset_factory, postures):
    ds, _ = dataset_factory(n_subjects=3, noise=0.02, postures=postures)
    posture = postures[0] if len(postures) == 1 else "all"
    cfg = RunConfig(posture=posture, shear=True, chains=1, warmup=10, draws=10, predictive_draws=4, max_tree_depth=4)
    log = []
    idata = calibrate(ds, cfg, progress=False, log=log.append)
    assert any(m.startswith("shear: done") for m in log)
    assert idata.posterior["theta"].shape[-2:] == (3, 16)
    assert RunConfig.from_json(idata.posterior.attrs["run_config"]).shear
    assert np.isfinite(idata.posterior["mu"].values).all()
