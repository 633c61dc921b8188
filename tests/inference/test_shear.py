"""``--shear``: subject sites sampled in coordinates sheared along the pooled parameters."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from numpyro.infer.util import log_density
from shared_runs import sample_config

from bayesfoot.inference import RunConfig
from bayesfoot.inference import run as run_module
from bayesfoot.inference.coordinates import shear_shift
from bayesfoot.inference.hierarchical import (
    make_joint_model,
    make_numpyro_model,
    model_inputs,
    subject_site,
    toe_subject_site,
)
from bayesfoot.inference.joint import prepare_joint_sampler
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.inference.potential import flat_potential
from bayesfoot.inference.priors import population_prior
from bayesfoot.inference.run import prepare_sampler
from bayesfoot.inference.sampling import latent_sites
from bayesfoot.inference.shear import (
    UNIT_VARIANCE,
    Shear,
    apply_shear,
    posture_deviation_slopes,
    posture_directions,
    scaled_inverse_mass,
    shear_slopes,
    sheared_init,
    sheared_inputs,
    with_toe_start,
)
from bayesfoot.models import get_model

FAS8 = get_model("fas8")
VARYING = np.array([0, 1, 4, 5, 8, 9, 12])  # the other nine are pooled
CENTRED = np.array([1, 1, 1, 0, 1, 0, 1], dtype=float)  # both centrings, to test the shear with each
#: the parameters a prepared sampler pools (``--pool``), which its shear follows
POOLED = ("k_c", "k_d", "k_g", "c_f")


def _models(ds, cfg: RunConfig | None = None, centred: np.ndarray = CENTRED, varying: np.ndarray = VARYING):
    """(observations, build(shear=None) -> model) for a layout of subject effects (default: VARYING, CENTRED)."""
    cfg = cfg or RunConfig(discrepancy="none")  # _start has only these sites
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), FAS8.outputs)
    prior = population_prior("fas8", "backward", cfg.prior_n, cfg.tau_scale)
    inputs = model_inputs(obs, cfg, centred, varying)

    def build(shear=None):
        inp = inputs if shear is None else sheared_inputs(inputs, shear)
        return make_numpyro_model(FAS8.response_function("backward"), prior, inp, cfg.model_options())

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
    _, build = _models(ds)
    rng = np.random.default_rng(4)
    plain_values = _start(3, rng)
    pooled = np.setdiff1d(np.arange(16), VARYING)
    # any slopes and reference, not the mode's: the identity must hold for all of them
    shear = Shear(slopes=rng.normal(size=(3, len(VARYING), len(pooled))),
                  reference=plain_values["mu"][pooled] + rng.normal(size=len(pooled)), pooled=pooled,
                  mode=np.zeros(0), log_density_gain=0.0, iterations=0, converged=True, seconds=0.0)
    sheared_values = sheared_init(plain_values, shear, 3)
    assert not np.allclose(sheared_values[subject_site(0)], plain_values[subject_site(0)])

    def density_and_theta(model, values):  # jitted: an eager trace evaluates the likelihood op by op
        lp, trace = log_density(model, (), {}, values)
        return lp, trace["theta"]["value"]

    lp_plain, theta_plain = jax.jit(lambda: density_and_theta(build(), plain_values))()
    lp_shear, theta_shear = jax.jit(lambda: density_and_theta(build(shear), sheared_values))()
    np.testing.assert_allclose(float(lp_shear), float(lp_plain), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(theta_shear), np.asarray(theta_plain), rtol=1e-12)


def test_shift_follows_a_ridge_of_elements_that_add():
    """h(φ₀) = 0 with slope B there, and along e^θ + a·e^φ = C it tracks θ(φ) far better than B (φ − φ₀).

    The ridge is the one two elements acting on the same motion make (stiffnesses add in natural units):
    a subject's forefoot pad k_f against a pooled toes pad k_g, with the numbers of the cohort-2021 run
    (log k_f ≈ 11.3, log k_g ≈ 6, a ≈ 1.2; BENCHMARKS.md §2).
    """
    log_c, a, phi0 = np.log(np.exp(11.3) + 1.2 * np.exp(6.0)), 1.2, 6.0

    def theta(phi):
        return np.log(np.exp(log_c) - a * np.exp(phi))

    slope = -a * np.exp(phi0) / np.exp(theta(phi0))  # dθ/dφ at φ₀
    slopes, ref = np.array([[[slope]]]), np.array([phi0])
    shift = jax.jit(lambda phi: shear_shift(slopes, jnp.array([phi]), ref)[0, 0])
    assert float(shift(phi0)) == 0.0
    np.testing.assert_allclose(float(jax.grad(shift)(phi0)), slope, rtol=1e-12)
    for dphi in (-2.0, -1.0, 1.0, 1.5):
        exact = theta(phi0 + dphi) - theta(phi0)
        assert abs(float(shift(phi0 + dphi)) - exact) < 0.05 * abs(exact - slope * dphi)


@pytest.mark.integration
def test_slopes_are_the_conditional_slopes_at_the_mode(dataset_factory):
    """Blockwise finite-difference slopes = −H_ss⁻¹H_sφ from the full autodiff Hessian at the mode given τ."""
    ds, _ = dataset_factory(n_subjects=2, noise=0.02)
    _, build = _models(ds, RunConfig(use_apparent_mass=False, discrepancy="none"))  # a small graph
    init = _start(2, np.random.default_rng(1))
    del init["sigma_am"]
    model = build()
    shear = shear_slopes(model, init, VARYING, 16, 2)
    potential, x0, index = flat_potential(model, init)
    grad = jax.jit(jax.grad(potential))
    free = np.setdiff1d(np.arange(x0.size), index["tau_re"])
    at_mode, at_start = (np.abs(np.asarray(grad(jnp.asarray(x)))[free]).max() for x in (shear.mode, x0))
    assert shear.converged and at_mode < 1e-3 * at_start  # the optimiser reached the mode (given τ)
    hess = np.asarray(jax.jit(jax.hessian(potential))(jnp.asarray(shear.mode)))
    phi = index["mu"][shear.pooled]
    for s in range(2):
        site = index[subject_site(s)]
        want = -np.linalg.solve(hess[np.ix_(site, site)], hess[np.ix_(site, phi)])
        np.testing.assert_allclose(shear.slopes[s], want, atol=1e-5 * max(1.0, np.abs(want).max()))
        for other in range(2):  # subjects are conditionally independent: the block method's premise
            if other != s:
                assert np.abs(hess[np.ix_(site, index[subject_site(other)])]).max() == 0.0
    np.testing.assert_allclose(shear.reference, shear.mode[phi])
    assert np.abs(shear.slopes).max() > 1e-4  # the pooled parameters do pull the subjects' ones


def test_an_unfinished_optimisation_is_reported(monkeypatch):
    from bayesfoot.inference import shear as shear_module

    stopped = Shear(np.zeros((3, 2, 1)), np.zeros(1), np.array([2]), np.zeros(4), 1.0, 2000, False, 1.0)
    monkeypatch.setattr(shear_module, "shear_slopes", lambda *a, **k: stopped)
    messages = []
    init = {"mu": np.zeros(3)} | {subject_site(s): np.zeros(2) for s in range(3)}
    model, start, shear = apply_shear("model", lambda sh: ("sheared", sh), init, np.array([0, 1]), 3, 3,
                                      messages.append)
    assert model == ("sheared", stopped) and shear is stopped and any("iteration limit" in m for m in messages)
    np.testing.assert_array_equal(start[subject_site(0)], np.zeros(2))


def test_nothing_to_shear_without_pooled_parameters():
    messages = []
    model, init, shear = apply_shear("model", None, {"mu": 0}, np.arange(16), 16, 3, messages.append)
    assert (model, init, shear) == ("model", {"mu": 0}, None) and "nothing to shear" in messages[0]


@pytest.mark.integration
@pytest.mark.parametrize(("postures", "deviation"), [(["backward"], False), (["neutral", "backward"], False),
                                                     (["neutral", "backward"], True)])
def test_prepared_sampler_starts_at_the_same_point(dataset_factory, postures, deviation, monkeypatch):
    """``shear=True`` wires the slopes in (single-posture, joint, joint with posture deviations): same log
    density at the transformed start, up to the constant log-Jacobian of the posture-deviation sites' units."""
    from bayesfoot.inference import joint as joint_module

    ds, _ = dataset_factory(n_subjects=3, noise=0.02, postures=postures)
    posture = postures[0] if len(postures) == 1 else "all"

    shears = []  # what the joint sampler's apply_shear returned, for the sites' units

    def recording_apply_shear(*args, **kwargs):
        shears.append(apply_shear(*args, **kwargs))
        return shears[-1]

    monkeypatch.setattr(joint_module, "apply_shear", recording_apply_shear)

    def prepare(shear):
        log = []
        if posture == "all":
            setup = prepare_joint_sampler(ds, RunConfig(posture=posture, shear=shear, posture_deviation=deviation,
                                                        pooled=POOLED), log=log.append)[0]
        else:
            setup = prepare_sampler(ds, RunConfig(posture=posture, shear=shear, pooled=POOLED), log=log.append)
        lp = jax.jit(lambda: log_density(setup.model_fn, (), {}, setup.init)[0])()
        return setup, float(lp), log

    plain, lp_plain, _ = prepare(False)
    sheared, lp_shear, log = prepare(True)
    assert any(m.startswith("shear: done") for m in log)
    assert not np.allclose(sheared.init[subject_site(0)], plain.init[subject_site(0)])
    units = shears[-1][2].scale if shears else None
    assert (units is not None) == deviation
    np.testing.assert_allclose(lp_shear, lp_plain + (0.0 if units is None else np.log(units).sum()), rtol=1e-10)


def test_cli_option():
    def shear(*flags, toml=""):
        return sample_config(*flags, toml=toml).shear

    on, off = "[sampler]\nshear = true", "[sampler]\nshear = false"
    assert not shear() and shear(toml=on) and not RunConfig().shear  # nothing pooled by default: nothing to follow
    assert shear("--pool", "k_c") and RunConfig(pooled=("k_c",)).shear and not shear("--pool", "k_c", toml=off)


@pytest.mark.integration
@pytest.mark.parametrize("postures", [["backward"], ["neutral", "backward"]])
def test_prepared_sampler_with_pooled_parameters_shears_along_them(dataset_factory, postures):
    """``--pool k_c c_f`` (single-posture and joint): the shear is on and keeps the log density at the transformed
    start."""
    ds, _ = dataset_factory(n_subjects=3, noise=0.02, postures=postures)

    def prepare(shear):
        log = []
        if len(postures) > 1:
            cfg = RunConfig(posture="all", shear=shear, pooled=("k_c", "c_f"), posture_deviation=False)
            setup = prepare_joint_sampler(ds, cfg, log=log.append)[0]
        else:
            cfg = RunConfig(posture="backward", shear=shear, pooled=("k_c", "c_f"))
            setup = prepare_sampler(ds, cfg, log=log.append)
        return setup, float(jax.jit(lambda: log_density(setup.model_fn, (), {}, setup.init)[0])()), log

    plain, lp_plain, _ = prepare(False)
    sheared, lp_shear, log = prepare(True)
    assert any("the pooled parameters" in m for m in log) and any(m.startswith("shear: done") for m in log)
    assert not np.allclose(sheared.init[subject_site(0)], plain.init[subject_site(0)])
    np.testing.assert_allclose(lp_shear, lp_plain, rtol=1e-10)
    assert all(subject_site(s) in latent_sites(sheared.model_fn) for s in range(3))


def _posture_deviation_setup(ds, **options):
    """(setup, observations) of the plain posture-deviation layout on ``ds`` (neutral and backward)."""
    cfg = RunConfig(posture="all", posture_deviation=True, shear=False, pooled=POOLED, **options)
    setup, _, obs = prepare_joint_sampler(ds, cfg, log=lambda m: None)
    return setup, obs


@pytest.mark.integration
def test_posture_directions_move_one_posture_value(dataset_factory):
    """Each direction moves one posture's pooled μ_p = μ + δ_p by one and no other posture's, nor anything else."""
    ds, _ = dataset_factory(n_subjects=2, noise=0.02, postures=["neutral", "forward", "backward"])
    setup, _ = _posture_deviation_setup(ds, use_apparent_mass=False, toe_resonance=False)
    _, x0, index = flat_potential(setup.model_fn, setup.init)
    pooled = np.setdiff1d(np.arange(16), setup.varying)
    moves = posture_directions(index, pooled, x0.size)
    assert moves.shape == (3 * len(pooled), x0.size)
    for row, move in enumerate(moves):
        mu, delta = move[index["mu"]], move[index["delta"]]
        mu_posture = mu + np.vstack([np.zeros(16), delta])
        want = np.zeros((3, 16))
        want[row // len(pooled), pooled[row % len(pooled)]] = 1.0
        np.testing.assert_array_equal(mu_posture, want)
        assert np.count_nonzero(move) == np.count_nonzero(move[np.r_[index["mu"], index["delta"].ravel()]])


@pytest.mark.integration
def test_posture_sheared_model_is_the_same_density(dataset_factory):
    """Posture deviations: log p_sheared(u, …) = log p_plain(θ = d·u + h(μ_p), …) + Σ log d, and θ and the toe
    values are the same, for arbitrary slopes, reference and units d (the toe site's too)."""
    ds, _ = dataset_factory(n_subjects=3, noise=0.02, postures=["neutral", "backward"])
    setup, obs = _posture_deviation_setup(ds, toe_resonance=True)
    n_var, pooled = len(setup.varying), np.setdiff1d(np.arange(16), setup.varying)
    n_toe = np.size(setup.init[toe_subject_site(0)])
    rng = np.random.default_rng(7)
    shear = Shear(slopes=0.3 * rng.normal(size=(3, 2 * n_var, 2 * len(pooled))),
                  reference=0.2 * rng.normal(size=2 * len(pooled)) + np.tile(setup.init["mu"][pooled], 2),
                  pooled=pooled, mode=np.zeros(0), log_density_gain=0.0, iterations=0, converged=True, seconds=0.0,
                  scale=np.exp(rng.uniform(-8, 0, size=(3, 2 * n_var + n_toe))))
    sheared_values = sheared_init(setup.init, shear, 3, setup.varying, posture_deviation=True)
    for site in (subject_site(0), toe_subject_site(0)):
        assert not np.allclose(sheared_values[site], setup.init[site])
    cfg = RunConfig(posture="all", posture_deviation=True, shear=True, toe_resonance=True, pooled=POOLED)
    m = get_model("fas8")
    inputs = [sheared_inputs(model_inputs(o, cfg, np.ones(n_var), setup.varying), shear) for o in obs]
    sheared_model = make_joint_model([m.response_function(p) for p in ("neutral", "backward")], setup.prior,
                                     inputs, cfg.model_options(), cfg.posture_effect_scale)

    def density_and_values(model, values):
        lp, trace = log_density(model, (), {}, values)
        return lp, trace["theta"]["value"], trace["toe_fr_subject_hz"]["value"]

    lp_plain, *plain = jax.jit(lambda: density_and_values(setup.model_fn, setup.init))()
    lp_shear, *sheared = jax.jit(lambda: density_and_values(sheared_model, sheared_values))()
    np.testing.assert_allclose(float(lp_shear), float(lp_plain) + np.log(shear.scale).sum(), rtol=1e-12)
    for a, b in zip(sheared, plain):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10)


def test_scaled_inverse_mass_is_the_covariance_in_the_sites_units():
    """Subject s's values block is divided by d_s d_sᵀ, and its toe logs start at their variance at the mode in
    these units, UNIT_VARIANCE; other blocks and no-unit shears keep theirs."""
    rng = np.random.default_rng(3)
    units = np.exp(rng.normal(size=(2, 4)))  # 2 values (the slopes' rows), then 2 toe logs
    blocks = {(subject_site(s), toe_subject_site(s)): np.cov(rng.normal(size=(4, 20))) for s in range(2)}
    inv_mass = blocks | {("mu",): np.ones(4)}
    shear = Shear(np.zeros((2, 2, 1)), np.zeros(1), np.array([0]), np.zeros(0), 0.0, 0, True, 0.0, scale=units)
    out = scaled_inverse_mass(inv_mass, shear, 2)
    for s, key in enumerate(blocks):
        values = np.diag(1 / units[s, :2]) @ blocks[key][:2, :2] @ np.diag(1 / units[s, :2])
        np.testing.assert_allclose(out[key], scipy.linalg.block_diag(values, UNIT_VARIANCE * np.eye(2)))
    np.testing.assert_array_equal(out[("mu",)], np.ones(4))
    assert scaled_inverse_mass(inv_mass, shear._replace(scale=None), 2) is inv_mass


def test_with_toe_start_sets_the_toe_logs_only():
    """Each subject's toe logs (its block's last coordinates) start at the given variances, uncorrelated with
    the values, which keep theirs; a subject without finite variances, other blocks, and no variances keep theirs."""
    rng = np.random.default_rng(4)
    blocks = {(subject_site(s), toe_subject_site(s)): np.cov(rng.normal(size=(5, 30))) for s in range(2)}
    inv_mass = blocks | {("mu",): np.ones(4)}
    var = np.array([[2e-8, 3e-7], [np.nan, 1e-6]])
    out = with_toe_start(inv_mass, var)
    key0, key1 = blocks
    np.testing.assert_array_equal(out[key0], scipy.linalg.block_diag(blocks[key0][:3, :3], np.diag(var[0])))
    np.testing.assert_array_equal(out[key1], blocks[key1])
    np.testing.assert_array_equal(out[("mu",)], np.ones(4))
    assert with_toe_start(inv_mass, None) is inv_mass and with_toe_start(None, var) is None


@pytest.mark.integration
def test_one_posture_toe_variance_is_the_modes(dataset_factory, monkeypatch):
    """One posture with each subject's toe factor: the slopes are still the values' own (toe logs held), the toe
    logs' variance is diag(H_bb⁻¹) over the subject's values and toe logs from the full autodiff Hessian at the
    mode, and the prepared sampler's dense start puts it on the toe logs' diagonal."""
    ds, _ = dataset_factory(n_subjects=2, noise=0.02)
    seen = {}

    def capture(model_fn, rebuild, init, varying, *args, **kwargs):
        out = apply_shear(model_fn, rebuild, init, varying, *args, **kwargs)
        seen.update(model=model_fn, init=init, varying=varying, shear=out[2])
        return out

    monkeypatch.setattr(run_module, "apply_shear", capture)
    cfg = RunConfig(use_apparent_mass=False, toe_resonance=True, shear=True, dense_mass=True, pooled=POOLED)
    setup = prepare_sampler(ds, cfg, log=lambda m: None)
    shear, pooled = seen["shear"], np.setdiff1d(np.arange(16), seen["varying"])
    assert len(pooled) and toe_subject_site(0) in seen["init"]
    potential, _, index = flat_potential(seen["model"], seen["init"])
    hess = np.asarray(jax.jit(jax.hessian(potential))(jnp.asarray(shear.mode)))
    phi, n_toe = index["mu"][pooled], shear.toe_variance.shape[1]
    for s in range(2):
        values, toes = index[subject_site(s)], np.ravel(index[toe_subject_site(s)])
        want = -np.linalg.solve(hess[np.ix_(values, values)], hess[np.ix_(values, phi)])
        np.testing.assert_allclose(shear.slopes[s], want, atol=1e-5 * max(1.0, np.abs(want).max()))
        block = np.r_[values, toes]
        cov = np.linalg.inv(hess[np.ix_(block, block)])
        np.testing.assert_allclose(shear.toe_variance[s], np.diag(cov)[len(values):], rtol=1e-4)
        start = setup.inverse_mass[(subject_site(s), toe_subject_site(s))]
        np.testing.assert_allclose(np.diag(start)[-n_toe:], shear.toe_variance[s], rtol=1e-12)
        assert np.all(start[:-n_toe, -n_toe:] == 0.0)


@pytest.mark.integration
def test_posture_slopes_are_the_conditional_slopes_at_the_mode(dataset_factory):
    """Posture deviations with each subject's toe site: the slopes are the value rows of −H_bb⁻¹ H_bφ from the
    full autodiff Hessian, b = the subject's values and toe site, φ = every posture's pooled μ_p; the sites'
    units are sqrt(diag(H_bb⁻¹) / UNIT_VARIANCE)."""
    ds, _ = dataset_factory(n_subjects=2, noise=0.02, postures=["neutral", "backward"])
    setup, _ = _posture_deviation_setup(ds, use_apparent_mass=False, toe_resonance=True)
    pooled = np.setdiff1d(np.arange(16), setup.varying)
    shear = posture_deviation_slopes(setup.model_fn, setup.init, setup.varying, 16, 2)
    potential, x0, index = flat_potential(setup.model_fn, setup.init)
    assert toe_subject_site(0) in index
    hess = np.asarray(jax.jit(jax.hessian(potential))(jnp.asarray(shear.mode)))
    h_phi = hess @ posture_directions(index, pooled, x0.size).T  # columns: d/dμ_{p,q}
    for s in range(2):
        values = np.ravel(index[subject_site(s)])
        block = np.r_[values, np.ravel(index[toe_subject_site(s)])]
        want = -np.linalg.solve(hess[np.ix_(block, block)], h_phi[block])[:len(values)]
        np.testing.assert_allclose(shear.slopes[s], want, atol=1e-5 * max(1.0, np.abs(want).max()))
        cov = np.linalg.inv(hess[np.ix_(block, block)])
        np.testing.assert_allclose(shear.scale[s], np.sqrt(np.diag(cov) / UNIT_VARIANCE), rtol=1e-4)
    mu_p = shear.mode[index["mu"]] + np.vstack([np.zeros(16), shear.mode[index["delta"]]])
    np.testing.assert_allclose(shear.reference, mu_p[:, pooled].ravel())
    assert np.abs(shear.slopes).max() > 1e-4
