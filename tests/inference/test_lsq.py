import json

import numpy as np
import pytest
from shared_runs import sample_config

from bayesfoot.inference.lsq import fit_lsq, thesis_epsilon
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.models import get_model


def test_thesis_epsilon_definition():
    a = np.array([1.0 + 0j, 2.0, 3.0])
    b = np.array([1.0 + 1j, 2.0, 3.0 - 1j])
    assert thesis_epsilon(a, b) == pytest.approx(np.sqrt(2 / 3))


def test_lsq_recovers_identified_parameters_on_noise_free_data(dataset_factory):
    ds, truth = dataset_factory(n_subjects=2, noise=0.0)
    m = get_model("fas8")
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), m.outputs)
    res = fit_lsq(obs, "fas8", "backward", bound_factor=3.0)
    for s, fit in enumerate(res.subjects):
        assert fit.success
        assert np.all(fit.epsilon < 1e-4)
        well = fit.laplace_sd < 0.05  # parameters the data pin down (noise-free: relative sd scale)
        assert well.sum() >= 8
        np.testing.assert_allclose(fit.theta[well], truth[s][well], atol=1e-3)


def test_lsq_respects_bounds(dataset_factory):
    ds, _ = dataset_factory(n_subjects=1, noise=0.05)
    m = get_model("fas8")
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), m.outputs)
    res = fit_lsq(obs, "fas8", "backward", bound_factor=1.2)
    v0 = m.default_log_params("backward")
    for fit in (res.average, *res.subjects):
        assert np.all(np.abs(fit.theta - v0) <= np.log(1.2) + 1e-9)


def _fits_with_sds(sds: np.ndarray):
    """An LsqResult whose subjects have the given Laplace sds (S, P); only the sds matter to the layout rules."""
    from bayesfoot.inference.lsq import LsqFit, LsqResult

    def fit(sd):
        return LsqFit(np.zeros(len(sd)), np.zeros(5), np.nan, 0.0, np.asarray(sd, float), np.eye(len(sd)), (), True)

    return LsqResult(average=fit(sds[0]), subjects=tuple(fit(sd) for sd in sds), bound_factor=10.0)


def test_population_informed_uses_the_median_subject_sd():
    """μ is informed when the median subject sd / √S is below half the prior sd. A parameter most subjects leave
    free is not, even when two subjects' local curvature would add up to a small summed-information sd."""
    from bayesfoot.inference.start import POPULATION_INFORMED_RATIO, population_informed

    n_sub, prior_sd = 16, np.array([1.0, 1.0, 1.0, 1.0])
    sds = np.empty((n_sub, 4))
    sds[:, 0] = 0.01  # every subject pins it down
    sds[:, 1] = 1.9  # weak per subject, but 16 subjects together: 1.9 / 4 = 0.475 < 0.5
    sds[:, 2] = 2.1  # 2.1 / 4 = 0.525: just not
    sds[:, 3] = np.inf  # singular for most subjects (runs to a bound) ...
    sds[:2, 3] = 0.3  # ... but two stop short: 1/sqrt(2/0.09) = 0.21 would look precise
    assert POPULATION_INFORMED_RATIO == 0.5
    assert population_informed(_fits_with_sds(sds), prior_sd).tolist() == [True, True, False, False]
    # judged against each parameter's own prior sd
    assert population_informed(_fits_with_sds(sds), np.array([1.0, 0.9, 1.1, 1.0])).tolist() == [
        True, False, True, False]
    assert population_informed(None, prior_sd) is None


def test_marginal_laplace_profiles_out_the_extra_parameters():
    """The Schur complement is the information of the first block; its inverse the first block of the covariance."""
    from bayesfoot.inference.lsq import marginal_laplace

    a = np.random.default_rng(3).normal(size=(6, 6))
    fisher = a @ a.T + 0.1 * np.eye(6)
    sd, info = marginal_laplace(fisher, 4)
    cov = np.linalg.inv(fisher)
    np.testing.assert_allclose(sd, np.sqrt(np.diag(cov)[:4]), rtol=1e-10)
    np.testing.assert_allclose(info, np.linalg.inv(cov[:4, :4]), rtol=1e-8)
    sd_all, info_all = marginal_laplace(fisher, 6)  # nothing to profile out
    np.testing.assert_allclose(info_all, fisher)
    np.testing.assert_allclose(sd_all, np.sqrt(np.diag(cov)), rtol=1e-10)


def test_profiled_information_is_the_inverse_of_the_last_block_of_the_covariance():
    from bayesfoot.inference.lsq import profiled_information

    a = np.random.default_rng(4).normal(size=(6, 6))
    fisher = a @ a.T + 0.1 * np.eye(6)
    np.testing.assert_allclose(profiled_information(fisher, 4), np.linalg.inv(np.linalg.inv(fisher)[4:, 4:]),
                               rtol=1e-8)
    assert profiled_information(fisher, 6).shape == (0, 0)


def test_lsq_toe_variance_shrinks_the_start_by_the_fits_information():
    """diag((F_toe + I/v0)⁻¹): v0 where a fit has no toe information, far below it where the toes are pinned."""
    from bayesfoot.inference.lsq import LsqFit, LsqResult
    from bayesfoot.inference.start import TOE_START_VARIANCE, lsq_toe_variance

    def fit(toe_information):
        return LsqFit(np.zeros(2), np.zeros(5), np.nan, 0.0, np.ones(2), np.eye(2), (), True, np.zeros(2),
                      toe_information)

    info = np.array([[1e6, 2e3], [2e3, 1e2]])
    res = LsqResult(fit(np.zeros(2)), (fit(np.zeros((2, 2))), fit(info)), 3.0)
    var = lsq_toe_variance(res)
    np.testing.assert_allclose(var[0], TOE_START_VARIANCE)
    np.testing.assert_allclose(var[1], np.diag(np.linalg.inv(info + np.eye(2) / TOE_START_VARIANCE)))
    assert var[1, 0] < 1e-5
    assert lsq_toe_variance(LsqResult(fit(np.zeros((0, 0))), (fit(np.zeros((0, 0))),), 3.0)) is None


def test_lsq_toe_factor_fits_each_subjects_toe_resonance(dataset_factory):
    """Noise-free toes with a soft-tissue resonance: the toe factor finds each subject's f_r and ζ and fits them;
    the start of the sampler takes their median, and per subject their own."""
    from bayesfoot.inference.hierarchical import toe_subject_site
    from bayesfoot.inference.priors import population_prior
    from bayesfoot.inference.start import initial_values, lsq_toe_values, with_subject_toe_start
    from bayesfoot.models.soft_tissue import soft_tissue_factor

    ds, truth = dataset_factory(n_subjects=2, noise=0.0)
    m = get_model("fas8")
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), m.outputs)
    toes = obs.areas.index("toes")
    fr, zeta = np.array([112.0, 131.0]), np.array([0.15, 0.3])
    t = obs.t.copy()
    for s in range(2):
        t[s, :, toes] *= np.asarray(soft_tissue_factor(obs.freqs, fr[s], zeta[s]))
    obs = obs._replace(t=t)
    res = fit_lsq(obs, "fas8", "backward", bound_factor=3.0, toe_factor=True)
    for s, fit in enumerate(res.subjects):
        assert fit.theta.shape == (16,) and fit.laplace_sd.shape == (16,) and fit.fisher.shape == (16, 16)
        assert np.all(fit.epsilon < 1e-4)  # the toes included
        np.testing.assert_allclose(np.exp(fit.toe), [fr[s], zeta[s]], rtol=1e-3)
        assert fit.toe_information.shape == (2, 2) and np.all(np.linalg.eigvalsh(fit.toe_information) > 0)
        well = fit.laplace_sd < 0.05
        np.testing.assert_allclose(fit.theta[well], truth[s][well], atol=1e-3)
    np.testing.assert_allclose(lsq_toe_values(res), np.log(np.column_stack([fr, zeta])), atol=1e-3)
    prior = population_prior("fas8", "backward", 10.0, 0.5)
    init = initial_values(res, prior, np.arange(16), np.ones(16), toe_resonance=True)
    assert init["toe_fr_hz"] == pytest.approx(np.sqrt(fr.prod()), rel=1e-3)  # median of two: their mean in logs
    assert init["toe_zeta"] == pytest.approx(np.sqrt(zeta.prod()), rel=1e-3)
    own = with_subject_toe_start(init, 2, lsq_toe_values(res))
    np.testing.assert_allclose(np.exp([own[toe_subject_site(s)] for s in range(2)]), np.column_stack([fr, zeta]),
                               rtol=1e-3)


def test_block_noise_is_the_rms_per_real_or_imaginary_part():
    from bayesfoot.inference.lsq import block_noise

    t_obs = np.zeros((4, 3), complex)
    t_model = np.array([[1 + 1j, 0, 2], [1 - 1j, 0, 2], [-1 + 1j, 0, 2], [-1 - 1j, 0, 2]])
    sig_t, sig_am = block_noise(t_model, t_obs, np.array([3 + 4j]), np.array([0j]), np.array([0, 2]))
    np.testing.assert_allclose(sig_t, [1.0, np.sqrt(2)])  # area 1 is not fitted
    assert sig_am == pytest.approx(5 / np.sqrt(2))
    assert np.isnan(block_noise(t_model, t_obs, np.zeros(0), np.zeros(0), np.array([0]))[1])


def test_noise_weighting_keeps_a_misfitted_apparent_mass_from_driving_the_fit(dataset_factory):
    """An apparent mass the model cannot fit (a smooth 30 % gain error, as a different body model would give)
    pulls the thesis's equally weighted fit away from the truth; weighted by each block's noise, the fit keeps
    the transmissibilities at their noise and the well-determined parameters at the truth."""
    ds, truth = dataset_factory(n_subjects=1, noise=0.0)
    m = get_model("fas8")
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), m.outputs)
    rng = np.random.default_rng(5)
    noise = 0.005 * (rng.normal(size=obs.t.shape) + 1j * rng.normal(size=obs.t.shape))
    gain = 1 + 0.3 * np.sin(obs.freqs_am / 4.0)
    obs = obs._replace(t=obs.t + noise, am=obs.am * gain)
    equal = fit_lsq(obs, "fas8", "backward", bound_factor=3.0).subjects[0]
    weighted = fit_lsq(obs, "fas8", "backward", bound_factor=3.0, noise_passes=2).subjects[0]
    assert np.all(weighted.epsilon < 0.01)  # the transmissibilities fitted to their noise (ε ≈ √2 · 0.005)
    assert np.max(equal.epsilon) > 3 * np.max(weighted.epsilon)
    well = weighted.laplace_sd < 0.05
    assert well.sum() >= 8
    err_w = np.abs(weighted.theta - truth[0])[well]
    err_e = np.abs(equal.theta - truth[0])[well]
    assert np.all(err_w < 4 * weighted.laplace_sd[well] + 1e-3)
    assert np.max(err_e) > 10 * np.max(err_w)
    n_res = 2 * (obs.t[0].size + obs.am.shape[-1])
    assert 2 * weighted.cost / n_res == pytest.approx(1.0, rel=0.2)  # weighted residuals of unit scale


def test_run_options_from_the_command_line_and_from_stored_runs():
    from bayesfoot.errors import BayesfootError
    from bayesfoot.inference import RunConfig
    from bayesfoot.inference.config import REMOVED_OPTIONS

    def cfg(toml=""):
        return sample_config(toml=toml)

    assert cfg().target_accept == 0.9 and cfg("[sampler]\ntarget_accept = 0.8").target_accept == 0.8
    assert RunConfig.from_json(cfg().to_json()) == cfg()
    older = {k: v for k, v in json.loads(cfg().to_json()).items() if k != "target_accept"}
    read = RunConfig.from_json(json.dumps(older))  # a run file written before the option: what it was made with
    assert read.target_accept == 0.85
    # a run file written with options since removed reads back without them
    stored = json.loads(cfg().to_json()) | {"lsq_weighting": "equal", "noise_scale": "relative",
                                            "am_discrepancy_subject": True, "mass_covariate": True,
                                            "precision": "float32", "defaulted": [*cfg().defaulted, "lsq_weighting"]}
    assert RunConfig.from_json(json.dumps(stored)) == cfg()
    assert {"lsq_weighting", "noise_scale", "coherence_weighting", "am_discrepancy_subject", "precision"} <= set(
        REMOVED_OPTIONS)
    with pytest.raises(BayesfootError, match=r"\[model\] has no option 'lsq_weighting'"):
        sample_config(toml='[model]\nlsq_weighting = "equal"')
    with pytest.raises(BayesfootError, match="target_accept must lie between 0 and 1, got 1"):
        RunConfig(target_accept=1.0)
