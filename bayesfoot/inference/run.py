"""One posture's calibration: data → least-squares start → NUTS → InferenceData with predictions."""

from __future__ import annotations

import time
from collections.abc import Callable

import arviz as az
import jax
import numpy as np
import xarray as xr

from bayesfoot._jax import float64
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.hierarchical import estimator_nodes, make_numpyro_model, model_inputs
from bayesfoot.inference.lsq import LsqResult, fit_lsq
from bayesfoot.inference.observations import (
    fitted_area_mask,
    frf_note,
    observations_from_dataset,
)
from bayesfoot.inference.predictive import posterior_predictive
from bayesfoot.inference.priors import population_prior
from bayesfoot.inference.progress import ChainMonitor, Report, progress_mode, say, stage
from bayesfoot.inference.run_file import (
    POSTERIOR_DIMS,
    am_discrepancy_coords,
    assemble,
    constant_group,
    observed_group,
    run_attributes,
)
from bayesfoot.inference.sampling import (
    diagnose,
    run_nuts,
)
from bayesfoot.inference.shear import apply_shear, sheared_inputs, with_toe_start
from bayesfoot.inference.start import (
    LSQ_NOISE_PASSES,
    SamplerSetup,
    fitted_whitening,
    initial_inverse_mass,
    initial_values,
    lsq_toe_values,
    lsq_toe_variance,
    population_informed,
    run_layout,
    subject_laplace_sds,
    with_subject_toe_start,
)
from bayesfoot.inference.verdict import stamp_diagnostics
from bayesfoot.models import get_model


@float64
def prepare_sampler(
    ds: xr.Dataset, cfg: RunConfig, source: str = "data", log: Callable[[str], None] = print,
    lsq_start: LsqResult | None = None,
) -> SamplerSetup:
    """Observations, priors, least-squares start, random-effect layout and the NumPyro model.

    ``lsq_start``: the least-squares fits of these data under ``cfg``, already made (by the component choice,
    :func:`with_chosen_components`); fitted here when None."""
    m = get_model(cfg.model)
    obs = observations_from_dataset(ds, cfg.posture, cfg.band_hz, m.outputs, source=source,
                                    stride=cfg.frequency_stride)
    prior = population_prior(cfg.model, cfg.posture, cfg.prior_n, cfg.tau_scale)
    use_am = cfg.use_apparent_mass and obs.am is not None
    area_mask = fitted_area_mask(obs.areas, cfg.exclude_areas)
    t0 = time.perf_counter()
    lsq = None
    if cfg.init == "lsq" and lsq_start is not None:
        stage(log, f"least-squares start ({len(obs.subjects)} subjects): the component choice's fits")
        lsq = lsq_start
    elif cfg.init == "lsq":
        stage(log, f"least-squares start ({len(obs.subjects)} subjects)")
        lsq = fit_lsq(obs, cfg.model, cfg.posture, bound_factor=cfg.prior_n, use_apparent_mass=use_am,
                      area_mask=area_mask, toe_factor=cfg.toe_resonance, noise_passes=LSQ_NOISE_PASSES)
    lsq_seconds = time.perf_counter() - t0
    design_sd, centring, varying, centred, (pairs,) = run_layout(obs, cfg, area_mask, use_am, lsq)
    whiten = fitted_whitening(design_sd, cfg.tau_scale, varying, prior.loc, [] if lsq is None else [lsq], [pairs])
    inputs = model_inputs(obs, cfg, centred, varying, pairs, whiten)
    model_fn = make_numpyro_model(m.response_function(cfg.posture), prior, inputs, cfg.model_options())
    init = None
    if lsq is not None:
        init = initial_values(lsq, prior, varying, centred, cfg.discrepancy, cfg.toe_resonance,
                              cfg.am_discrepancy_basis if cfg.am_discrepancy else 0, inputs.pairs, whiten)
        if cfg.toe_resonance_per_subject:
            init = with_subject_toe_start(init, len(obs.subjects), lsq_toe_values(lsq))
    shear = None
    if cfg.shear:
        model_fn, init, shear = apply_shear(
            model_fn, lambda sh: make_numpyro_model(m.response_function(cfg.posture), prior,
                                                    sheared_inputs(inputs, sh), cfg.model_options()),
            init, varying, m.n_params, len(obs.subjects), log)
        inputs = inputs if shear is None else sheared_inputs(inputs, shear)
    inv_mass = None
    if init is not None and cfg.dense_mass:
        n_obs = 2 * obs.t.shape[0] * obs.t.shape[1]
        fisher = np.array([f.fisher for f in lsq.subjects])
        inv_mass = initial_inverse_mass(fisher, init, varying, centred, prior, n_obs=n_obs, pairs=inputs.pairs,
                                        whiten=whiten)
        inv_mass = with_toe_start(inv_mass, subject_toe_variance(cfg, lsq, shear))
    return SamplerSetup(obs, prior, model_fn, init, inv_mass, lsq, design_sd, centring, varying, use_am, lsq_seconds,
                        area_mask, population_informed(lsq, prior.scale), inputs, inputs.pairs)


def subject_toe_variance(cfg: RunConfig, lsq: LsqResult, shear) -> np.ndarray | None:
    """(S, 2) starting variances of the subjects' toe logs (``toe_resonance_per_subject``): at the shear's mode
    where the sites are sheared, else from the least-squares fits (:func:`~.start.lsq_toe_variance`)."""
    if not cfg.toe_resonance_per_subject:
        return None
    return lsq_toe_variance(lsq) if shear is None else shear.toe_variance


def log_layout(m, setup: SamplerSetup, cfg: RunConfig, n_subjects: int, log: Callable[[str], None]) -> None:
    varying = set(setup.varying.tolist())
    pooled = [m.param_names[j] for j in range(m.n_params) if j not in varying]
    sd = setup.design_sd
    log("subject random effects in shrinkage coordinates, by one subject's design sd of each log-value: "
        + ", ".join(f"{m.param_names[j]} {sd[j]:.2g}" for j in setup.varying)
        + f"; pooled (--pool): {', '.join(pooled) or 'none'}")
    if setup.pairs:
        names = [m.param_names[setup.varying[i]] for i, _, _ in setup.pairs]
        log("sampled as the sums the design sees (each with the weaker element's own value): "
            + ", ".join(f"{names[k]} + {np.exp(np.mean(log_a)):.2f}·{m.param_names[setup.varying[j]]}"
                        for k, (_, j, log_a) in enumerate(setup.pairs)))
    if setup.mu_informed is not None and not np.all(setup.mu_informed):
        flat = np.any(~np.atleast_2d(setup.mu_informed), axis=0)
        where = " (in at least one posture)" if setup.mu_informed.ndim == 2 else ""
        log(f"population medians the data do not inform{where} (their posterior is the prior's, shaped by the "
            f"model's misfit): {', '.join(m.param_names[j] for j in np.flatnonzero(flat))}")
    if cfg.exclude_areas:
        log(f"areas left out of the likelihood (predicted only): {', '.join(cfg.exclude_areas)}")
    more = f", up to {cfg.max_draws} while the checks fail" if cfg.max_draws > cfg.draws else ""
    log(f"NUTS: {cfg.chains} chains x ({cfg.warmup} warm-up + {cfg.draws} draws{more}), model {cfg.model}, "
        f"posture {cfg.posture}, band {cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz, {n_subjects} subjects")


def sample_posterior(setup: SamplerSetup, cfg: RunConfig, progress: bool, log: Callable[[str], None] = say
                     ) -> tuple[dict, dict, float]:
    """Run NUTS; (samples by chain as numpy, sampler statistics, sampling seconds).

    The stage goes to ``log``;
    with ``progress`` each chain's progress too (:func:`~bayesfoot.inference.progress.progress_mode`: bars on a
    terminal, else lines through ``log``).
    """
    monitor = ChainMonitor(cfg.chains, cfg.warmup, cfg.draws, progress_mode(progress), log)
    stage(log, f"compiling the sampler (NUTS, {cfg.chains} chain{'s' if cfg.chains > 1 else ''}, float64)"
          + ("" if progress else "; then warm-up and sampling, progress not shown (--no-progress)"))
    try:
        return sample_model(setup.model_fn, cfg, setup.init, setup.inverse_mass, monitor if progress else None, log)
    finally:
        monitor.close()


def sample_model(model_fn, cfg: RunConfig, init: dict | None, inverse_mass: dict | None,
                 progress: Report | bool | None, log: Callable[[str], None] | None = None
                 ) -> tuple[dict, dict, float]:
    """NUTS on ``model_fn``: (samples by chain, sampler statistics, seconds).

    ``progress`` and ``log``: as :func:`~bayesfoot.inference.sampling.run_nuts`'s."""
    t1 = time.perf_counter()
    mcmc = run_nuts(model_fn, cfg, init_values=init, inverse_mass=inverse_mass, progress=progress, log=log)
    samples = jax.block_until_ready(mcmc.get_samples(group_by_chain=True))  # JAX dispatches asynchronously
    t_sample = time.perf_counter() - t1
    extra = mcmc.get_extra_fields(group_by_chain=True)
    stats = {"diverging": extra["diverging"], "n_steps": extra["num_steps"], "energy": extra["energy"],
             "acceptance_rate": extra["accept_prob"], "step_size": extra["adapt_state.step_size"]}
    return ({k: np.asarray(v) for k, v in samples.items()}, {k: np.asarray(v) for k, v in stats.items()}, t_sample)


def calibrate_posture(ds: xr.Dataset, cfg: RunConfig, source: str, data_sha256: str, progress: bool,
                      log: Callable[[str], None], lsq_start: LsqResult | None = None) -> az.InferenceData:
    """:func:`calibrate` of one posture, its optional components chosen (``lsq_start``: :func:`prepare_sampler`'s)."""
    m = get_model(cfg.model)
    t0 = time.perf_counter()
    setup = prepare_sampler(ds, cfg, source=source, log=log, lsq_start=lsq_start)
    obs = setup.obs
    log_layout(m, setup, cfg, len(obs.subjects), log)
    if (note := frf_note(cfg.frf_correction, obs, cfg.band_hz, ds["frequency"].values)) is not None:
        log(note)
    samples, stats, t_sample = sample_posterior(setup, cfg, progress, log)
    names = list(m.param_names)
    coords = {"parameter": names, "subject": list(obs.subjects), "area": list(obs.areas)}
    coords |= am_discrepancy_coords(obs, cfg)
    constant = constant_group(obs, setup, names)
    constant["thesis_log_value"] = xr.DataArray(m.default_log_params(cfg.posture), dims=["parameter"])
    if setup.lsq is not None:
        constant["lsq_theta"] = xr.DataArray(
            np.array([f.theta for f in setup.lsq.subjects]), dims=["subject", "parameter"])
        constant["lsq_average_theta"] = xr.DataArray(setup.lsq.average.theta, dims=["parameter"])
        constant["lsq_laplace_sd"] = xr.DataArray(subject_laplace_sds(setup.lsq), dims=["subject", "parameter"])
        constant["mu_informed"] = xr.DataArray(setup.mu_informed.astype(int), dims=["parameter"])
    stage(log, f"predictive ({cfg.predictive_draws} thinned draws)")
    predictive = posterior_predictive(cfg.model, cfg.posture, samples, obs, ds["frequency"].values.astype(float),
                                      cfg.predictive_draws, cfg.seed, setup.use_am, estimator_nodes(obs, cfg))
    timings = {"lsq_seconds": setup.lsq_seconds, "sampling_seconds": t_sample,
               "total_seconds": time.perf_counter() - t0}
    idata = assemble(
        {k: samples[k] for k in POSTERIOR_DIMS if k in samples}, POSTERIOR_DIMS, stats, samples["log_lik_subject"],
        coords, {"observed_data": observed_group(obs, setup.use_am), "constant_data": constant,
                 "posterior_predictive": predictive},
        run_attributes(cfg, ds, source, data_sha256, timings))
    stamp_diagnostics(idata, diagnose(idata, cfg))
    return idata


