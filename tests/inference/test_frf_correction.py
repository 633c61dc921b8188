"""The likelihood compares the data with what the H1 estimator measures of the model (``frf_correction``)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from shared_runs import sample_config

from bayesfoot.data.estimator import with_kernel_moments
from bayesfoot.inference import RunConfig
from bayesfoot.inference.hierarchical import estimator_nodes, model_inputs, posture_loglik
from bayesfoot.inference.observations import SKEWED_KERNEL_BINS, frf_note, frf_stencil, observations_from_dataset
from bayesfoot.models import get_model

M = get_model("fas8")
AREAS = M.outputs


def _with_moments(ds, m1, m2):
    """``ds`` with frf_moment variables: (F,) complex first and second moments [Hz, Hz^2]."""
    return with_kernel_moments(ds, np.stack([np.asarray(m1, dtype=complex), np.asarray(m2, dtype=complex)]))


@pytest.mark.parametrize("order", [2, 4])
def test_the_stencil_is_exact_for_polynomials_of_its_order(order):
    f = np.arange(10.0, 101.0, 2.0)
    rng = np.random.default_rng(1)
    moments = rng.normal(0, 0.3, (order, f.size)) + 1j * rng.normal(0, 0.05, (order, f.size))
    nodes, w = frf_stencil(f, moments, 2.0, 1.0)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-12)
    assert (np.count_nonzero(w, axis=1) == order + 1).all()
    coef = rng.normal(size=order + 1) + 1j * rng.normal(size=order + 1)  # H(x) = Σ c_n x^n about each f_k
    for k in range(f.size):
        h = sum(c * (nodes - f[k]) ** n for n, c in enumerate(coef))
        expected = coef[0] + sum(coef[n] * moments[n - 1, k] for n in range(1, order + 1))
        np.testing.assert_allclose(w[k] @ h, expected, rtol=1e-9)


def test_skewed_kernels_take_the_datas_bins_and_nodes_stay_positive():
    f = np.array([1.0, 10.0, 12.0, 14.0])
    m1 = np.array([0.0, 0.6, 0.0, 0.0])  # the 10 Hz kernel is one-sided, as at a sweep's first bin
    nodes, w = frf_stencil(f, np.stack([m1, np.full(4, 1 / 3)]), 2.0, 1.0)
    assert nodes.min() > 0
    np.testing.assert_allclose(nodes[w[0] != 0], [1.0, 3.0, 5.0])  # moved up: 1 − 2 Hz would not be positive
    np.testing.assert_allclose(nodes[w[1] != 0], [9.0, 10.0, 11.0])  # skewed: one bin apart
    np.testing.assert_allclose(nodes[w[2] != 0], [10.0, 12.0, 14.0])
    assert 0.6 > SKEWED_KERNEL_BINS


def test_observations_carry_the_moments_at_the_fitted_frequencies(small_dataset):
    ds, _ = small_dataset
    assert observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS).frf_moments is None
    f = ds["frequency"].values
    m1, m2 = 0.01 * f + 0.001j, 1 / 3 + 0.0 * f
    obs = observations_from_dataset(_with_moments(ds, m1, m2), "backward", (15.0, 100.0), AREAS, stride=2)
    keep = np.searchsorted(f, obs.freqs)
    np.testing.assert_allclose(obs.frf_moments, np.stack([m1[keep], m2[keep]]))
    assert obs.bin_hz == pytest.approx(f[1] - f[0])


def test_the_likelihood_sees_the_model_through_the_estimator(small_dataset):
    ds, truth = small_dataset
    f = ds["frequency"].values
    moments = (0.4 + 0.05j) * np.ones(f.size), (0.6 - 0.02j) * np.ones(f.size)
    obs = observations_from_dataset(_with_moments(ds, *moments), "backward", (10.0, 100.0), AREAS)
    cfg = RunConfig(posture="backward", toe_resonance=False, am_discrepancy=False, use_apparent_mass=False,
                    frequency_stride=1, discrepancy="none")
    nodes, weights = estimator_nodes(obs, cfg)
    theta = jnp.asarray(truth)
    batched = jax.vmap(M.response_function("backward"), in_axes=(0, 0, None))
    t_nodes, _ = batched(theta, jnp.asarray(obs.body_mass), jnp.asarray(nodes))
    seen = np.einsum("fe,sea->sfa", weights, np.asarray(t_nodes))  # what the estimator would report
    n_par = M.n_params
    inputs = model_inputs(obs._replace(t=seen), cfg, np.ones(n_par), np.arange(n_par))
    assert inputs.n_t == nodes.size and inputs.t_stencil.shape == (obs.freqs.size, nodes.size)
    noise = {"sigma_t": jnp.full(len(AREAS), 0.01)}
    ll_corrected = float(posture_loglik(batched, theta, inputs, cfg.model_options(), noise)[1])
    off = cfg.__class__(**{**cfg.__dict__, "frf_correction": False})
    plain = model_inputs(obs._replace(t=seen), off, np.ones(n_par), np.arange(n_par))
    assert plain.t_stencil is None and plain.n_t == obs.freqs.size
    ll_plain = float(posture_loglik(batched, theta, plain, off.model_options(), noise)[1])
    # residuals exactly zero at the truth with the correction: each part's log density is −log(σ√(2π))
    n_parts = 2 * seen.size
    assert ll_corrected == pytest.approx(-n_parts * np.log(0.01 * np.sqrt(2 * np.pi)), rel=1e-9)
    assert ll_plain < ll_corrected - 1.0


def test_the_option_defaults_on_reads_back_off_for_old_runs_and_has_a_flag():
    assert RunConfig().frf_correction is True
    old = json.loads(RunConfig().to_json())
    del old["frf_correction"]
    assert RunConfig.from_json(json.dumps(old)).frf_correction is False
    assert sample_config(toml="[model]\nfrf_correction = false").frf_correction is False
    assert sample_config().frf_correction is True


def test_the_run_says_what_the_likelihood_compares(small_dataset):
    ds, _ = small_dataset
    f = np.arange(10.0, 161.0)
    plain = observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS)
    with_m = observations_from_dataset(_with_moments(ds, 0.5 + 0 * ds["frequency"].values,
                                                     0.4 + 0 * ds["frequency"].values),
                                       "backward", (10.0, 100.0), AREAS)
    note = frf_note(True, with_m, (10.0, 100.0), f)
    assert note.startswith("H1 estimator: the likelihood compares the data with what the estimator measures")
    assert "m1 +0.500 Hz" in note
    for corrected, obs in ((False, with_m), (True, plain)):
        assert frf_note(corrected, obs, (10.0, 100.0), f).startswith("note: the band starts at 10 Hz")
    assert frf_note(True, plain, (12.0, 100.0), f) is None


@pytest.mark.integration
@pytest.mark.timeout(600)
def test_a_run_with_moments_samples_through_the_stencil(dataset_factory):
    """End to end: NUTS on data that carry kernel moments logs the comparison and stores the option."""
    from bayesfoot.inference import calibrate

    ds, _ = dataset_factory(n_subjects=2)
    f = ds["frequency"].values
    ds = _with_moments(ds, 0.3 + 0.0 * f + 0.01j, 0.4 + 0.0 * f)
    lines = []
    cfg = RunConfig(posture="backward", chains=1, warmup=8, draws=6, predictive_draws=3, max_tree_depth=4,
                    init="prior", shear=False, toe_resonance=True)
    idata = calibrate(ds, cfg, source="test", progress=False, log=lines.append)
    assert any(line.startswith("H1 estimator: the likelihood compares the data") for line in lines)
    assert not any(line.startswith("note: the band starts") for line in lines)
    assert RunConfig.from_json(idata.posterior.attrs["run_config"]).frf_correction
    assert np.all(np.isfinite(idata.log_likelihood["log_lik"].values))
    # the replicated data scatter about what the estimator measures of each subject's model, which is stored
    from bayesfoot.inference.observations import observations_from_dataset as obs_of
    from bayesfoot.models.soft_tissue import with_soft_tissue

    pp, post = idata.posterior_predictive, idata.posterior
    obs = obs_of(ds, "backward", cfg.band_hz, AREAS, stride=cfg.frequency_stride)
    nodes, weights = estimator_nodes(obs, cfg)
    d = int(pp["draw"].values[0])
    theta = post["theta"].sel(chain=0, draw=d).values
    fr, zeta = (post[k].sel(chain=0, draw=d).values for k in ("toe_fr_subject_hz", "toe_zeta_subject"))
    want = []
    for s in range(2):
        t, _ = M.response_function("backward")(theta[s], float(obs.body_mass[s]), jnp.asarray(nodes))
        t = with_soft_tissue(t, jnp.asarray(nodes), AREAS.index("toes"), fr[s], zeta[s])
        want.append(weights @ np.asarray(t))
    got = (pp["t_expected_re"] + 1j * pp["t_expected_im"]).sel(chain=0, draw=d).values
    np.testing.assert_allclose(got, np.array(want), rtol=2e-4, atol=2e-5)  # stored in float32
    assert pp["t_expected_re"].dims == ("chain", "draw", "subject", "frequency", "area")
