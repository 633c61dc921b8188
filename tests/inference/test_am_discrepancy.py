"""``--am-discrepancy``: the apparent mass times a smooth shared factor 1 + δ(f)."""

import numpy as np
import pytest
from numpyro import handlers
from scipy.interpolate import make_lsq_spline
from scipy.stats import norm
from shared_runs import read_with_config

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig
from bayesfoot.inference import am_discrepancy as amd
from bayesfoot.inference.hierarchical import model_inputs, posture_loglik
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.models import get_model

AREAS = get_model("fas8").outputs
FREQS_AM = np.arange(0.5, 20.01, 0.25)


def test_basis_is_a_partition_of_unity_and_spans_cubics():
    b = amd.spline_basis(FREQS_AM, 10)
    assert b.shape == (FREQS_AM.size, 10) and b.min() >= 0
    np.testing.assert_allclose(b.sum(axis=1), 1.0, atol=1e-12)
    cubic = 0.3 - 0.02 * FREQS_AM + 1e-3 * FREQS_AM**3
    coef, *_ = np.linalg.lstsq(b, cubic, rcond=None)
    np.testing.assert_allclose(b @ coef, cubic, atol=1e-9)
    # the same knots as scipy's least-squares spline: identical fit of a non-polynomial curve
    y = np.sin(FREQS_AM / 3)
    knots = np.r_[[0.5] * 3, np.linspace(0.5, 20.0, 8), [20.0] * 3]
    np.testing.assert_allclose(b @ np.linalg.lstsq(b, y, rcond=None)[0], make_lsq_spline(FREQS_AM, y, knots)(FREQS_AM),
                               atol=1e-10)
    centres = amd.basis_centres_hz(FREQS_AM, 10)
    assert centres[0] == 0.5 and centres[-1] == 20.0 and np.all(np.diff(centres) > 0)


def test_factor_is_one_plus_the_spline():
    b = amd.spline_basis(FREQS_AM, 6)
    w = np.random.default_rng(0).normal(size=(3, 6, 2))
    got = np.asarray(amd.factor(b, w))
    assert got.shape == (3, FREQS_AM.size)
    np.testing.assert_allclose(got, 1 + (b @ w[..., 0].T).T + 1j * (b @ w[..., 1].T).T, rtol=1e-12)


@pytest.mark.parametrize("per_subject", [True, False])
def test_loglik_multiplies_the_model_apparent_mass(dataset_factory, per_subject):
    """posture_loglik = independent Gaussian sums, the apparent mass times 1 + Bw (w = 0: the plain model)."""
    ds, _ = dataset_factory(n_subjects=3, noise=0.02, per_subject_am=per_subject)
    obs = observations_from_dataset(ds, "backward", (10.0, 100.0), AREAS)
    cfg = RunConfig(am_discrepancy=True, am_discrepancy_basis=5, toe_resonance=False, discrepancy="none")
    plain_cfg = RunConfig(am_discrepancy=False, toe_resonance=False, discrepancy="none")
    inputs = model_inputs(obs, cfg, np.ones(16), np.arange(16))
    plain = model_inputs(obs, plain_cfg, np.ones(16), np.arange(16))
    rng = np.random.default_rng(2)
    n_f, n_am = obs.freqs.size, obs.freqs_am.size
    t_pred = obs.t * (1 + 0.05 * rng.normal(size=obs.t.shape))
    am_pred = np.broadcast_to(obs.am, (3, n_am)) * (1 + 0.1 * rng.normal(size=(3, n_am)))

    def batched(theta, mass, freqs):
        return (np.concatenate([t_pred, np.zeros((3, n_am, len(AREAS)))], axis=1),
                np.concatenate([np.zeros((3, n_f)), am_pred], axis=1))

    sig, sig_am = np.array([0.03, 0.04, 0.05, 0.06, 0.2]), 0.03
    r_t = obs.t - t_pred
    want_t = np.array([sum(norm.logpdf(p[s], scale=sig).sum() for p in (r_t.real, r_t.imag)) for s in range(3)])
    w = 0.2 * rng.normal(size=(5, 2))
    fac = 1 + amd.spline_basis(obs.freqs_am, 5) @ (w[:, 0] + 1j * w[:, 1])

    def want_am(f):
        r = obs.am - (am_pred * f if per_subject else (am_pred * f).mean(axis=0))
        return norm.logpdf(r.real, scale=sig_am).sum(-1) + norm.logpdf(r.imag, scale=sig_am).sum(-1)

    cases = [(inputs, cfg, w, fac), (inputs, cfg, np.zeros((5, 2)), 1.0), (plain, plain_cfg, None, 1.0)]
    for inp, c, weights, f in cases:
        noise = {"sigma_t": sig, "sigma_am": sig_am} | ({} if weights is None else {"am_delta": weights})
        ll_s, total = posture_loglik(batched, None, inp, c, noise)
        np.testing.assert_allclose(np.asarray(ll_s), want_t + (want_am(f) if per_subject else 0.0), rtol=1e-10)
        np.testing.assert_allclose(float(total), want_t.sum() + np.sum(want_am(f)), rtol=1e-10)


def _dense_subject_loglik(r, m, basis, sigma, tau):
    """log N(r; 0, σ²I + τ² L Lᵀ), L the real linear map from the spline weights (re, im) to the residual's
    (re, im), built column by column from the complex model m ⊙ Σ_k B_k v_k."""
    from scipy.stats import multivariate_normal

    n_f, k = basis.shape
    cols = [m * basis[:, j] * unit for unit in (1.0, 1.0j) for j in range(k)]
    lin = np.stack([np.r_[c.real, c.imag] for c in cols], axis=1)  # (2F, 2K)
    cov = sigma**2 * np.eye(2 * n_f) + tau**2 * lin @ lin.T
    return multivariate_normal(np.zeros(2 * n_f), cov).logpdf(np.r_[r.real, r.imag])


def test_subject_discrepancy_integrated_out_matches_a_dense_gaussian():
    rng = np.random.default_rng(7)
    n_s, n_f, k = 3, 14, 5
    basis = amd.spline_basis(np.linspace(1.0, 10.0, n_f), k)
    m = rng.normal(size=(n_s, n_f)) + 1j * rng.normal(size=(n_s, n_f))
    r = 0.1 * (rng.normal(size=(n_s, n_f)) + 1j * rng.normal(size=(n_s, n_f)))
    for sigma, tau in ((0.05, 0.2), (0.1, 0.01), (0.02, 1.0)):
        got = np.asarray(amd.subject_marginal_loglik(r, m, basis, sigma, tau))
        want = [_dense_subject_loglik(r[s], m[s], basis, sigma, tau) for s in range(n_s)]
        np.testing.assert_allclose(got, want, rtol=1e-10)
    # no spread: the white-noise density of the residuals
    white = norm.logpdf(r.real, scale=0.05).sum(-1) + norm.logpdf(r.imag, scale=0.05).sum(-1)
    np.testing.assert_allclose(np.asarray(amd.subject_marginal_loglik(r, m, basis, 0.05, 1e-7)), white, rtol=1e-9)


def test_subject_discrepancy_gradients_match_finite_differences():
    import jax

    rng = np.random.default_rng(8)
    basis = amd.spline_basis(np.linspace(1.0, 10.0, 12), 4)
    m0 = rng.normal(size=(2, 12)) + 1j * rng.normal(size=(2, 12))
    obs = m0 * (1 + 0.1 * rng.normal(size=m0.shape)) + 0.05 * rng.normal(size=m0.shape)

    def f(x):  # x = (log σ, log τ, model gain)
        model = m0 * x[2]
        return amd.subject_marginal_loglik(obs - model, model, basis, jax.numpy.exp(x[0]),
                                           jax.numpy.exp(x[1])).sum()

    x0 = np.array([np.log(0.05), np.log(0.2), 1.1])
    grad = np.asarray(jax.grad(f)(x0))
    h = 1e-6
    fd = [(float(f(x0 + h * e)) - float(f(x0 - h * e))) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


def test_subject_start_recovers_spread_and_noise():
    """Curves made with known per-subject spline factors and noise: the start finds both scales."""
    rng = np.random.default_rng(9)
    f = np.arange(0.5, 20.01, 0.25)
    basis = amd.spline_basis(f, 8)
    n_s, tau, sigma = 40, 0.1, 0.01
    model = (1.0 + 0.5j * f / 20)[None] * np.ones((n_s, 1))
    v = tau * (rng.normal(size=(n_s, 8)) + 1j * rng.normal(size=(n_s, 8)))
    obs = model * (1 + v @ basis.T) + sigma * (rng.normal(size=model.shape) + 1j * rng.normal(size=model.shape))
    got_sigma, got_tau = amd.subject_start(obs, model, basis)
    assert got_sigma == pytest.approx(sigma * np.sqrt(1 - 8 / f.size), rel=0.1)  # the fit takes 8 of the dims
    assert got_tau == pytest.approx(tau, rel=0.15)


def test_subject_discrepancy_defaults_and_errors():
    assert not RunConfig().am_discrepancy_subject
    assert RunConfig(am_discrepancy=True, am_discrepancy_subject=True).am_discrepancy_subject
    with pytest.raises(BayesfootError, match="needs the shared one"):
        RunConfig(am_discrepancy=False, am_discrepancy_subject=True)
    with pytest.raises(BayesfootError, match="for one posture, not --posture all"):
        RunConfig(posture="all", am_discrepancy=True, am_discrepancy_subject=True)
    with pytest.raises(BayesfootError, match="needs --likelihood normal"):
        RunConfig(likelihood="student", am_discrepancy=True, am_discrepancy_subject=True)
    with pytest.raises(BayesfootError, match="at least 4 basis functions, got 3"):
        RunConfig(am_discrepancy=True, am_discrepancy_subject=True, am_discrepancy_subject_basis=3)


def test_subject_discrepancy_site_start_and_likelihood(dataset_factory):
    """With the option the model samples τ_δ, starts it, and its likelihood is the integrated one."""
    from bayesfoot.inference.run import prepare_sampler

    ds, _ = dataset_factory(n_subjects=2, noise=0.02)
    cfg = RunConfig(am_discrepancy=True, am_discrepancy_subject=True, discrepancy="none", shear=False,
                    frequency_stride=1)
    setup = prepare_sampler(ds, cfg, source="test", log=lambda s: None)
    trace = handlers.trace(handlers.seed(setup.model_fn, 0)).get_trace()
    assert trace["am_subject_sd"]["value"].shape == ()
    assert 1e-3 <= setup.init["am_subject_sd"] < 1.0 and 1e-3 <= setup.init["sigma_am"] < 0.1
    assert setup.inputs.am_subject_basis.shape == (setup.obs.freqs_am.size, cfg.am_discrepancy_subject_basis)
    # with no spread the integrated likelihood is the white-noise one of the model without the option
    plain = prepare_sampler(ds, RunConfig(am_discrepancy=True, discrepancy="none", shear=False, frequency_stride=1),
                            source="test",
                            log=lambda s: None)
    values = {k: v["value"] for k, v in handlers.trace(handlers.seed(plain.model_fn, 1)).get_trace().items()
              if v["type"] == "sample"}
    factors = [float(handlers.trace(handlers.substitute(handlers.seed(fn, 0), data=values | extra)).get_trace()
                     ["likelihood"]["fn"].log_factor)
               for fn, extra in ((plain.model_fn, {}), (setup.model_fn, {"am_subject_sd": 1e-7}),
                                 (setup.model_fn, {"am_subject_sd": 0.3}))]
    np.testing.assert_allclose(factors[1], factors[0], rtol=1e-9)
    assert factors[2] != pytest.approx(factors[0], rel=1e-6)


def test_subject_discrepancy_without_per_subject_data_says_so(dataset_factory):
    from bayesfoot.inference.run import prepare_sampler

    ds, _ = dataset_factory(n_subjects=2, noise=0.02, per_subject_am=False)
    lines = []
    setup = prepare_sampler(ds, RunConfig(am_discrepancy=True, am_discrepancy_subject=True, discrepancy="none",
                                          shear=False),
                            source="test", log=lines.append)
    assert any("--am-discrepancy-subject changes nothing here" in line for line in lines)
    assert setup.inputs.am_subject_basis is None and "am_subject_sd" not in setup.init


def test_option_errors_and_joint_sites(dataset_factory):
    with pytest.raises(BayesfootError, match="cannot be combined with --no-apparent-mass"):
        RunConfig(am_discrepancy=True, use_apparent_mass=False)
    with pytest.raises(BayesfootError, match="at least 4 basis functions"):
        RunConfig(am_discrepancy=True, am_discrepancy_basis=3)
    from bayesfoot.inference.joint import prepare_joint_sampler

    ds, _ = dataset_factory(n_subjects=2, postures=["neutral", "backward"])
    setup, _, _ = prepare_joint_sampler(ds, RunConfig(posture="all", am_discrepancy=True, am_discrepancy_basis=6),
                                        source="test", log=lambda s: None)
    trace = handlers.trace(handlers.seed(setup.model_fn, 0)).get_trace()
    assert trace["am_delta"]["value"].shape == (2, 6, 2)
    assert setup.init["am_delta"].shape == (2, 6, 2) and not setup.init["am_delta"].any()


def test_run_stores_the_discrepancy_and_predicts_with_it(options_run_file):
    """The shared options run (tests/shared_runs.py) has the discrepancy."""
    idata, cfg = read_with_config(options_run_file)
    assert cfg.am_discrepancy
    post, pp = idata.posterior, idata.posterior_predictive
    assert post["am_delta"].dims == ("chain", "draw", "am_basis_hz", "part")
    assert list(post["part"].values) == ["re", "im"]
    d = int(pp["draw"].values[0])
    theta = post["theta"].sel(chain=0, draw=d).values[0]
    fam = pp["frequency_am"].values
    _, am = get_model("fas8").response_function("backward")(theta, float(idata.constant_data["body_mass_kg"][0]), fam)
    w = post["am_delta"].sel(chain=0, draw=d).values
    got = (pp["am_subject_re"] + 1j * pp["am_subject_im"]).sel(chain=0, draw=d).values[0]
    basis = amd.spline_basis(fam, cfg.am_discrepancy_basis)
    np.testing.assert_allclose(got, np.asarray(am) * np.asarray(amd.factor(basis, w)), rtol=2e-4, atol=2e-5)
    from bayesfoot.inference.sampling import diagnose
    from bayesfoot.inference.summary import format_summary

    assert "apparent-mass discrepancy: model gain" in format_summary(idata, diagnose(idata, cfg))
    from bayesfoot.reports.figures import apparent_mass_figure
    from bayesfoot.reports.runfile import posture_view

    fig = apparent_mass_figure(posture_view(idata, "backward"), "Apparent mass")
    assert "fitted discrepancy" in fig._suptitle.get_text()


def test_joint_run_has_a_discrepancy_per_posture(joint_cli_run_file):
    """--posture all with --am-discrepancy and --toe-resonance (the shared CLI run): per-posture sites,
    predictive and summary."""
    from bayesfoot.inference.sampling import diagnose
    from bayesfoot.inference.summary import format_summary

    idata, cfg = read_with_config(joint_cli_run_file)
    assert cfg.am_discrepancy and cfg.toe_resonance
    post, pp = idata.posterior, idata.posterior_predictive
    assert post["am_delta"].dims == ("chain", "draw", "posture", "am_basis_hz", "part")
    p, d = "backward", int(pp["draw"].values[0])
    theta = post["theta"].sel(posture=p, chain=0, draw=d).values[1]
    fam = pp["frequency_am"].values
    _, am = get_model("fas8").response_function(p)(theta, float(idata.constant_data["body_mass_kg"][1]), fam)
    w = post["am_delta"].sel(posture=p, chain=0, draw=d).values
    got = (pp["am_subject_re"] + 1j * pp["am_subject_im"]).sel(posture=p, chain=0, draw=d).values[1]
    basis = amd.spline_basis(fam, cfg.am_discrepancy_basis)
    np.testing.assert_allclose(got, np.asarray(am) * np.asarray(amd.factor(basis, w)), rtol=2e-4, atol=2e-5)
    n_postures = post.sizes["posture"]
    assert format_summary(idata, diagnose(idata, cfg)).count("apparent-mass discrepancy: model gain") == n_postures
