"""The joint model of all postures (``--posture all``): structure, likelihood identity, file, CLI."""

import arviz as az
import numpy as np
import pytest
from numpyro import handlers
from scipy.integrate import quad
from scipy.stats import norm
from shared_runs import cli_output, joint_dataset, read_with_config, sample_config

from bayesfoot.cli import main
from bayesfoot.design.population import load_run_posterior
from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig, diagnose, write_run
from bayesfoot.inference.coordinates import new_subject_spread, theta_from_pair_values
from bayesfoot.inference.hierarchical import subject_site
from bayesfoot.inference.joint import (
    joint_postures,
    posture_deviation_inverse_mass,
    posture_deviation_start,
    prepare_joint_sampler,
)
from bayesfoot.inference.summary import change_table, format_summary
from bayesfoot.models import POSTURES, response

TINY = dict(chains=1, warmup=10, draws=8, predictive_draws=4, max_tree_depth=4)


@pytest.fixture(scope="module")
def joint_data():
    return joint_dataset()


@pytest.fixture(scope="module")
def joint_run(joint_cli_run_file):
    """The shared ``bayesfoot sample --posture all`` run of ``joint_data`` (tests/shared_runs.py), read back."""
    return read_with_config(joint_cli_run_file)


def test_joint_layout(joint_run):
    idata, _ = joint_run
    post = idata.posterior
    assert post.attrs["posture"] == "all"
    assert post["mu"].dims == ("chain", "draw", "posture", "parameter")
    assert list(post["posture"].values) == list(POSTURES)
    assert post["theta"].dims == ("chain", "draw", "posture", "subject", "parameter")
    assert post["sigma_t"].dims == ("chain", "draw", "posture", "area")
    assert post["sigma_am"].dims == ("chain", "draw", "posture")
    assert post["tau"].dims == ("chain", "draw", "parameter")
    assert post["change_pct"].dims == ("chain", "draw", "contrast", "parameter")
    assert list(post["contrast"].values) == ["forward", "backward"]
    assert idata.log_likelihood["log_lik"].dims == ("chain", "draw", "subject")
    for group in ("posterior_predictive", "observed_data"):
        for name, var in idata[group].data_vars.items():
            assert "posture" in var.dims, (group, name)
    assert idata.constant_data["prior_mu_loc"].dims == ("posture", "parameter")
    # each posture's population medians are judged by its own least-squares fits
    assert idata.constant_data["mu_informed"].dims == ("posture", "parameter")
    assert set(np.unique(idata.constant_data["mu_informed"].values)) <= {0, 1}


def test_change_is_the_log_offset_from_neutral(joint_run):
    post = joint_run[0].posterior
    mu = post["mu"].values
    expected = 100 * np.expm1(mu[:, :, 1:] - mu[:, :, :1])
    np.testing.assert_allclose(post["change_pct"].values, expected, rtol=1e-9, atol=1e-9)


def test_subject_deviation_shared_across_postures(joint_data):
    """Without ``--posture-deviation`` a subject's θ_{s,p} − μ_p is the same in every posture (the traced model)."""
    cfg = RunConfig(posture="all", init="prior", posture_deviation=False, **TINY)
    setup, _, _ = prepare_joint_sampler(joint_data[0], cfg, source="test", log=lambda s: None)
    tr = handlers.trace(handlers.seed(setup.model_fn, 2)).get_trace()
    dev = np.asarray(tr["theta"]["value"]) - np.asarray(tr["mu_posture"]["value"])[:, None, :]
    assert np.abs(dev[0]).max() > 0
    np.testing.assert_allclose(dev[1], dev[0], atol=1e-12)
    np.testing.assert_allclose(dev[2], dev[0], atol=1e-12)


@pytest.mark.parametrize("deviation", [False, True])
def test_joint_likelihood_is_sum_over_postures(joint_data, deviation):
    """log_lik_subject equals an independent per-posture Gaussian log-likelihood of the same θ (with
    ``--posture-deviation`` too, whose θ differs per posture)."""
    ds, _ = joint_data
    # no least squares: any parameter values will do; the thesis's likelihood, which the sum below writes out
    cfg = RunConfig(posture="all", init="prior", toe_resonance=False, am_discrepancy=False, discrepancy="none",
                    posture_deviation=deviation, **TINY)
    setup, postures, obs = prepare_joint_sampler(ds, cfg, source="test", log=lambda s: None)
    tr = handlers.trace(handlers.seed(setup.model_fn, 1)).get_trace()
    theta = np.asarray(tr["theta"]["value"])
    sigma_t = np.asarray(tr["sigma_t"]["value"])
    sigma_am = np.asarray(tr["sigma_am"]["value"])
    expected = np.zeros(len(obs[0].subjects))
    for p, (name, o) in enumerate(zip(postures, obs)):
        for s in range(len(o.subjects)):
            t, _ = response("fas8", theta[p, s], posture=name, body_mass=o.body_mass[s], freqs=o.freqs)
            _, am = response("fas8", theta[p, s], posture=name, body_mass=o.body_mass[s], freqs=o.freqs_am)
            r = o.t[s] - np.asarray(t)
            expected[s] += norm.logpdf(r.real, 0, sigma_t[p]).sum() + norm.logpdf(r.imag, 0, sigma_t[p]).sum()
            ra = o.am[s] - np.asarray(am)
            expected[s] += norm.logpdf(ra.real, 0, sigma_am[p]).sum() + norm.logpdf(ra.imag, 0, sigma_am[p]).sum()
    np.testing.assert_allclose(np.asarray(tr["log_lik_subject"]["value"]), expected, rtol=1e-9)


def test_summary_and_diagnostics(joint_run):
    idata, cfg = joint_run
    diag = diagnose(idata, cfg)
    text = format_summary(idata, diag)
    for p in POSTURES:
        assert f"-- posture {p} --" in text
    assert "% change vs neutral" in text
    rows = change_table(idata)
    assert len(rows) == 2 * 16
    assert all(0.0 <= r["p_increase"] <= 1.0 and r["q05_pct"] <= r["median_pct"] <= r["q95_pct"] for r in rows)


def test_joint_file_round_trip(joint_run, tmp_path):
    idata, _ = joint_run
    path = write_run(idata, tmp_path / "run_all.nc")
    back = az.from_netcdf(path)
    np.testing.assert_allclose(back.posterior["change_pct"].values, idata.posterior["change_pct"].values)
    assert back.posterior_predictive["t_cohort_mean_re"].dims[:3] == ("chain", "draw", "posture")


def test_single_posture_file_rejected(small_data_file, tmp_path, capsys):
    rc = main(["sample", "--data", str(small_data_file), "--posture", "all", "--chains", "1", "--warmup", "2",
               "--draws", "2", "--no-progress", "--out", str(tmp_path / "x.nc")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "--posture all needs at least two postures" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.nc").exists()


def test_joint_postures_orders_reference_first(joint_data):
    ds, _ = joint_data
    assert joint_postures(ds.sel(posture=["backward", "neutral"]), "x") == ("neutral", "backward")
    with pytest.raises(BayesfootError, match="at least two postures"):
        joint_postures(ds.sel(posture=["forward"]), "x")


def test_cli_sample_all_end_to_end(joint_cli_run_file):
    rc, text = cli_output(joint_cli_run_file)
    assert rc == 3  # a run this short fails the convergence checks: exit 3
    assert "% change vs neutral" in text and "SYNTHETIC" in text
    assert az.from_netcdf(joint_cli_run_file).posterior.attrs["posture"] == "all"


# --- --posture-deviation: each subject's values deviate per posture from its shared effect ---------------------

def test_posture_deviation_prior_integrates_the_shared_effect(joint_data):
    """Each subject's values x = θ(u) of its site u (shrinkage coordinates) have the density
    ∫ N(b; 0, τ) Π_p N(x_p − μ_p − b; 0, ω) db, the shared effect b integrated out (here by quadrature,
    independently of the model's rotation into the mean over postures and contrasts): the site's density less
    log |det ∂x/∂u|."""
    import jax.numpy as jnp

    from bayesfoot.inference.coordinates import posture_whitened_jacobian, theta_from_posture_whitened

    ds, _ = joint_data
    cfg = RunConfig(posture="all", init="prior", posture_deviation=True, **TINY)
    setup, postures, _ = prepare_joint_sampler(ds, cfg, source="test", log=lambda s: None)
    tr = handlers.trace(handlers.seed(setup.model_fn, 4)).get_trace()
    mu_p = np.asarray(tr["mu_posture"]["value"])[:, setup.varying]  # (n_post, V)
    tau, omega = (np.asarray(tr[k]["value"]) for k in ("tau_re", "omega_re"))
    sd, loc = setup.design_sd[setup.varying], setup.prior.loc[setup.varying]
    site = tr[subject_site(1)]
    u = np.asarray(site["value"])  # (V, n_post)
    assert u.shape == (len(setup.varying), len(postures))
    x = np.asarray(theta_from_posture_whitened(jnp.asarray(u), jnp.asarray(mu_p.T), jnp.asarray(tau),
                                               jnp.asarray(omega), jnp.asarray(sd), jnp.asarray(loc)))
    log_det = np.linalg.slogdet(posture_whitened_jacobian(tau, omega, sd, len(postures)))[1]
    got = np.asarray(site["fn"].log_prob(site["value"])).sum(axis=-1) - log_det
    for v in range(x.shape[0]):
        def integrand(b, v=v):
            return norm.pdf(b, 0, tau[v]) * np.prod(norm.pdf(x[v] - mu_p[:, v] - b, 0, omega[v]))
        scale = max(tau[v], omega[v])
        centre = float(np.mean(x[v] - mu_p[:, v]))
        value, _ = quad(integrand, centre - 12 * scale, centre + 12 * scale, points=[centre], limit=200)
        np.testing.assert_allclose(got[v], np.log(value), rtol=1e-6)
    theta = np.asarray(tr["theta"]["value"])
    assert setup.pairs  # the values are the additive pairs' values: θ = θ(x) (coordinates.theta_from_pair_values)
    np.testing.assert_allclose(theta[:, 1, setup.varying],
                               np.asarray(theta_from_pair_values(jnp.asarray(x.T), setup.pairs)))
    dev = theta - np.asarray(tr["mu_posture"]["value"])[:, None, :]
    assert np.abs(dev[1] - dev[0])[:, setup.varying].min() > 0  # no longer shared exactly


def test_joint_shrinkage_reference_is_each_postures_fits_median():
    """In the joint model each informed parameter's reference has one value per posture: the median over
    subjects of that posture's least-squares site values (pair values with that posture's a); the others',
    and every reference without fits, the prior's centre; with one shared site, the reference posture's."""
    from types import SimpleNamespace

    from bayesfoot.inference.coordinates import pair_values_from_theta
    from bayesfoot.inference.start import fitted_whitening

    rng = np.random.default_rng(1)
    varying, prior_loc = np.array([0, 2, 3]), rng.normal(size=4)
    sd = np.array([0.02, 0.25, 0.05, 0.28])  # informed (design sd < 0.3/√2): the first and third
    pairs = [((0, 1, np.log(a)),) for a in (0.5, 0.8, 1.2)]
    theta = rng.normal(size=(3, 5, 4))  # (n_post, S, P)
    lsq = [SimpleNamespace(subjects=[SimpleNamespace(theta=t) for t in post]) for post in theta]
    whiten = fitted_whitening(sd, 0.3, varying, prior_loc, lsq, pairs, per_posture=True)
    np.testing.assert_allclose(whiten.sd, sd[varying])
    assert whiten.loc.shape == (3, 3)
    for p in range(3):
        values = pair_values_from_theta(theta[p][:, varying], pairs[p])
        np.testing.assert_allclose(whiten.loc[:2, p], np.median(values, axis=0)[:2], rtol=1e-12)
    np.testing.assert_allclose(whiten.loc[2], prior_loc[3])
    assert not np.allclose(whiten.loc[:, 0], whiten.loc[:, 1])
    no_fits = fitted_whitening(sd, 0.3, varying, prior_loc, [], pairs, per_posture=True)
    np.testing.assert_allclose(no_fits.loc, prior_loc[varying])
    shared = fitted_whitening(sd, 0.3, varying, prior_loc, lsq, pairs)
    np.testing.assert_allclose(shared.loc, whiten.loc[:, 0])


def test_posture_deviation_start_recovers_omega():
    rng = np.random.default_rng(0)
    n_post, n_sub, n_par = 3, 400, 4
    mu = rng.normal(size=(n_post, 1, n_par))
    omega = np.array([0.02, 0.05, 0.1, 0.0])
    theta = mu + 0.2 * rng.normal(size=(1, n_sub, n_par)) + omega * rng.normal(size=(n_post, n_sub, n_par))
    varying = np.array([0, 1, 2, 3])
    start = posture_deviation_start(theta, varying)
    np.testing.assert_allclose(start["omega_re"][:3], omega[:3], rtol=0.1)
    assert start["omega_re"][3] == 0.01  # floored off the boundary
    np.testing.assert_allclose(start[subject_site(7)], theta[:, 7, :].T)


def test_posture_deviation_inverse_mass_is_the_inverse_hessian_of_the_subject_density():
    """Each subject's block is the inverse of the Hessian of −log density of its (V, n_post) site: the prior
    MVN(μ_v, τ_v²J + ω_v²I) over postures per parameter, plus each posture's quadratic misfit with information F_p."""
    import jax
    import jax.numpy as jnp
    from jax.scipy.stats import multivariate_normal

    from bayesfoot.inference.priors import population_prior

    rng = np.random.default_rng(1)
    n_post, n_sub, n_par = 3, 2, 16
    varying = np.array([0, 3, 5])
    root = rng.normal(size=(n_post, n_sub, n_par, n_par))
    fisher = np.einsum("psij,pskj->psik", root, root) + np.eye(n_par)
    init = {"tau_re": np.array([0.3, 0.1, 0.2]), "omega_re": np.array([0.05, 0.02, 0.1]),
            "sigma_t": np.full((n_post, 5), 0.02), "delta": np.zeros((n_post - 1, n_par))}
    prior = population_prior("fas8", "neutral", 10.0, 0.5)
    out = posture_deviation_inverse_mass(fisher, init, varying, prior, n_obs=100)
    tau, omega = jnp.asarray(init["tau_re"]), jnp.asarray(init["omega_re"])
    cov = tau[:, None, None] ** 2 + omega[:, None, None] ** 2 * jnp.eye(n_post)
    for s in range(n_sub):
        f_vv = jnp.asarray(fisher[:, s][:, varying][:, :, varying])

        def neg_log_density(flat, f_vv=f_vv):
            x = flat.reshape(len(varying), n_post)  # the site's layout, as NumPyro flattens it
            prior_part = -multivariate_normal.logpdf(x, jnp.zeros(n_post), cov).sum()
            return prior_part + 0.5 * jnp.einsum("pi,pij,pj->", x.T, f_vv, x.T)

        hess = jax.hessian(neg_log_density)(jnp.zeros(len(varying) * n_post))
        np.testing.assert_allclose(out[(subject_site(s),)], np.linalg.inv(np.asarray(hess)), rtol=1e-9, atol=1e-12)
    assert any("omega_re" in k for k in out)  # ω joins the population block


def test_whitened_posture_deviation_inverse_mass_is_the_inverse_hessian_in_shrinkage_coordinates():
    """With the sites in shrinkage coordinates u each block is the inverse Hessian over u of −log p(u) plus each
    posture's quadratic misfit of θ(u) (differentiated through the model's own maps), and the start's sites map
    back to the values they were made from."""
    import jax
    import jax.numpy as jnp

    from bayesfoot.inference.coordinates import Whitening, posture_whitened_prior, theta_from_posture_whitened
    from bayesfoot.inference.joint import whitened_posture_start
    from bayesfoot.inference.priors import population_prior

    rng = np.random.default_rng(2)
    n_post, n_sub, n_par = 3, 2, 16
    varying = np.array([0, 3, 5])
    root = rng.normal(size=(n_post, n_sub, n_par, n_par))
    fisher = np.einsum("psij,pskj->psik", root, root) + np.eye(n_par)
    prior = population_prior("fas8", "neutral", 10.0, 0.5)
    init = {"mu": prior.loc + 0.1, "tau_re": np.array([0.3, 0.1, 0.2]), "omega_re": np.array([0.05, 0.02, 0.1]),
            "sigma_t": np.full((n_post, 5), 0.02), "delta": rng.normal(scale=0.1, size=(n_post - 1, n_par))}
    values = rng.normal(size=(n_sub, len(varying), n_post))
    init |= {subject_site(s): values[s] for s in range(n_sub)}
    whiten = Whitening(np.array([0.02, 0.3, 0.1]), prior.loc[varying])
    out = posture_deviation_inverse_mass(fisher, init, varying, prior, n_obs=100, whiten=whiten)
    mu_v = jnp.asarray((init["mu"] + np.vstack([np.zeros(n_par), init["delta"]]))[:, varying].T)
    args = (mu_v, jnp.asarray(init["tau_re"]), jnp.asarray(init["omega_re"]), jnp.asarray(whiten.sd),
            jnp.asarray(whiten.loc))
    start = whitened_posture_start(init, varying, n_sub, whiten)
    for s in range(n_sub):
        np.testing.assert_allclose(np.asarray(theta_from_posture_whitened(jnp.asarray(start[subject_site(s)]),
                                                                          *args)), values[s], atol=1e-10)
        f_vv = jnp.asarray(fisher[:, s][:, varying][:, :, varying])

        def neg_log_density(flat, f_vv=f_vv):
            u = flat.reshape(len(varying), n_post)
            x = theta_from_posture_whitened(u, *args)
            return -posture_whitened_prior(*args).log_prob(u).sum() + 0.5 * jnp.einsum("pi,pij,pj->", x.T, f_vv, x.T)

        hess = jax.hessian(neg_log_density)(jnp.zeros(len(varying) * n_post))
        np.testing.assert_allclose(out[(subject_site(s),)], np.linalg.inv(np.asarray(hess)), rtol=1e-8, atol=1e-12)


def test_posture_deviation_inverse_mass_gives_the_offsets_their_variance_given_the_subjects():
    """A varying parameter's δ_p starts at its variance given every subject's values, μ free: the inverse of the
    Hessian of −Σ_s log MVN(θ_s; μ + (0, δ), τ²J + ω²I) over (μ, δ), here 2ω²/S. A pooled one's at twice μ's."""
    import jax
    import jax.numpy as jnp
    from jax.scipy.stats import multivariate_normal

    from bayesfoot.inference.priors import population_prior
    from bayesfoot.inference.sampling import POPULATION_BLOCK

    n_post, n_sub, n_par = 3, 5, 16
    varying = np.array([0, 3, 5])
    fisher = np.broadcast_to(np.eye(n_par), (n_post, n_sub, n_par, n_par))
    init = {"tau_re": np.array([0.3, 0.1, 0.2]), "omega_re": np.array([0.05, 0.02, 0.1]),
            "sigma_t": np.full((n_post, 5), 0.02), "delta": np.zeros((n_post - 1, n_par))}
    prior = population_prior("fas8", "neutral", 10.0, 0.5)
    out = posture_deviation_inverse_mass(fisher, init, varying, prior, n_obs=100)
    key = next(k for k in out if "delta" in k)
    sizes = {"mu": n_par} | {k: np.size(init[k]) for k in key if k in init}
    start = sum(sizes[k] for k in key[:key.index("delta")])
    var_delta = np.asarray(out[key])[start:start + sizes["delta"]].reshape(n_post - 1, n_par)
    for v, (tau, omega) in enumerate(zip(init["tau_re"], init["omega_re"])):
        cov = tau**2 + omega**2 * jnp.eye(n_post)
        theta = jnp.zeros((n_sub, n_post))  # the Hessian of a Gaussian does not depend on where it is taken

        def neg_log_density(x, cov=cov, theta=theta):  # x = (μ, δ_1, δ_2)
            mean = x[0] + jnp.concatenate([jnp.zeros(1), x[1:]])
            return -multivariate_normal.logpdf(theta, mean, cov).sum()

        expected = np.diag(np.linalg.inv(np.asarray(jax.hessian(neg_log_density)(jnp.zeros(n_post)))))[1:]
        np.testing.assert_allclose(var_delta[:, varying[v]], expected, rtol=1e-9)
        np.testing.assert_allclose(expected, 2 * omega**2 / n_sub, rtol=1e-9)
    pooled = np.setdiff1d(np.arange(n_par), varying)
    expected_pooled = 2.0 / (n_sub * n_post + prior.scale[pooled] ** -2)  # twice 1 / (Σ F_jj + prior precision)
    np.testing.assert_allclose(var_delta[:, pooled], np.broadcast_to(expected_pooled, (n_post - 1, len(pooled))),
                               rtol=1e-12)
    assert key[:3] == POPULATION_BLOCK


def test_new_subject_spread_adds_the_posture_deviation():
    tau, omega = np.array([[0.3, 0.0]]), np.array([[0.4, 0.0]])
    np.testing.assert_allclose(new_subject_spread(tau, omega), [[0.5, 0.0]])
    assert new_subject_spread(tau) is tau


@pytest.mark.parametrize(("toml", "expected"), [("", True), ("[model]\nposture_deviation = true", True),
                                              ("[model]\nposture_deviation = false", False)])
def test_cli_posture_deviation_option(toml, expected):
    assert sample_config("--posture", "all", toml=toml).posture_deviation is expected


@pytest.mark.parametrize(("options", "message"), [
    (dict(posture="backward"), "posture_deviation is available for posture all"),
])
def test_posture_deviation_config_errors(options, message):
    with pytest.raises(BayesfootError, match=message):
        RunConfig(posture_deviation=True, **options)


def test_cli_sample_all_posture_deviation(joint_run, joint_cli_run_file):
    """``--posture-deviation`` end to end (the shared run, with dense subject blocks): ω in the file and the
    summary, θ no longer shared exactly."""
    idata, cfg = joint_run
    assert cfg.posture_deviation and cfg.dense_mass
    out = joint_cli_run_file
    post = idata.posterior
    assert post["omega"].dims == ("chain", "draw", "parameter")
    varying = post["tau"].max(("chain", "draw")).values > 0
    assert np.all(post["omega"].min(("chain", "draw")).values[varying] > 0)
    dev = post["theta"] - post["mu"]
    assert float(np.abs(dev.sel(posture="forward") - dev.sel(posture="neutral")).max()) > 0
    assert "omega" in format_summary(idata, diagnose(idata, cfg))
    # an insole design's new subject in one posture spreads by both: √(τ² + ω²)
    run = load_run_posterior(out, posture="forward", accept_failed_run=True)  # a tiny run: not converged
    expected = np.sqrt(post["tau"] ** 2 + post["omega"] ** 2).stack(s=("chain", "draw")).transpose("s", ...)
    np.testing.assert_allclose(run.tau[:, : post.sizes["parameter"]], expected.values)  # then the toe factor's
