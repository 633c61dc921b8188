"""The random-effect layout: every parameter varies, centring fixed by the design (bayesfoot.inference.layout)."""

import numpy as np
import pytest

from bayesfoot.errors import BayesfootError
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.layout import (
    NOMINAL_NOISE_SD,
    TAU_RANGE_QUANTILES,
    additive_pairs,
    centring_by_design,
    design_body_mass_kg,
    design_jacobian,
    design_subject_sd,
    noise_rows,
    pooled_mask,
    random_effect_layout,
    varying_pairs,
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
    """θ = μ + τ^(1−c)(θ̃ − cμ) with θ̃ ~ N(cμ, τ^c) is N(μ, τ) for every c."""
    from bayesfoot.inference.coordinates import tilde_from_theta

    rng = np.random.default_rng(1)
    mu, tau = 1.3, 0.2
    for c in (0.0, 0.35, 1.0):
        tilde = c * mu + tau**c * rng.standard_normal(200_000)
        theta = mu + tau ** (1 - c) * (tilde - c * mu)
        assert abs(theta.mean() - mu) < 0.003 and abs(theta.std() - tau) < 0.002
        np.testing.assert_allclose(np.asarray(tilde_from_theta(theta, mu, tau, c)), tilde, atol=1e-9)


def test_centring_balances_the_funnels_over_the_tau_range():
    """c is the mean of τ²/(τ² + sd²) over log τ between the τ prior's 5 % and 95 % quantiles (quadrature here),
    so θ̃'s conditional sd s(τ)·τ^(c−1), s = (τ⁻² + sd⁻²)^(−½), is the same at both quantiles; 1 where sd → 0,
    0 where sd → ∞."""
    import scipy.stats

    tau_scale = 0.3
    lo, hi = scipy.stats.halfnorm.ppf(TAU_RANGE_QUANTILES, scale=tau_scale)
    log_tau = np.linspace(np.log(lo), np.log(hi), 20_001)
    sd = np.array([0.003, 0.05, 0.3, 2.0])
    c = centring_by_design(sd, tau_scale)
    c_star = np.exp(2 * log_tau)[:, None] / (np.exp(2 * log_tau)[:, None] + sd**2)
    np.testing.assert_allclose(c, np.trapezoid(c_star, log_tau, axis=0) / (log_tau[-1] - log_tau[0]), atol=1e-8)
    cond_sd = (np.array([lo, hi])[:, None] ** -2.0 + sd**-2.0) ** -0.5 * np.array([lo, hi])[:, None] ** (c - 1)
    np.testing.assert_allclose(cond_sd[0], cond_sd[1], rtol=1e-9)
    np.testing.assert_allclose(centring_by_design(np.array([1e-9, 1e9]), tau_scale), [1.0, 0.0], atol=1e-9)


def test_pool_names_must_be_model_parameters():
    names = get_model("fas8").param_names
    assert pooled_mask(names, ("k_c",)).tolist() == [n == "k_c" for n in names]
    with pytest.raises(BayesfootError, match="--pool: unknown parameter k_z"):
        pooled_mask(names, ("k_z",))
    with pytest.raises(BayesfootError, match="pooled names a parameter twice"):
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
    assert c[m.param_index("k_heel_pad")] > 0.9
    weakest = {m.param_names[j] for j in np.argsort(c)[:4]}
    assert weakest == {"k_c", "k_d", "k_g", "c_f"}, weakest
    assert np.all(np.sort(c)[:4] < 0.4) and np.all(np.sort(c)[4:] > 0.6) and c.min() > 0.15


def test_the_design_information_weights_each_row_by_its_noise():
    """noise_rows puts each area's σ_t on its transmissibility rows (frequency-major, real then imaginary) and σ_am
    on the apparent mass's: the design sd equals the information summed area by area, computed here; less noise
    centres every parameter more."""
    m = get_model("fas8")
    freqs_am = np.arange(0.5, 20.01, 0.5)
    mask = np.array([1.0, 1.0, 0.0, 1.0, 1.0])
    sigma_t, sigma_am = np.array([0.01, 0.02, 9.0, 0.04, 0.005]), 0.07
    jac = design_jacobian("fas8", "backward", FREQS, freqs_am, mask)
    n_t = len(FREQS) * 4
    part = len(jac) // 2
    info = np.eye(m.n_params) / 0.3**2
    for rows in (slice(0, part), slice(part, 2 * part)):
        j = jac[rows]
        for k, a in enumerate(np.flatnonzero(mask)):
            ja = j[:n_t][k::4]
            info += ja.T @ ja / sigma_t[a] ** 2
        info += j[n_t:].T @ j[n_t:] / sigma_am**2
    rows = noise_rows(sigma_t, len(FREQS), mask, sigma_am, len(freqs_am))
    got = design_subject_sd("fas8", "backward", FREQS, freqs_am, mask, 0.3, rows)
    np.testing.assert_allclose(got, np.sqrt(np.diag(np.linalg.inv(info))), rtol=1e-9)
    c_quiet, c_noisy = (centring_by_design(design_subject_sd("fas8", "backward", FREQS, freqs_am, mask, 0.3, sd), 0.3)
                        for sd in (0.005, 0.03))
    assert np.all(c_quiet >= c_noisy) and np.all(c_quiet[c_noisy > 0.6] > 0.9)


def test_two_cohorts_on_one_design_get_one_layout(dataset_factory):
    """The varying parameters and the additive pairs depend on the design (frequencies, areas, apparent mass), not
    on the cohort; the centring also on the noise level alone: two cohorts with different values and one noise
    level get one layout, and a noisier cohort is centred less."""
    from bayesfoot.inference.lsq import fit_lsq
    from bayesfoot.inference.start import run_layout

    m = get_model("fas8")
    cfg = RunConfig()
    layouts = []
    for seed, noise in ((0, 0.01), (7, 0.01), (7, 0.05)):
        ds, truth = dataset_factory(n_subjects=3, noise=noise, seed=seed)
        obs = observations_from_dataset(ds, "backward", cfg.band_hz, m.outputs, stride=cfg.frequency_stride)
        mask = fitted_area_mask(obs.areas, ())
        lsq = fit_lsq(obs, cfg.model, cfg.posture, area_mask=mask)
        layouts.append(run_layout(obs, cfg, mask, use_am=True, lsq=lsq))
    assert not np.allclose(*[dataset_factory(n_subjects=3, seed=s)[1] for s in (0, 7)])
    same, other, noisy = layouts
    np.testing.assert_array_equal(same.varying, np.arange(m.n_params))
    assert len(same.pairs[0]) == 2
    assert same.pairs == other.pairs == noisy.pairs
    np.testing.assert_array_equal(same.varying, noisy.varying)
    np.testing.assert_allclose(same.centring, other.centring, atol=0.02)
    assert np.all(noisy.centring <= same.centring + 1e-9) and np.any(noisy.centring < same.centring - 0.05)


def test_additive_pairs_are_the_sole_pads():
    """On the backward design the forefoot and toe pads' springs, and their dampers, act as one element each: the
    stronger of each pair first, a close to 1 (both pads carry the plate's motion to the forefoot)."""
    m = get_model("fas8")
    names = m.param_names
    jac = design_jacobian("fas8", "backward", FREQS, np.zeros(0), np.ones(5))
    pairs = additive_pairs(jac, m.default_log_params("backward"), names)
    assert {(names[i], names[j]) for i, j, _ in pairs} == {("k_f", "k_g"), ("c_g", "c_f")}
    assert all(0.5 < np.exp(log_a) < 1.5 for _, _, log_a in pairs)
    pooled = np.array([n != "c_f" for n in names])  # c_f pooled: its pair goes, the springs' stays
    varying = np.flatnonzero(pooled)
    assert [(varying[i], varying[j]) for i, j, _ in varying_pairs(pairs, varying)] == [
        (names.index("k_f"), names.index("k_g"))]


def test_additive_pairs_rule():
    """Collinear natural-unit columns of one kind pair with a = their ratio; opposite effects, two kinds, or
    a cosine below the threshold do not."""
    rng = np.random.default_rng(3)
    base, other = rng.standard_normal(40), rng.standard_normal(40)
    log_params = np.log([2.0, 1.0, 7.0, 3.0])  # |J_0| = 2|n_0| > |J_1| ≈ 0.4|n_0|: 0 is the stronger
    nat = np.column_stack([base, 0.4 * base + 0.05 * other, -base, base])  # n_1 ≈ 0.4 n_0, n_2 = −n_0
    jac = nat * np.exp(log_params)
    pairs = additive_pairs(jac, log_params, ("k_a", "k_b", "k_c", "c_a"))
    assert len(pairs) == 1 and pairs[0][:2] == (0, 1)
    np.testing.assert_allclose(np.exp(pairs[0][2]), (nat[:, 1] @ nat[:, 0]) / (nat[:, 0] @ nat[:, 0]))
    assert additive_pairs(jac, log_params, ("k_a", "k_b", "k_c", "c_a"), min_cosine=0.999) == ()


def test_pair_values_map():
    """θ(v) is one-to-one, keeps the weaker element's value, and e^(v_i) = e^(θ_i) + a·e^(θ_j) to second order in
    its share; its log-Jacobian is what the model adds."""
    import jax
    import jax.numpy as jnp

    from bayesfoot.inference.coordinates import (
        pair_jacobian,
        pair_log_jacobian,
        pair_values_from_theta,
        theta_from_pair_values,
    )

    pairs = ((2, 0, float(np.log(0.8))),)
    v = np.random.default_rng(5).normal(scale=2.0, size=(6, 3))
    theta = np.asarray(theta_from_pair_values(jnp.asarray(v), pairs))
    np.testing.assert_allclose(pair_values_from_theta(theta, pairs), v, atol=1e-10)
    np.testing.assert_array_equal(theta[:, :2], v[:, :2])
    for share in (1e-2, 1e-3):  # the sum's error falls as the square of the weaker element's share
        v_small = np.array([np.log(share / 0.8), 0.0, 0.0])
        t = np.asarray(theta_from_pair_values(jnp.asarray(v_small), pairs))
        assert abs(np.exp(t[2]) + 0.8 * np.exp(t[0]) - 1.0) < share**2
    for row in v:
        jac = jax.jacfwd(lambda x: theta_from_pair_values(x, pairs))(jnp.asarray(row))
        np.testing.assert_allclose(pair_jacobian(row, pairs), np.asarray(jac), rtol=1e-12, atol=1e-15)
        sign, logdet = jnp.linalg.slogdet(jac)
        assert sign == 1
        np.testing.assert_allclose(float(logdet), float(pair_log_jacobian(jnp.asarray(row), pairs)), rtol=1e-12)


def test_pairs_leave_the_model_unchanged(small_dataset):
    """The same θ, μ, τ and noise scales have the same density with and without the additive pairs, up to the
    change of coordinates: log p_pairs(θ̃′) − log p_plain(θ̃) = Σ_s log |∂θ_s/∂v_s|."""
    import jax.numpy as jnp
    from numpyro import handlers
    from numpyro.infer.util import log_density

    from bayesfoot.inference.coordinates import pair_log_jacobian, theta_from_whitened, whitened_from_theta
    from bayesfoot.inference.hierarchical import make_numpyro_model, subject_site
    from bayesfoot.inference.run import prepare_sampler

    ds, _ = small_dataset
    cfg = RunConfig(chains=1, warmup=5, draws=5)
    setup = prepare_sampler(ds, cfg, source="test", log=lambda s: None)
    pairs = setup.inputs.pairs
    assert len(pairs) == 2
    init = {k: jnp.asarray(v) for k, v in setup.init.items()}
    init["tau_re"] = init["tau_re"] * 1.7  # away from the start's own τ, so the prior terms differ
    trace = handlers.trace(handlers.substitute(setup.model_fn, init)).get_trace()
    theta = np.asarray(trace["theta"]["value"])
    plain = make_numpyro_model(get_model("fas8").response_function("backward"), setup.prior,
                               setup.inputs._replace(pairs=()), cfg.model_options())
    mu, tau, (sd, loc) = np.asarray(init["mu"])[setup.varying], np.asarray(init["tau_re"]), setup.inputs.whiten
    plain_init = dict(init)
    values = []
    for s in range(theta.shape[0]):
        plain_init[subject_site(s)] = jnp.asarray(whitened_from_theta(theta[s, setup.varying], mu, tau, sd, loc))
        values.append(np.asarray(theta_from_whitened(np.asarray(init[subject_site(s)]), mu, tau, sd, loc)))
    lp_pairs, _ = log_density(setup.model_fn, (), {}, init)
    lp_plain, _ = log_density(plain, (), {}, plain_init)
    jac = float(jnp.sum(pair_log_jacobian(jnp.asarray(np.array(values)), pairs)))
    assert abs(jac) > 1e-4
    np.testing.assert_allclose(float(lp_pairs) - float(lp_plain), jac, rtol=1e-8, atol=1e-8)


def test_shrinkage_coordinates_keep_the_subject_distribution():
    """u ~ N(c*(μ − loc)/s, τ/s) and θ = μ + s·u − c*(μ − loc) give θ ~ N(μ, τ) for any design sd; the maps are
    inverse; u is the non-centred (θ − μ)/τ as τ → 0 and the centred (θ − loc)/sd as τ ≫ sd."""
    from bayesfoot.inference.coordinates import theta_from_whitened, whitened_from_theta, whitened_prior

    rng = np.random.default_rng(5)
    mu, loc = 1.3, 0.9
    for tau, sd in ((0.2, 0.01), (0.05, 0.3), (0.3, 0.3)):
        prior = whitened_prior(mu, tau, sd, loc)
        u = float(prior.loc) + float(prior.scale) * rng.standard_normal(200_000)
        theta = np.asarray(theta_from_whitened(u, mu, tau, sd, loc))
        assert abs(theta.mean() - mu) < 0.003 and abs(theta.std() / tau - 1) < 0.01
        np.testing.assert_allclose(np.asarray(whitened_from_theta(theta, mu, tau, sd, loc)), u, atol=1e-9)
    theta = np.array([1.0, 1.6])
    np.testing.assert_allclose(whitened_from_theta(theta, mu, 1e-6, 0.1, loc), (theta - mu) / 1e-6, rtol=1e-6)
    np.testing.assert_allclose(whitened_from_theta(theta, mu, 1e3, 0.1, loc), (theta - loc) / 0.1, rtol=1e-6)


def test_shrinkage_coordinates_whiten_the_normal_hierarchy():
    """With one subject's data worth N(θ̂, sd²), θ given (μ, τ) is N(c*θ̂ + (1 − c*)μ, s²); in u that is
    N(c*(θ̂ − loc)/s, 1) at every τ and μ: no funnel in τ and no coupling to μ. Centred or non-centred, θ̃'s sd
    s·τ^(c−1) changes more than fivefold between these τ."""
    from bayesfoot.inference.coordinates import shrinkage, whitened_from_theta

    sd, loc, theta_hat = 0.05, 0.0, 0.4
    for tau in (0.002, 0.05, 0.6):
        s, c = shrinkage(tau, sd)
        for mu in (-0.5, 0.0, 0.7):
            mean = c * theta_hat + (1 - c) * mu
            lo, hi = (whitened_from_theta(x, mu, tau, sd, loc) for x in (mean - s, mean + s))
            np.testing.assert_allclose((hi - lo) / 2, 1.0, rtol=1e-12)
            np.testing.assert_allclose((hi + lo) / 2, c * (theta_hat - loc) / s, rtol=1e-10, atol=1e-12)
    for c_fixed in (0.0, 1.0):
        small, large = (shrinkage(t, sd)[0] * t ** (c_fixed - 1) for t in (0.002, 0.6))
        assert not 0.2 < small / large < 5


def test_the_starting_mass_is_the_normal_hierarchys_posterior_in_shrinkage_coordinates():
    """For information F = diag(sd⁻²) (the design's) the subject blocks of the starting inverse mass are the
    identity in u at the start's τ."""
    from bayesfoot.inference.coordinates import Whitening
    from bayesfoot.inference.hierarchical import subject_site
    from bayesfoot.inference.priors import population_prior
    from bayesfoot.inference.start import initial_inverse_mass

    prior = population_prior("fas8", "backward", 3.0, 0.3)
    sd = np.linspace(0.01, 0.4, 16)
    init = {"mu": prior.loc.copy(), "tau_re": np.full(16, 0.15), "sigma_t": np.full(5, 0.02)}
    for s in range(3):
        init[subject_site(s)] = np.zeros(16)
    fisher = np.broadcast_to(np.diag(sd**-2.0), (3, 16, 16))
    inv = initial_inverse_mass(fisher, init, np.arange(16), np.ones(16), prior, n_obs=100,
                               whiten=Whitening(sd, prior.loc))
    blocks = [v for k, v in inv.items() if k[0].startswith(subject_site(0)[:-1])]
    assert len(blocks) == 3
    for b in blocks:
        np.testing.assert_allclose(b, np.eye(16), atol=1e-10)


def test_the_design_information_leaves_out_what_the_gain_error_takes():
    """With the gain error integrated out, the design sd is that of Jᵀ Σ⁻¹ J with Σ the residual covariance
    built here from the complex one: per area C = g²(T Tᴴ + (x⊙T)(x⊙T)ᴴ), so that its real and imaginary parts have
    ½[[Re C, −Im C], [Im C, Re C]], plus diag(σ²); it never narrows a parameter, and g → 0 gives the white one."""
    from bayesfoot.inference.layout import design_response, design_sd_from_jacobian, gain_directions

    m = get_model("fas8")
    mask = np.array([1.0, 1.0, 0.0, 1.0, 1.0])
    fitted = np.flatnonzero(mask)
    sigma_t, g = np.array([0.01, 0.02, 9.0, 0.04, 0.005]), 0.05
    x_out, jac = design_response("fas8", "backward", FREQS, np.zeros(0), mask)
    t, _ = m.response_function("backward")(m.default_log_params("backward"), design_body_mass_kg(), FREQS)
    t = np.asarray(t)[:, fitted]  # (F, 4)
    n = t.size
    np.testing.assert_allclose(x_out[:n] + 1j * x_out[n:], t.ravel(), rtol=1e-12)
    x = (FREQS - FREQS.mean()) / np.ptp(FREQS)
    cov_c = np.zeros((n, n), complex)
    for k in range(len(fitted)):
        idx = np.arange(k, n, len(fitted))
        for u in (t[:, k], x * t[:, k]):
            cov_c[np.ix_(idx, idx)] += g**2 * np.outer(u, u.conj())
    rows = noise_rows(sigma_t, len(FREQS), mask)
    cov = 0.5 * np.block([[cov_c.real, -cov_c.imag], [cov_c.imag, cov_c.real]]) + np.diag(rows**2)
    info = jac.T @ np.linalg.solve(cov, jac) + np.eye(m.n_params) / 0.3**2
    gain = gain_directions(x_out, FREQS, len(fitted))
    got = design_sd_from_jacobian(jac, 0.3, rows, gain, g)
    np.testing.assert_allclose(got, np.sqrt(np.diag(np.linalg.inv(info))), rtol=1e-8)
    white = design_sd_from_jacobian(jac, 0.3, rows)
    assert np.all(got >= white * (1 - 1e-12)) and np.any(got > 1.5 * white)
    np.testing.assert_allclose(design_sd_from_jacobian(jac, 0.3, rows, gain, 1e-9), white, rtol=1e-9)


def test_the_shrinkage_reference_is_the_fits_median_where_one_subject_informs(small_dataset):
    """The sites' shrinkage coordinates are measured from the median over subjects of the least-squares fits'
    site values (the additive pairs' values where paired) for the parameters one subject's data inform, from
    the prior's centre for the others and without fits."""
    from bayesfoot.inference.coordinates import pair_values_from_theta
    from bayesfoot.inference.layout import subject_informed
    from bayesfoot.inference.run import prepare_sampler

    ds, _ = small_dataset
    setup = prepare_sampler(ds, RunConfig(chains=1, warmup=5, draws=5), source="test", log=lambda s: None)
    fitted = pair_values_from_theta(np.array([f.theta for f in setup.lsq.subjects])[:, setup.varying], setup.pairs)
    informed = subject_informed(setup.design_sd, RunConfig().tau_scale)[setup.varying]
    assert informed.any() and not informed.all()
    prior = setup.prior.loc[setup.varying]
    np.testing.assert_allclose(setup.inputs.whiten.loc, np.where(informed, np.median(fitted, axis=0), prior),
                               rtol=1e-12)
    assert np.abs(setup.inputs.whiten.loc - prior).max() > 0.05
    no_fits = prepare_sampler(ds, RunConfig(chains=1, warmup=5, draws=5, init="prior"), source="test",
                              log=lambda s: None)
    np.testing.assert_allclose(no_fits.inputs.whiten.loc, prior)


def test_subject_informed_is_a_data_only_sd_below_the_tau_scale():
    """design sd < s/√2 ⇔ √((F + P_j)⁻¹)_jj < s, with P_j the prior precision s⁻² on every parameter but j
    (computed directly): the parameter's own prior left out of the design sd."""
    from bayesfoot.inference.layout import design_sd_from_jacobian, subject_informed

    rng = np.random.default_rng(2)
    s = 0.3
    jac = rng.normal(size=(40, 5)) * np.array([30.0, 3.0, 0.5, 0.06, 0.0])
    jac[:, 2] += 0.9 * jac[:, 1] / 3.0  # correlated with the second
    sd = design_sd_from_jacobian(jac, s, noise_sd=0.02)
    info = (jac / 0.02).T @ (jac / 0.02)
    data_only = []
    for j in range(5):
        prior = np.eye(5) / s**2
        prior[j, j] = 0.0
        data_only.append(np.sqrt(np.linalg.inv(info + prior)[j, j]) if j < 4 else np.inf)
    np.testing.assert_array_equal(subject_informed(sd, s), np.array(data_only) < s)
    assert subject_informed(sd, s).any() and not subject_informed(sd, s).all()
