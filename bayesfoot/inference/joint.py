"""``--posture all``: one joint model of every posture, with posture effects on μ.

μ_p = μ_ref + δ_p: the reference posture (neutral when the data have it) is the
baseline and δ_p ~ Normal(0, posture_effect_scale) is posture p's log-change, so
``change_pct`` = 100·(exp(δ_p) − 1) is the posterior version of thesis Table 17's
"variation % w.r.t. neutral". A subject's deviation from the population is shared
by all postures (the synthetic cohort is built the same way, DATA.md); pooled
parameters are shared by all subjects but still change with posture. Noise scales
are per posture and area.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import arviz as az
import numpy as np
import pandas as pd
import scipy.linalg
import xarray as xr

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import am_discrepancy
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.coordinates import (
    Whitening,
    new_subject_spread,
    pair_jacobian,
    pair_values_from_theta,
    posture_component_sd,
    posture_offsets,
    posture_whitened_from_theta,
    posture_whitened_jacobian,
    shrinkage,
    stack_posture_pairs,
)
from bayesfoot.inference.hierarchical import (
    estimator_nodes,
    make_joint_model,
    model_inputs,
    subject_site,
)
from bayesfoot.inference.layout import design_layout
from bayesfoot.inference.lsq import fit_lsq
from bayesfoot.inference.observations import (
    Observations,
    fitted_area_mask,
    frf_note,
    observations_from_dataset,
)
from bayesfoot.inference.predictive import posterior_predictive
from bayesfoot.inference.priors import PopulationPrior, population_prior
from bayesfoot.inference.progress import say, stage
from bayesfoot.inference.run import log_layout, sample_posterior
from bayesfoot.inference.run_file import (
    POSTERIOR_DIMS,
    am_discrepancy_coords,
    assemble,
    coherence_array,
    constant_group,
    observed_group,
    run_attributes,
)
from bayesfoot.inference.sampling import diagnose, subject_block
from bayesfoot.inference.shear import apply_shear, scaled_inverse_mass, sheared_inputs, with_toe_start
from bayesfoot.inference.start import (
    LSQ_NOISE_PASSES,
    SamplerSetup,
    fitted_whitening,
    initial_inverse_mass,
    lsq_errors,
    lsq_toe_values,
    lsq_toe_variance,
    noise_start,
    population_informed,
    start_from_fits,
    with_subject_toe_start,
    with_toe_block,
)
from bayesfoot.inference.verdict import stamp_diagnostics
from bayesfoot.models import POSTURES, get_model

#: posterior variables that carry a posture dimension (after chain, draw) in a joint run
PER_POSTURE = ("mu", "theta", "sigma_t", "sigma_am", "gain_sd", "gain_slope_sd", "toe_fr_hz",
               "toe_zeta", "toe_fr_subject_hz", "toe_zeta_subject", am_discrepancy.SITE)
#: posterior variables that every posture's predictive uses as they are (the subjects' toe spreads)
SHARED_BY_POSTURES = ("toe_fr_sd", "toe_zeta_sd")


def posture_samples(post: dict, i: int) -> dict:
    """Posture i's slice of the per-posture posterior draws (chain, draw, posture, ...), with the shared ones."""
    return ({k: v[:, :, i] for k, v in post.items() if k in PER_POSTURE}
            | {k: v for k, v in post.items() if k in SHARED_BY_POSTURES})


def joint_postures(ds: xr.Dataset, source: str) -> tuple[str, ...]:
    """Postures of the data, the reference (neutral if present) first."""
    present = [str(p) for p in ds["posture"].values]
    ordered = [p for p in POSTURES if p in present]
    if len(ordered) < 2:
        raise BayesfootError(f"{source}: --posture all needs at least two postures; the file has {', '.join(present)}")
    return tuple(ordered)


def prepare_joint_sampler(
    ds: xr.Dataset, cfg: RunConfig, source: str = "data", log: Callable[[str], None] = print,
    lsq_starts: list | None = None,
) -> tuple[SamplerSetup, tuple[str, ...], list[Observations]]:
    """Observations of every posture, per-posture least-squares starts and the joint NumPyro model.

    Returns (setup, postures, observations per posture); ``setup.obs`` and ``setup.lsq``
    are the reference posture's. ``lsq_starts``: the postures' least-squares fits under ``cfg``, already made
    (by the component choice); fitted here when None.
    """
    m = get_model(cfg.model)
    postures = joint_postures(ds, source)
    obs = [observations_from_dataset(ds, p, cfg.band_hz, m.outputs, source=source, stride=cfg.frequency_stride)
           for p in postures]
    _check_same_subjects(obs, postures, source)
    prior = population_prior(cfg.model, postures[0], cfg.prior_n, cfg.tau_scale)
    use_am = cfg.use_apparent_mass and all(o.am is not None for o in obs)
    area_mask = fitted_area_mask(obs[0].areas, cfg.exclude_areas)
    t0 = time.perf_counter()
    lsq = []
    if cfg.init == "lsq" and lsq_starts is not None:
        stage(log, f"least-squares start, {', '.join(postures)}: the component choice's fits")
        lsq = list(lsq_starts)
    elif cfg.init == "lsq":
        for p, o in zip(postures, obs):
            stage(log, f"least-squares start, {p} ({len(o.subjects)} subjects)")
            lsq.append(fit_lsq(o, cfg.model, p, bound_factor=cfg.prior_n, use_apparent_mass=use_am,
                               area_mask=area_mask, toe_factor=cfg.toe_resonance,
                               noise_passes=LSQ_NOISE_PASSES))
    lsq_seconds = time.perf_counter() - t0
    # a shared subject effect is sampled centred when the design of any posture pins it down
    noise = [noise_start(*lsq_errors(r)) for r in lsq] if lsq else None
    design_sd, centring, varying, centred, pairs = design_layout(
        cfg.model, postures, [(o.freqs, o.freqs_am if use_am and o.am_per_subject else np.zeros(0)) for o in obs],
        area_mask, cfg.tau_scale, cfg.pooled, noise, cfg.discrepancy == "gain")
    cfg_inputs = cfg if use_am else _without_am(cfg)
    whiten = fitted_whitening(design_sd, cfg.tau_scale, varying, prior.loc, lsq, pairs, bool(cfg.posture_deviation))
    inputs = [model_inputs(o, cfg_inputs, centred, varying, pp, whiten) for o, pp in zip(obs, pairs)]
    posture_pairs = stack_posture_pairs([i.pairs for i in inputs])
    model_fn = make_joint_model([m.response_function(p) for p in postures], prior, inputs, cfg.model_options(),
                                cfg.posture_effect_scale)
    init = inv_mass = None
    if lsq:
        theta = np.array([[f.theta for f in r.subjects] for r in lsq])  # (n_post, S, P)
        mu_p = theta.mean(axis=1)
        theta_ref = mu_p[0] + (theta - mu_p[:, None, :]).mean(axis=0)  # shared deviations about the reference
        eps = np.array([[f.epsilon for f in r.subjects] for r in lsq])
        am_eps = np.array([[f.epsilon_am for f in r.subjects] for r in lsq]) if use_am else np.array([np.nan])
        toe = [lsq_toe_values(r) for r in lsq]
        init = start_from_fits(theta_ref, eps, am_eps, prior, varying, centred, cfg.discrepancy, cfg.toe_resonance,
                               cfg.am_discrepancy_basis if cfg.am_discrepancy else 0,
                               None if toe[0] is None else np.array(toe), inputs[0].pairs,
                               None if cfg.posture_deviation else whiten)  # deviations: sites replaced below
        init["delta"] = mu_p[1:] - mu_p[0]
        if cfg.toe_resonance_per_subject:
            init = with_subject_toe_start(init, len(obs[0].subjects), np.array(toe))
        if cfg.posture_deviation:
            init |= posture_deviation_start(theta, varying, posture_pairs)
        fisher = np.array([[f.fisher for f in r.subjects] for r in lsq])  # (n_post, S, P, P)
        n_obs = 2 * sum(o.t.shape[0] * o.t.shape[1] for o in obs)
        inv_mass = (posture_deviation_inverse_mass(fisher, init, varying, prior, n_obs, posture_pairs,
                                                   None if cfg.shear else whiten)
                    if cfg.posture_deviation
                    else initial_inverse_mass(fisher.sum(axis=0), init, varying, centred, prior, n_obs=n_obs,
                                              pairs=inputs[0].pairs, whiten=whiten))
        if cfg.posture_deviation and not cfg.shear:
            init = whitened_posture_start(init, varying, len(obs[0].subjects), whiten)
        toe_var = [lsq_toe_variance(r) for r in lsq] if cfg.toe_resonance_per_subject else [None]
        if all(v is not None for v in toe_var):  # (S, n_post·2): each subject's toe logs (n_post, 2), row-major
            inv_mass = with_toe_start(inv_mass, np.stack(toe_var, axis=1).reshape(len(toe_var[0]), -1))
    if cfg.shear:  # after the dense-mass start, which it puts in the sheared sites' units (with the deviations)
        model_fn, init, shear = apply_shear(
            model_fn, lambda sh: make_joint_model([m.response_function(p) for p in postures], prior,
                                                  [sheared_inputs(i, sh) for i in inputs],
                                                  cfg.model_options(), cfg.posture_effect_scale),
            init, varying, m.n_params, len(obs[0].subjects), log, posture_deviation=bool(cfg.posture_deviation))
        inv_mass = scaled_inverse_mass(inv_mass, shear, len(obs[0].subjects))
    # each posture's population medians are judged by its own data (against the reference's prior sd)
    mu_informed = np.array([population_informed(r, prior.scale) for r in lsq]) if lsq else None
    setup = SamplerSetup(obs[0], prior, model_fn, init, inv_mass, lsq[0] if lsq else None, design_sd, centring, varying,
                         use_am, lsq_seconds, area_mask, mu_informed,
                         pairs=posture_pairs if cfg.posture_deviation else inputs[0].pairs)
    return setup, postures, obs


def posture_deviation_start(theta: np.ndarray, varying: np.ndarray, pairs: tuple = ()) -> dict:
    """Start of ``posture_deviation``'s sites from per-posture fits θ (n_post, S, P): each subject's own values
    in every posture (V, n_post), and ω from the fits' deviations about their subject's shared effect (floored
    at 0.01, so that the start is not at the boundary; the fits' own errors inflate it a little). With additive
    ``pairs`` (log a per posture) the sites hold the pairs' values v."""
    n_post = theta.shape[0]
    dev = theta[:, :, varying] - theta[:, :, varying].mean(axis=1, keepdims=True)  # about each posture's mean
    within = dev - dev.mean(axis=0, keepdims=True)  # about the subject's mean over postures
    omega = np.sqrt(np.mean(within**2, axis=(0, 1)) * n_post / (n_post - 1))
    out = {"omega_re": np.maximum(omega, 0.01)}
    for s in range(theta.shape[1]):
        out[subject_site(s)] = pair_values_from_theta(theta[:, s, varying], pairs).T.copy()
    return out


def whitened_posture_start(init: dict, varying: np.ndarray, n_sub: int, whiten: Whitening) -> dict:
    """``init`` with each subject's posture-deviation site, there its values (V, n_post), in the shrinkage
    coordinates u the model samples (:func:`~bayesfoot.inference.coordinates.posture_whitened_from_theta`) at the
    start's μ_p = μ + δ_p, τ and ω."""
    mu_v = (np.asarray(init["mu"]) + np.asarray(posture_offsets(init["delta"])))[:, varying].T
    args = (mu_v, np.asarray(init["tau_re"]), np.asarray(init["omega_re"]), whiten.sd, whiten.loc)
    return init | {subject_site(s): np.asarray(posture_whitened_from_theta(init[subject_site(s)], *args))
                   for s in range(n_sub)}


def posture_deviation_inverse_mass(
    fisher: np.ndarray, init: dict, varying: np.ndarray, prior: PopulationPrior, n_obs: int, pairs: tuple = (),
    whiten: Whitening | None = None,
) -> dict[tuple[str, ...], np.ndarray]:
    """Starting inverse mass of ``posture_deviation`` with dense subject blocks, from per-posture fits.

    ``init`` holds subject s's values θ_{s,p,v} as (V, n_post), flattened row-major (index v·n_post + p). Their
    precision is each posture's Gauss–Newton information F_{s,p} (``fisher`` (n_post, S, P, P)) on that
    posture's values plus the prior's, (τ_v²·J + ω_v²·I)⁻¹ over the postures of each parameter v, at the start's
    τ and ω. With ``whiten`` the site is the shrinkage coordinate u, θ_v = a_v + A_v·u_v
    (:func:`~bayesfoot.inference.coordinates.posture_whitened_jacobian`), and the precision is AᵀPA.

    The population sites get :func:`~bayesfoot.inference.start.initial_inverse_mass`'s guess. A varying
    parameter counts as centred where the data decide its values: always for centred sites, and in u where the
    mean component's weight c* (:func:`~bayesfoot.inference.coordinates.shrinkage`) exceeds ½. The posture
    offsets δ_p of the varying parameters get their variance given the subjects' sites: 2ω²/S where the subjects'
    values hold them (centred sites, or a contrast's c* > ½), else 2·sd²/S, what S subjects' data leave of a
    contrast; log ω gets log τ's rule with the contrasts' c*.
    """
    n_post, n_sub = fisher.shape[:2]
    tau, omega = np.asarray(init["tau_re"]), np.asarray(init["omega_re"])
    n_var = tau.size
    jac = None
    centred, contrast_held = np.ones(n_var), np.ones(n_var, dtype=bool)
    if whiten is not None:
        jac = scipy.linalg.block_diag(*posture_whitened_jacobian(tau, omega, whiten.sd, n_post))
        comp_sd = np.asarray(posture_component_sd(tau, omega, n_post))
        centred = (shrinkage(comp_sd[:, 0], whiten.sd)[1] > 0.5).astype(float)
        contrast_held = shrinkage(omega, whiten.sd)[1] > 0.5
    spread = np.where(contrast_held, omega, np.inf if whiten is None else whiten.sd)
    out = initial_inverse_mass(fisher.sum(axis=0), init, varying, centred, prior, n_obs=n_obs,
                               delta_var_varying=2.0 * spread**2 / n_sub,
                               log_omega_var=np.where(contrast_held, 1.0 / (2 * n_sub), 0.5))
    prior_prec = np.linalg.inv(tau[:, None, None] ** 2 * np.ones((n_post, n_post))
                               + omega[:, None, None] ** 2 * np.eye(n_post))  # (V, n_post, n_post)
    prec_prior = scipy.linalg.block_diag(*prior_prec)  # row-major (v, p): one (n_post, n_post) block per v
    for s in range(n_sub):
        prec = prec_prior.copy()
        for p in range(n_post):
            idx = np.arange(n_var) * n_post + p
            f_vv = fisher[p, s][np.ix_(varying, varying)]
            if pairs:  # to the pair values v (start.initial_inverse_mass)
                g = pair_jacobian(init[subject_site(s)][:, p], [(i, j, log_a[p]) for i, j, log_a in pairs])
                f_vv = g.T @ f_vv @ g
            prec[np.ix_(idx, idx)] += f_vv
        if jac is not None:
            prec = jac.T @ prec @ jac
        cov = with_toe_block(np.linalg.inv(prec), init, s)
        out[subject_block(s, init)] = 0.5 * (cov + cov.T)
    return out


def _without_am(cfg: RunConfig) -> RunConfig:
    return dataclasses.replace(cfg, use_apparent_mass=False, am_discrepancy=False)


def _check_same_subjects(obs: list[Observations], postures: tuple[str, ...], source: str) -> None:
    for p, o in zip(postures[1:], obs[1:]):
        if o.subjects != obs[0].subjects:
            raise BayesfootError(f"{source}: posture {p} has other subjects than {postures[0]}")


def _stack(datasets: list[xr.Dataset], postures: tuple[str, ...]) -> xr.Dataset:
    """Concatenate per-posture groups along a new ``posture`` dimension, placed after (chain, draw)."""
    out = xr.concat(datasets, dim=pd.Index(list(postures), name="posture"))
    return out.transpose(*[d for d in ("chain", "draw") if d in out.dims], "posture", ...)


def calibrate_joint(
    ds: xr.Dataset, cfg: RunConfig, source: str = "data", data_sha256: str = "", progress: bool = True,
    log: Callable[[str], None] = say, lsq_starts: list | None = None,
) -> az.InferenceData:
    """Fit every posture of ``ds`` jointly; the run file gains a ``posture`` dimension (see module doc).

    The convergence verdict is stored as in :func:`bayesfoot.inference.calibrate`; ``lsq_starts``: as
    :func:`prepare_joint_sampler`'s.
    """
    m = get_model(cfg.model)
    t0 = time.perf_counter()
    setup, postures, obs = prepare_joint_sampler(ds, cfg, source=source, log=log, lsq_starts=lsq_starts)
    log_layout(m, setup, cfg, len(obs[0].subjects), log)
    log(f"postures: {', '.join(postures)} (reference {postures[0]})")
    if (note := frf_note(cfg.frf_correction, obs[0], cfg.band_hz, ds["frequency"].values)) is not None:
        log(note)
    samples, stats, t_sample = sample_posterior(setup, cfg, progress, log)
    names = list(m.param_names)
    post = {k: samples[k] for k in POSTERIOR_DIMS if k in samples and k != "mu"}
    post["mu"] = samples["mu_posture"]
    post["change_pct"] = 100.0 * np.expm1(samples["delta"])
    dims = {k: (["posture"] + v if k in PER_POSTURE else v) for k, v in POSTERIOR_DIMS.items()}
    dims["change_pct"] = ["contrast", "parameter"]
    coords = {"parameter": names, "subject": list(obs[0].subjects), "area": list(obs[0].areas),
              "posture": list(postures), "contrast": list(postures[1:])} | am_discrepancy_coords(obs[0], cfg)
    constant = constant_group(obs[0], setup, names)
    constant = constant.drop_vars(["coherence", "prior_mu_loc", "prior_mu_scale"])
    constant["coherence"] = _stack([coherence_array(o).to_dataset(name="coherence") for o in obs],
                                   postures)["coherence"]
    n_post = len(postures)
    scale = np.sqrt(setup.prior.scale**2 + np.where(np.arange(n_post) > 0, 1.0, 0.0)[:, None]
                    * cfg.posture_effect_scale**2)
    pp = {"posture": list(postures), "parameter": names}
    constant["prior_mu_loc"] = xr.DataArray(np.broadcast_to(setup.prior.loc, (n_post, len(names))),
                                            dims=["posture", "parameter"], coords=pp)
    constant["prior_mu_scale"] = xr.DataArray(scale, dims=["posture", "parameter"], coords=pp)
    constant["thesis_log_value"] = xr.DataArray(np.array([m.default_log_params(p) for p in postures]),
                                                dims=["posture", "parameter"], coords=pp)
    constant["prior_change_log_scale"] = cfg.posture_effect_scale
    if setup.mu_informed is not None:
        constant["mu_informed"] = xr.DataArray(setup.mu_informed.astype(int), dims=["posture", "parameter"], coords=pp)
    stage(log, f"predictive ({cfg.predictive_draws} thinned draws per posture)")
    freqs_full = ds["frequency"].values.astype(float)
    spread = new_subject_spread(samples["tau"], samples.get("omega"))
    predictive = _stack([
        posterior_predictive(cfg.model, p, posture_samples(post, i) | {"tau": spread}, o, freqs_full,
                             cfg.predictive_draws, cfg.seed + 7919 * i, setup.use_am, estimator_nodes(o, cfg))
        for i, (p, o) in enumerate(zip(postures, obs))], postures)
    observed = _stack([observed_group(o, setup.use_am) for o in obs], postures)
    timings = {"lsq_seconds": setup.lsq_seconds, "sampling_seconds": t_sample,
               "total_seconds": time.perf_counter() - t0}
    idata = assemble(post, dims, stats, samples["log_lik_subject"], coords,
                     {"observed_data": observed, "constant_data": constant, "posterior_predictive": predictive},
                     run_attributes(cfg, ds, source, data_sha256, timings))
    stamp_diagnostics(idata, diagnose(idata, cfg))
    return idata
