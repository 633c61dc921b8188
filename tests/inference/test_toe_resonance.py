"""``--toe-resonance``: the toes' response times a soft-tissue factor with population f_r and ζ."""

import jax
import numpy as np
import pytest
from numpyro import handlers
from scipy.stats import norm
from shared_runs import read_with_config, sample_config

from bayesfoot.data.toe_tissue import sdof_factor
from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig
from bayesfoot.inference.hierarchical import model_inputs, posture_loglik, subject_site, toe_subject_site
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.inference.start import TOE_START_VARIANCE, lsq_toe_values, lsq_toe_variance, with_subject_toe_start
from bayesfoot.models import get_model

AREAS = get_model("fas8").outputs
TOES = AREAS.index("toes")


def test_loglik_applies_the_factor_to_the_toes_only(dataset_factory):
    """posture_loglik = independent Gaussian sum with the toes prediction multiplied by the generator's SDOF."""
    ds, _ = dataset_factory(n_subjects=2, noise=0.02)
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS)
    cfg = RunConfig(toe_resonance=True, use_apparent_mass=False, discrepancy="none")
    inputs = model_inputs(obs, cfg, np.ones(16), np.arange(16))
    rng = np.random.default_rng(1)
    t_pred = obs.t * (1 + 0.05 * rng.normal(size=obs.t.shape))

    def batched(theta, mass, freqs):
        return t_pred, np.zeros(t_pred.shape[:2])

    sigma = np.array([0.03, 0.04, 0.05, 0.06, 0.2])
    noise = {"sigma_t": sigma, "toe_fr_hz": 118.0, "toe_zeta": 0.3}
    ll_subject, _ = posture_loglik(batched, None, inputs, cfg.model_options(), noise)
    pred = t_pred.copy()
    pred[..., TOES] *= sdof_factor(obs.freqs, 118.0, 0.3)[None, :]
    r = obs.t - pred
    want = [sum(norm.logpdf(part[s], scale=sigma).sum() for part in (r.real, r.imag)) for s in range(2)]
    np.testing.assert_allclose(np.asarray(ll_subject), want, rtol=1e-10)


def test_option_errors():
    with pytest.raises(BayesfootError, match="cannot be combined with excluding the toes"):
        RunConfig(toe_resonance=True, exclude_areas=("toes",))


def test_off_by_default_and_asked_for_by_flag():
    assert not RunConfig().toe_resonance and RunConfig(toe_resonance=True).toe_resonance

    def cfg(toml=""):
        return sample_config(toml=f"[model]\n{toml}" if toml else "")

    assert not cfg().toe_resonance and not cfg().am_discrepancy and cfg().discrepancy == "gain"
    on = cfg("toe_resonance = true\nam_discrepancy = true")
    assert on.toe_resonance and on.toe_resonance_per_subject and on.am_discrepancy
    assert not cfg("use_apparent_mass = false").am_discrepancy
    assert RunConfig.from_json(on.to_json()) == on  # stored resolved, read back the same


def test_the_joint_model_defaults():
    """Posture "all": the posture deviations on; the same model otherwise as for one posture (every parameter
    varying, the gain discrepancy, no toe factor, apparent-mass discrepancy or shear); the start, stride and dense
    blocks as for one posture, the blocks regularised, target 0.85, 1000 draws."""
    from bayesfoot.orchestration.batch import FitJob

    joint = RunConfig(posture="all")
    assert not (joint.toe_resonance or joint.shear or joint.am_discrepancy) and joint.discrepancy == "gain"
    assert joint.posture_deviation and not RunConfig().posture_deviation
    assert RunConfig(posture="all", pooled=("k_c",)).shear  # the shear follows pooled parameters
    assert joint.target_accept == 0.85 and RunConfig().target_accept == 0.9
    assert joint.draws == 1000 and RunConfig().draws == 1000 and RunConfig(posture="all", draws=20).draws == 20
    assert joint.frequency_stride == 2 == RunConfig().frequency_stride
    assert joint.dense_mass and not joint.dense_population
    assert joint.regularize_mass and not RunConfig().regularize_mass
    job = FitJob("data.nc", "0" * 64, "all", (10.0, 100.0))
    assert job.run_config(RunConfig()) == joint  # a batch resolves a joint fit's unset options as posture "all"
    chosen = job.run_config(RunConfig(toe_resonance=True, shear=False))  # the user's own choices are kept
    assert chosen.toe_resonance and not chosen.shear and not chosen.am_discrepancy
    back = FitJob("data.nc", "0" * 64, "backward", (10.0, 100.0)).run_config(joint)
    assert back == RunConfig() and not back.toe_resonance and not back.shear  # and back again


@pytest.mark.integration
def test_joint_model_has_a_resonance_per_posture(dataset_factory):
    from bayesfoot.inference.joint import prepare_joint_sampler

    ds, _ = dataset_factory(n_subjects=2, postures=["neutral", "backward"])
    cfg = RunConfig(posture="all", toe_resonance=True, toe_resonance_per_subject=False)
    setup, postures, _ = prepare_joint_sampler(ds, cfg, source="test", log=lambda s: None)
    trace = handlers.trace(handlers.seed(setup.model_fn, 0)).get_trace()
    assert trace["toe_fr_hz"]["value"].shape == (2,) and trace["toe_zeta"]["value"].shape == (2,)
    assert setup.init["toe_fr_hz"].shape == (2,)


def test_joint_model_has_each_subjects_resonance_per_posture(dataset_factory):
    """``--posture all --toe-resonance`` (each subject's own by default): subject s's site holds its (n_post, 2)
    logs, started at each posture's least-squares values; its dense block holds them after its θ values; the
    log-likelihood uses each subject's factor, and the apparent-mass discrepancy, in each posture."""
    from bayesfoot.inference.joint import prepare_joint_sampler

    ds, _ = dataset_factory(n_subjects=2, postures=["neutral", "backward"])
    cfg = RunConfig(posture="all", toe_resonance=True, am_discrepancy=True, shear=False)  # plain units
    assert cfg.toe_resonance_per_subject and cfg.am_discrepancy
    setup, postures, obs = prepare_joint_sampler(ds, cfg, source="test", log=lambda s: None)
    values = {k: np.asarray(v) for k, v in setup.init.items()}
    trace = handlers.trace(handlers.substitute(handlers.seed(setup.model_fn, 0), data=values)).get_trace()
    assert trace["toe_fr_subject_hz"]["value"].shape == (2, 2) and trace["toe_fr_sd"]["value"].shape == ()
    logs = np.stack([setup.init[toe_subject_site(s)] for s in range(2)], axis=1)  # (n_post, S, 2)
    np.testing.assert_allclose(logs[0], lsq_toe_values(setup.lsq))  # the reference posture's fits
    np.testing.assert_allclose(np.asarray(trace["toe_fr_subject_hz"]["value"]), np.exp(logs[..., 0]))
    fits = np.random.default_rng(0).normal(size=(2, 2, 2))  # (n_post, S, 2): each subject starts at its own
    start = with_subject_toe_start({"toe_fr_hz": np.ones(2), "toe_zeta": np.ones(2)}, 2, fits)
    np.testing.assert_array_equal(start[toe_subject_site(1)], fits[:, 1])
    n_var = len(setup.varying)
    for s in range(2):
        block = setup.inverse_mass[(subject_site(s), toe_subject_site(s))]
        assert block.shape == (2 * n_var + 4,) * 2  # θ in 2 postures, then 2 postures × (log f_r, log ζ)
        # each posture's toe logs start at that posture's fit's variance (start.lsq_toe_variance; the reference
        # posture's fits are setup.lsq), below the start without data and uncorrelated with the values
        toe_block = block[-4:, -4:]
        np.testing.assert_array_equal(toe_block, np.diag(np.diag(toe_block)))
        np.testing.assert_allclose(np.diag(toe_block)[:2], lsq_toe_variance(setup.lsq)[s], rtol=1e-12)
        assert np.all(np.diag(toe_block) < TOE_START_VARIANCE) and np.all(block[-4:, :-4] == 0)
    # the likelihood of posture p is that posture's own with each subject's factor
    theta = np.asarray(trace["theta"]["value"])
    fr, zeta = (np.asarray(trace[k]["value"]) for k in ("toe_fr_subject_hz", "toe_zeta_subject"))
    total = 0.0
    for p, (name, o) in enumerate(zip(postures, obs)):
        inputs = model_inputs(o, cfg, np.ones(16), setup.varying)
        batched = jax.vmap(get_model("fas8").response_function(name), in_axes=(0, 0, None))
        noise = {k: np.asarray(trace[k]["value"])[p]
                 for k in ("sigma_t", "sigma_am", "am_delta", "gain_sd", "gain_slope_sd")}
        _, tot = posture_loglik(batched, theta[p], inputs, cfg,
                                noise | {"toe_fr_hz": fr[p][:, None], "toe_zeta": zeta[p][:, None]})
        total += float(tot)
    np.testing.assert_allclose(float(trace["likelihood"]["fn"].log_factor), total, rtol=1e-10)


def test_per_subject_loglik_uses_each_subjects_resonance(dataset_factory):
    """With (S, 1) values of f_r and ζ each subject's toes get their own factor."""
    ds, _ = dataset_factory(n_subjects=2, noise=0.02)
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS)
    cfg = RunConfig(toe_resonance=True, toe_resonance_per_subject=True, use_apparent_mass=False, discrepancy="none")
    inputs = model_inputs(obs, cfg, np.ones(16), np.arange(16))
    t_pred = obs.t * (1 + 0.05 * np.random.default_rng(2).normal(size=obs.t.shape))

    def batched(theta, mass, freqs):
        return t_pred, np.zeros(t_pred.shape[:2])

    sigma = np.array([0.03, 0.04, 0.05, 0.06, 0.2])
    fr, zeta = np.array([112.0, 131.0]), np.array([0.12, 0.2])
    noise = {"sigma_t": sigma, "toe_fr_hz": fr[:, None], "toe_zeta": zeta[:, None]}
    ll_subject, _ = posture_loglik(batched, None, inputs, cfg.model_options(), noise)
    for s in range(2):
        pred = t_pred[s].copy()
        pred[:, TOES] *= sdof_factor(obs.freqs, fr[s], zeta[s])
        r = obs.t[s] - pred
        want = sum(norm.logpdf(part, scale=sigma).sum() for part in (r.real, r.imag))
        np.testing.assert_allclose(float(ll_subject[s]), want, rtol=1e-10)


def test_per_subject_option_errors():
    with pytest.raises(BayesfootError, match="needs the toe resonance"):
        RunConfig(toe_resonance=False, toe_resonance_per_subject=True)
    off = "[model]\ntoe_resonance = true\ntoe_resonance_per_subject = false"
    assert not sample_config(toml=off).toe_resonance_per_subject
    assert RunConfig(toe_resonance=True).toe_resonance_per_subject  # on by default with the toe resonance
    assert not RunConfig(toe_resonance=False).toe_resonance_per_subject


@pytest.mark.integration
def test_mode_search_holds_the_toe_spread(dataset_factory):
    """The shear's mode search holds the subjects' spread of f_r and ζ at its start, as it holds τ
    (a centred hierarchy has no joint mode: its density grows without bound as the spread shrinks); unsheared, the
    toe logs' starting inverse mass is the least-squares fits'."""
    from bayesfoot.inference.hierarchical import toe_subject_site
    from bayesfoot.inference.potential import flat_potential
    from bayesfoot.inference.run import prepare_sampler
    from bayesfoot.inference.shear import shear_slopes

    ds, _ = dataset_factory(n_subjects=2, noise=0.02)
    cfg = RunConfig(toe_resonance=True, toe_resonance_per_subject=True, use_apparent_mass=False, shear=False)
    setup = prepare_sampler(ds, cfg, source="test", log=lambda s: None)
    assert setup.init[toe_subject_site(0)].shape == (2,)
    for s in range(2):  # unsheared, the toe logs start at the fits' variance (start.lsq_toe_variance)
        block = setup.inverse_mass[(subject_site(s), toe_subject_site(s))]
        np.testing.assert_allclose(np.diag(block)[-2:], lsq_toe_variance(setup.lsq)[s], rtol=1e-12)
        assert np.all(block[-2:, :-2] == 0) and block[-2, -1] == 0
    shear = shear_slopes(setup.model_fn, setup.init, setup.varying, 16, 2, max_iter=200)
    _, x0, index = flat_potential(setup.model_fn, setup.init)
    for site in ("tau_re", "toe_fr_sd", "toe_zeta_sd"):
        np.testing.assert_array_equal(shear.mode[index[site]], x0[index[site]])
    own = np.concatenate([index[toe_subject_site(s)] for s in range(2)])
    assert not np.allclose(shear.mode[own], x0[own])


def test_run_with_per_subject_resonance_stores_and_predicts_with_it(options_run_file, tmp_path):
    """The shared options run (tests/shared_runs.py: per-subject toes with AR(1) residuals, no shear: the test
    above covers the shear)."""
    from bayesfoot.design.population import load_run_posterior
    from bayesfoot.inference.run_file import write_run
    from bayesfoot.inference.sampling import diagnose
    from bayesfoot.inference.summary import format_summary

    idata, cfg = read_with_config(options_run_file)
    assert cfg.toe_resonance_per_subject
    post, pp = idata.posterior, idata.posterior_predictive
    n_sub = post.sizes["subject"]
    assert post["toe_fr_subject_hz"].dims == ("chain", "draw", "subject") and float(post["toe_fr_sd"].min()) > 0
    d = int(pp["draw"].values[0])
    s = n_sub - 1
    theta = post["theta"].sel(chain=0, draw=d).values[s]
    fr, zeta = (float(post[k].sel(chain=0, draw=d)[s]) for k in ("toe_fr_subject_hz", "toe_zeta_subject"))
    assert fr != float(post["toe_fr_hz"].sel(chain=0, draw=d))
    f = pp["frequency_full"].values
    t, _ = get_model("fas8").response_function("backward")(theta, float(idata.constant_data["body_mass_kg"][s]), f)
    got = (pp["t_subject_re"] + 1j * pp["t_subject_im"]).sel(chain=0, draw=d).values[s]
    np.testing.assert_allclose(got[:, TOES], np.asarray(t)[:, TOES] * sdof_factor(f, fr, zeta), rtol=2e-4, atol=2e-5)
    assert "spread over subjects" in format_summary(idata, diagnose(idata, cfg))
    from bayesfoot.reports.runfile import posture_view
    from bayesfoot.reports.tables import diagnostics_table, noise_table

    rows = noise_table(posture_view(idata, "backward")).set_index("quantity")
    assert rows.loc["toe_fr_sd", "median"] == pytest.approx(float(post["toe_fr_sd"].median()))
    # the report tables list the population resonance with the noise scales and diagnose it with the population sites
    assert rows.loc["toe_fr_hz", "median"] == pytest.approx(float(post["toe_fr_hz"].median()))
    assert "toe_zeta" in rows.index
    assert {"toe_fr_hz", "toe_fr_sd"} <= set(diagnostics_table(idata)["quantity"])
    # the insole design reads each subject's own values and their spread as two more log-parameters
    run = load_run_posterior(write_run(idata, tmp_path / "run.nc"), accept_failed_run=True)  # tiny: not converged
    np.testing.assert_allclose(run.theta[:, :, 16], np.log(post["toe_fr_subject_hz"].values.reshape(-1, n_sub)))
    np.testing.assert_allclose(run.tau[:, 17], post["toe_zeta_sd"].values.reshape(-1))
