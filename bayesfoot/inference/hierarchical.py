"""The hierarchical NumPyro model: population μ, τ; subject effects in shrinkage coordinates; likelihood.

θ_s ~ N(μ, τ) for every parameter but those the user pools (one value for all subjects). Each subject's varying
parameters are sampled as u ~ N(c*(μ − loc)/s, τ/s), θ = μ + s·u − c*·(μ − loc), with s = (τ⁻² + sd⁻²)^(−½) and
c* = τ²/(τ² + sd²) functions of τ and of one subject's design sd (:mod:`.layout`), loc the least-squares fits'
median where one subject's data inform the parameter, else the prior's centre (:func:`.coordinates.site_reference`)
(:func:`theta_from_whitened`): θ ~ N(μ, τ) exactly for every sd; in the normal hierarchy u given τ has unit sd and
does not move with μ. The joint model's posture deviations use the same map on each subject's values rotated into
their mean over postures and contrasts (:func:`theta_from_posture_whitened`). A fixed partial centring c ∈ [0, 1],
θ̃ ~ N(c·μ, τ^c), θ = μ + τ^(1−c)·(θ̃ − c·μ), remains for tests. Each subject's site is
its own, so NUTS can adapt a dense mass block per subject (``dense_mass``).

Where the data give the H1 estimator's kernel moments and ``frf_correction`` is on, the model's
transmissibility is evaluated at the stencil's nodes and turned into what the estimator measures at the
fitted frequencies (:func:`estimator_nodes`, ``ModelInputs.t_stencil``).
Transmissibility residuals (real and imaginary parts) have one noise scale per area; the
apparent mass is compared per subject when measured per subject, otherwise the
cohort-mean curve is compared with the mean of the subjects' predicted curves.
With ``toe_resonance`` the toes' model response is multiplied by a soft-tissue
factor whose f_r and ζ are population-level sites (with ``toe_resonance_per_subject``,
each subject's own, log-normal about them). With ``am_discrepancy`` the
apparent mass is the model's times a smooth shared factor 1 + δ(f)
(:mod:`.am_discrepancy`). The per-subject
log-likelihood is recorded for PSIS-LOO.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import am_discrepancy
from bayesfoot.inference.config import GAIN_PRIOR_SCALE, ModelOptions, RunConfig
from bayesfoot.inference.coordinates import (
    Whitening,
    pair_log_jacobian,
    posture_offsets,
    posture_shear_shift,
    posture_whitened_prior,
    shear_shift,
    split_site_units,
    stack_posture_pairs,
    theta_from_pair_values,
    theta_from_posture_whitened,
    theta_from_whitened,
    whitened_prior,
)
from bayesfoot.inference.likelihood import am_loglik, gain_marginal_loglik, residual_loglik, through_estimator
from bayesfoot.inference.observations import Observations, band_regressor, fitted_area_mask, frf_stencil
from bayesfoot.inference.priors import PopulationPrior, toe_resonance_prior, toe_spread_prior
from bayesfoot.models.soft_tissue import with_soft_tissue


class ModelInputs(NamedTuple):
    """Arrays the model closes over (built once per run)."""

    freqs_all: jnp.ndarray  # the transmissibility's model frequencies, then the apparent mass's [Hz]
    n_t: int  # how many of freqs_all are the transmissibility's (E with t_stencil, else F)
    t_obs: jnp.ndarray  # (S, F, A) complex
    am_obs: jnp.ndarray | None
    body_mass: jnp.ndarray  # (S,)
    centred: jnp.ndarray  # (V,) 1.0 centred, 0.0 non-centred, for the subject-varying parameters
    varying: np.ndarray  # (V,) indices of the parameters with a subject random effect
    x_band: jnp.ndarray  # (F,) band frequencies scaled to [−½, ½] (gain-drift regressor)
    area_mask: jnp.ndarray  # (A,) 1.0 for the areas the likelihood fits, 0.0 for excluded ones
    toe_index: int  # index of the toes area (its soft-tissue factor with toe_resonance), −1 if none
    am_basis: jnp.ndarray | None = None  # (F_am, K) spline basis of the apparent-mass discrepancy, if modelled
    shear: jnp.ndarray | None = None  # (S, V, Q) slopes of the subject sites on φ, the pooled μ;
    # with posture deviations (S, V·n_post, n_post·Q) on every posture's pooled μ_p (posture_shear_shift)
    shear_ref: jnp.ndarray | None = None  # (Q,) or (n_post·Q,): the φ at which the shear is zero
    shear_scale: jnp.ndarray | None = None  # (S, V·n_post [+ n_post·2]) posture-deviation shear: each subject's
    # values (then toe logs) are sampled in these units (posture_shear_shift, sample_subject_toe_resonance)
    t_stencil: jnp.ndarray | None = None  # (F, E) complex: the model at E nodes -> the H1 estimate's expectation
    pairs: tuple = ()  # ((i, j, log a), ...) additive pairs, i and j positions in ``varying`` (theta_from_pair_values)
    whiten: Whitening | None = None  # the subject sites' shrinkage coordinates; None: the fixed centring ``centred``


SUBJECT_SITE_PREFIX = "theta_tilde_"


def subject_site(s: int) -> str:
    """Name of subject s's sample site (its own site, so it gets its own dense mass block)."""
    return f"{SUBJECT_SITE_PREFIX}{s}"


def model_inputs(obs: Observations, cfg: RunConfig, centred: np.ndarray, varying: np.ndarray,
                 pairs: tuple = (), whiten: Whitening | None = None) -> ModelInputs:
    use_am = cfg.use_apparent_mass and obs.am is not None
    t_nodes, stencil = estimator_nodes(obs, cfg)
    freqs_all = np.concatenate([t_nodes, obs.freqs_am if use_am else np.zeros(0)])
    return ModelInputs(
        freqs_all=jnp.asarray(freqs_all),
        n_t=len(t_nodes),
        t_obs=jnp.asarray(obs.t),
        am_obs=jnp.asarray(obs.am) if use_am else None,
        body_mass=jnp.asarray(obs.body_mass),
        centred=jnp.asarray(centred, dtype=float),
        varying=np.asarray(varying, dtype=int),
        x_band=jnp.asarray(band_regressor(obs.freqs)),
        area_mask=jnp.asarray(fitted_area_mask(obs.areas, cfg.exclude_areas)),
        toe_index=toe_area_index(obs.areas, cfg),
        am_basis=(jnp.asarray(am_discrepancy.spline_basis(obs.freqs_am, cfg.am_discrepancy_basis))
                  if use_am and cfg.am_discrepancy else None),
        t_stencil=None if stencil is None else jnp.asarray(stencil),
        pairs=tuple(pairs),
        whiten=whiten,
    )


def estimator_nodes(obs: Observations, cfg: RunConfig) -> tuple[np.ndarray, np.ndarray | None]:
    """The transmissibility's model frequencies and the (F, E) stencil to the H1 estimate, or (band, None).

    With ``cfg.frf_correction`` and data that give the estimator's kernel moments, the likelihood compares the
    data with what the estimator would measure of the model (observations.frf_stencil); otherwise with the
    model's FRF at the band's frequencies.
    """
    if not cfg.frf_correction or obs.frf_moments is None:
        return obs.freqs, None
    step = float(np.median(np.diff(obs.freqs))) if len(obs.freqs) > 1 else obs.bin_hz
    return frf_stencil(obs.freqs, obs.frf_moments, step, obs.bin_hz)


def toe_area_index(areas: tuple[str, ...], cfg: RunConfig) -> int:
    """Index of the toes area when the run models its soft-tissue resonance, else −1."""
    if not cfg.toe_resonance:
        return -1
    if "toes" not in areas:
        raise BayesfootError(f"toe_resonance needs a toes area; the model's areas are {', '.join(areas)}")
    return areas.index("toes")


def pair_factor(prior_i, values_i, theta_i, log_jacobian) -> None:
    """The factor ``additive_pairs``: Σ log p(θ_i) − log p(v_i) + log |∂θ/∂v|, which turns the sites' density of
    the pairs' stronger-element values v_i (``prior_i``, the subjects' distribution) into that of θ_i = θ_i(v)."""
    numpyro.factor("additive_pairs", jnp.sum(prior_i.log_prob(theta_i) - prior_i.log_prob(values_i))
                   + jnp.sum(log_jacobian))


def sample_spread(name: str, tau_scale, idx: np.ndarray, n_par: int):
    """HalfNormal spread of the varying parameters ``idx`` (site ``{name}_re``), recorded full-length as the
    deterministic ``name`` (0 for the pooled parameters)."""
    value = numpyro.sample(f"{name}_re", dist.HalfNormal(jnp.asarray(tau_scale[idx])))
    numpyro.deterministic(name, jnp.zeros(n_par).at[idx].set(value))
    return value


def sample_subject_effects(mu, c, idx: np.ndarray, tau_scale, n_sub: int, shear=None, shear_ref=None,
                           pairs: tuple = (), whiten: Whitening | None = None):
    """Sample τ of the varying parameters and each subject's site; return θ (S, P).

    Pooled parameters equal μ for every subject; the deterministic full-length
    ``tau`` records them as 0. With ``shear`` (S, V, Q) each site holds
    u_s = θ̃_s − h_s (:func:`shear_shift`, h_s following the pooled μ) and its density
    is θ̃_s's at u_s + h_s: the same model in coordinates that follow the ridge (:mod:`.shear`).
    With ``pairs`` ((i, j, log a), positions among the varying parameters) the partially centred values are the
    pairs' v (:func:`theta_from_pair_values`), and the factor ``additive_pairs`` turns their density
    N(v; μ, τ) into N(θ(v); μ, τ)·|∂θ/∂v|, θ's: the same model again. With ``whiten`` each site is the shrinkage
    coordinate u (:func:`theta_from_whitened`), else the partially centred θ̃ of the fixed centring ``c``.
    """
    n_par = mu.shape[-1]
    tau_re = sample_spread("tau", tau_scale, idx, n_par)
    mu_v = mu[idx]
    if whiten is None:
        prior_v = dist.Normal(c * mu_v, tau_re**c)
    else:
        prior_v = whitened_prior(mu_v, tau_re, jnp.asarray(whiten.sd), jnp.asarray(whiten.loc))
    if shear is None:
        tilde = jnp.stack([numpyro.sample(subject_site(s), prior_v) for s in range(n_sub)])
    else:
        shift = shear_shift(shear, mu[np.setdiff1d(np.arange(n_par), idx)], shear_ref)
        tilde = jnp.stack([numpyro.sample(subject_site(s), dist.Normal(prior_v.loc - shift[s], prior_v.scale))
                           + shift[s] for s in range(n_sub)])
    if whiten is None:
        theta_v = mu_v + tau_re ** (1 - c) * (tilde - c * mu_v)
    else:
        theta_v = theta_from_whitened(tilde, mu_v, tau_re, jnp.asarray(whiten.sd), jnp.asarray(whiten.loc))
    if pairs:
        values, theta_v = theta_v, theta_from_pair_values(theta_v, pairs)
        pos = np.array([i for i, _, _ in pairs])
        pair_factor(dist.Normal(mu_v[pos], tau_re[pos]), values[:, pos], theta_v[:, pos],
                    pair_log_jacobian(values, pairs))
    return jnp.broadcast_to(mu, (n_sub, n_par)).at[:, idx].set(theta_v)


def sample_posture_subject_effects(mu_posture, idx: np.ndarray, tau_scale, n_sub: int, shear=None,
                                   shear_ref=None, scale=None, pairs: tuple = (), whiten: Whitening | None = None):
    """Sample τ and ω of the varying parameters and each subject's own value in every posture; θ (n_post, S, P).

    θ_{s,p,v} = μ_{p,v} + b_{s,v} + e_{s,p,v} with a subject effect b ~ Normal(0, τ_v) that every posture
    shares and a subject × posture deviation e ~ Normal(0, ω_v). b is integrated out: subject s's values
    θ_{s,·,v} (V, n_post) are multivariate normal about μ_{·,v} with covariance τ_v²·J + ω_v²·I (J all ones).
    ω's prior is τ's. With ``whiten`` (and no shear) subject s's site holds the shrinkage coordinates u (V, n_post)
    of the values' mean over postures and of their contrasts (:func:`theta_from_posture_whitened`); otherwise
    the values themselves (centred).

    With ``shear`` the site holds u_s = (θ_s − h_s) / d_s (:func:`posture_shear_shift`), with fixed units d_s
    (``scale`` (S, V·n_post), default 1): h_s depends on the pooled μ_p only, so the map's Jacobian is the
    constant Π d_s and the model is the same. The units keep the values' spread (sds down to 10⁻⁴ on the
    SYNTHETIC cohort) far above the floor NumPyro's mass regularisation adds (:mod:`.shear`).

    With ``pairs`` (log a per posture, (n_post,)) the site holds each posture's pair values v
    (:func:`theta_from_pair_values`), and the factor ``additive_pairs`` makes their density θ's, as in
    :func:`sample_subject_effects`.
    """
    n_post, n_par = mu_posture.shape
    tau_re = sample_spread("tau", tau_scale, idx, n_par)
    omega_re = sample_spread("omega", tau_scale, idx, n_par)
    cov = (tau_re[:, None, None] ** 2 * jnp.ones((n_post, n_post))
           + omega_re[:, None, None] ** 2 * jnp.eye(n_post))  # (V, n_post, n_post)
    loc = mu_posture[:, idx].T
    if shear is None and whiten is not None:
        sd, ref = jnp.asarray(whiten.sd), jnp.asarray(whiten.loc)
        prior_u = posture_whitened_prior(loc, tau_re, omega_re, sd, ref)
        values = theta_from_posture_whitened(jnp.stack([numpyro.sample(subject_site(s), prior_u)
                                                        for s in range(n_sub)]), loc, tau_re, omega_re, sd, ref)
    elif shear is None:
        prior_s = dist.MultivariateNormal(loc, covariance_matrix=cov)
        values = jnp.stack([numpyro.sample(subject_site(s), prior_s) for s in range(n_sub)])  # (S, V, n_post)
    else:
        shift = posture_shear_shift(shear, mu_posture, shear_ref, idx)
        unit = jnp.ones_like(shift) if scale is None else jnp.reshape(scale, shift.shape)
        values = jnp.stack([
            numpyro.sample(subject_site(s), dist.MultivariateNormal(
                (loc - shift[s]) / unit[s], covariance_matrix=cov / (unit[s][:, :, None] * unit[s][:, None, :])))
            * unit[s] + shift[s] for s in range(n_sub)])
    if pairs:
        pair_values = jnp.swapaxes(values, 1, 2)  # (S, n_post, V)
        theta = jnp.swapaxes(theta_from_pair_values(pair_values, pairs), 1, 2)
        pos = np.array([i for i, _, _ in pairs])
        pair_factor(dist.MultivariateNormal(loc[pos], covariance_matrix=cov[pos]), values[:, pos], theta[:, pos],
                    pair_log_jacobian(pair_values, pairs))
        values = theta
    return jnp.broadcast_to(mu_posture[:, None, :], (n_post, n_sub, n_par)).at[:, :, idx].set(
        jnp.transpose(values, (2, 0, 1)))


def sample_noise_scales(options: ModelOptions, shape: tuple[int, ...], n_area: int, with_am: bool) -> dict:
    """Noise (and optional gain-discrepancy) scales; ``shape`` is () for one posture, (n_postures,) jointly."""
    out = {"sigma_t": numpyro.sample("sigma_t", dist.HalfNormal(options.sigma_scale * jnp.ones(shape + (n_area,))))}
    if options.discrepancy == "gain":
        scale = GAIN_PRIOR_SCALE * jnp.ones(shape + (n_area,))
        out["gain_sd"] = numpyro.sample("gain_sd", dist.HalfNormal(scale))
        out["gain_slope_sd"] = numpyro.sample("gain_slope_sd", dist.HalfNormal(scale))
    if options.toe_resonance:
        for site, (loc, scale) in toe_resonance_prior().items():
            out[site] = numpyro.sample(site, dist.LogNormal(loc * jnp.ones(shape), scale))
    if with_am:
        out["sigma_am"] = numpyro.sample("sigma_am", dist.HalfNormal(options.sigma_scale * jnp.ones(shape)))
        if options.am_discrepancy:
            out[am_discrepancy.SITE] = numpyro.sample(am_discrepancy.SITE, dist.Normal(
                jnp.zeros(shape + (options.am_discrepancy_basis, 2)), options.am_discrepancy_sd))
    return out


#: per toe-resonance site: (its subjects' spread site, their values' deterministic site)
TOE_SUBJECT_SITES = {"toe_fr_hz": ("toe_fr_sd", "toe_fr_subject_hz"), "toe_zeta": ("toe_zeta_sd", "toe_zeta_subject")}
TOE_SUBJECT_SITE_PREFIX = "toe_log_subject_"


def toe_subject_site(s: int) -> str:
    """Name of subject s's toe site (log f_r, log ζ): its own site, so that a dense mass block can hold it
    with the subject's θ̃ (:func:`bayesfoot.inference.sampling.mass_blocks`)."""
    return f"{TOE_SUBJECT_SITE_PREFIX}{s}"


def sample_subject_toe_resonance(noise: dict, n_sub: int, scale=None) -> dict:
    """``noise`` with each subject's toe f_r and ζ (S, 1) in place of the population's ((n_post, S, 1) in a joint
    model, whose population values are per posture (n_post,)).

    (log f_r,s, log ζ_s) ~ Normal((log f_r, log ζ), (s_f, s_ζ)), spreads ~ HalfNormal
    (priors.toe_spread_prior), one pair for every posture; centred, because each subject's toes pin their own
    values down. Subject s's site holds (2,) logs, or (n_post, 2) in a joint model (each posture's own); with
    ``scale`` (S, site size) it holds them in those fixed units (logs / scale), as a sheared subject's values are
    (:func:`sample_posture_subject_effects`).
    """
    out, scales = dict(noise), toe_spread_prior()
    sd = jnp.stack([numpyro.sample(sd_site, dist.HalfNormal(scales[sd_site])) for sd_site, _ in
                    TOE_SUBJECT_SITES.values()])
    loc = jnp.log(jnp.stack([noise[pop_site] for pop_site in TOE_SUBJECT_SITES], axis=-1))  # (2,) or (n_post, 2)
    if scale is None:
        logs = jnp.stack([numpyro.sample(toe_subject_site(s), dist.Normal(loc, sd)) for s in range(n_sub)])
    else:
        unit = jnp.reshape(scale, (n_sub,) + loc.shape)
        logs = jnp.stack([numpyro.sample(toe_subject_site(s), dist.Normal(loc / unit[s], sd / unit[s])) * unit[s]
                          for s in range(n_sub)])
    for i, (pop_site, (_, value_site)) in enumerate(TOE_SUBJECT_SITES.items()):
        values = jnp.moveaxis(logs[..., i], 0, -1)  # (S,) or (n_post, S)
        out[pop_site] = numpyro.deterministic(value_site, jnp.exp(values))[..., None]
    return out


def posture_loglik(batched, theta, inputs: ModelInputs, options: ModelOptions, noise: dict):
    """(per-subject log-likelihood (S,), total) of one posture's data; ``noise`` from :func:`sample_noise_scales`."""
    t_pred, am_pred = batched(theta, inputs.body_mass, inputs.freqs_all)
    t_band = t_pred[:, : inputs.n_t, :]
    if inputs.toe_index >= 0:
        t_band = with_soft_tissue(t_band, inputs.freqs_all[: inputs.n_t], inputs.toe_index, noise["toe_fr_hz"],
                                  noise["toe_zeta"])
    if inputs.t_stencil is not None:
        t_band = through_estimator(inputs.t_stencil, t_band)
    resid_t = inputs.t_obs - t_band
    if options.discrepancy == "gain":
        ll_area = gain_marginal_loglik(
            resid_t, t_band, noise["sigma_t"], noise["gain_sd"], noise["gain_slope_sd"],
            inputs.x_band)
    else:
        ll_area = residual_loglik(resid_t, noise["sigma_t"], options).sum(1)  # (S, A)
    ll_subject = (ll_area * inputs.area_mask).sum(-1)
    total = ll_subject.sum()
    if inputs.am_obs is not None:
        am_sub = am_pred[:, inputs.n_t :]
        if inputs.am_basis is not None:  # shared by the subjects, so it also multiplies their mean curve
            am_sub = am_sub * am_discrepancy.factor(inputs.am_basis, noise[am_discrepancy.SITE])
        if inputs.am_obs.ndim == 2:
            ll_am = am_loglik(inputs.am_obs - am_sub, noise, options)
            ll_subject = ll_subject + ll_am
            total = total + ll_am.sum()
        else:
            total = total + am_loglik(inputs.am_obs - am_sub.mean(0), noise, options)
    return ll_subject, total


def make_numpyro_model(response_fn, prior: PopulationPrior, inputs: ModelInputs, options: ModelOptions):
    """Return a NumPyro model function of no arguments (data are closed over).

    Only the parameters in ``inputs.varying`` get subject random effects (site
    ``tau_re`` holds their τ); the others are shared by all subjects (τ = 0),
    which is how the deterministic full-length ``tau`` records them.
    """
    n_sub = inputs.body_mass.shape[0]
    n_area = inputs.t_obs.shape[-1]
    batched = jax.vmap(response_fn, in_axes=(0, 0, None))

    def model():
        mu = numpyro.sample("mu", dist.Normal(jnp.asarray(prior.loc), jnp.asarray(prior.scale)))
        theta = sample_subject_effects(mu, inputs.centred, inputs.varying, prior.tau_scale, n_sub, inputs.shear,
                                       inputs.shear_ref, inputs.pairs, inputs.whiten)
        numpyro.deterministic("theta", theta)
        noise = sample_noise_scales(options, (), n_area, inputs.am_obs is not None)
        if options.toe_resonance_per_subject:
            noise = sample_subject_toe_resonance(noise, n_sub)
        ll_subject, total = posture_loglik(batched, theta, inputs, options, noise)
        numpyro.deterministic("log_lik_subject", ll_subject)
        numpyro.factor("likelihood", total)

    return model


def make_joint_model(
    response_fns: list, prior: PopulationPrior, inputs: list[ModelInputs], options: ModelOptions, delta_scale: float
):
    """NumPyro model of several postures at once (``--posture all``); the first posture is the reference.

    μ_p = μ + δ_p with δ_ref = 0 and δ_p ~ Normal(0, delta_scale) for the others; a
    subject's deviation from the population is shared by all postures (θ_{s,p} =
    θ_s + δ_p), or with ``options.posture_deviation`` shared up to a deviation of its own in
    each posture (:func:`sample_posture_subject_effects`); each posture has its own
    noise scales. Deterministic sites:
    ``mu_posture`` (n_postures, P), ``theta`` (n_postures, S, P) and
    ``log_lik_subject`` (S,) summed over postures.
    """
    n_post = len(inputs)
    ref = inputs[0]
    n_sub = ref.body_mass.shape[0]
    n_par = prior.loc.shape[0]
    n_area = ref.t_obs.shape[-1]
    batched = [jax.vmap(fn, in_axes=(0, 0, None)) for fn in response_fns]
    posture_pairs = stack_posture_pairs([i.pairs for i in inputs])
    values_scale = toe_scale = None  # the sheared posture-deviation sites' units: values, then toe logs
    if options.posture_deviation and ref.shear_scale is not None:
        values_scale, toe_scale = split_site_units(ref.shear_scale, len(ref.varying) * n_post)

    def model():
        mu = numpyro.sample("mu", dist.Normal(jnp.asarray(prior.loc), jnp.asarray(prior.scale)))
        delta = numpyro.sample("delta", dist.Normal(jnp.zeros((n_post - 1, n_par)), delta_scale))
        offsets = posture_offsets(delta)
        numpyro.deterministic("mu_posture", mu + offsets)
        if options.posture_deviation:
            theta = sample_posture_subject_effects(mu + offsets, ref.varying, prior.tau_scale, n_sub, ref.shear,
                                                   ref.shear_ref, values_scale, posture_pairs, ref.whiten)
        else:
            theta = sample_subject_effects(mu, ref.centred, ref.varying, prior.tau_scale, n_sub, ref.shear,
                                           ref.shear_ref, ref.pairs, ref.whiten)[None] + offsets[:, None, :]
        numpyro.deterministic("theta", theta)
        noise = sample_noise_scales(options, (n_post,), n_area, ref.am_obs is not None)
        if options.toe_resonance_per_subject:
            noise = sample_subject_toe_resonance(noise, n_sub, toe_scale)
        ll_subject, total = jnp.zeros(n_sub), 0.0
        for p in range(n_post):
            ll_p, tot_p = posture_loglik(batched[p], theta[p], inputs[p], options, {k: v[p] for k, v in noise.items()})
            ll_subject, total = ll_subject + ll_p, total + tot_p
        numpyro.deterministic("log_lik_subject", ll_subject)
        numpyro.factor("likelihood", total)

    return model
