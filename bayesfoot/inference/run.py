"""One calibration run: data → least-squares start → NUTS → InferenceData with predictions."""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from bayesfoot import __version__
from bayesfoot.data.io import atomic_write
from bayesfoot.data.schema import is_synthetic
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.hierarchical import (
    make_numpyro_model,
    model_inputs,
    subject_site,
    tilde_from_theta,
)
from bayesfoot.inference.lsq import LsqResult, fit_lsq
from bayesfoot.inference.observations import Observations, observations_from_dataset
from bayesfoot.inference.priors import PopulationPrior, population_prior
from bayesfoot.inference.sampling import POPULATION_BLOCK, run_nuts
from bayesfoot.models import get_model

#: A parameter gets a subject random effect (sampled centred) when the least-squares
#: Laplace sd of a subject's log-value (median over subjects) is below this [log units].
INFORMED_THRESHOLD = 0.1


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def informed_parameters(lsq: LsqResult | None, n_par: int) -> np.ndarray:
    """Boolean mask of the parameters each subject's data pin down (LSQ Laplace sd)."""
    if lsq is None:
        return np.zeros(n_par, dtype=bool)
    sd = np.array([f.laplace_sd for f in lsq.subjects])
    sd = np.where(np.isfinite(sd), sd, np.inf)
    return np.median(sd, axis=0) < INFORMED_THRESHOLD


def random_effect_layout(informed: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """(indices of subject-varying parameters, their centring 1.0/0.0).

    ``informed``: informed parameters vary (centred), the rest are pooled;
    ``all`` (or nothing informed): every parameter varies, uninformed ones non-centred.
    """
    if mode == "informed" and informed.any():
        varying = np.flatnonzero(informed)
    else:
        varying = np.arange(len(informed))
    return varying, informed[varying].astype(float)


def initial_values(
    lsq: LsqResult, prior: PopulationPrior, varying: np.ndarray, centred: np.ndarray, discrepancy: str = "none"
) -> dict:
    """Start every chain near the least-squares fits (subject values, their mean and spread)."""
    theta = np.array([f.theta for f in lsq.subjects])
    mu = theta.mean(axis=0)
    tau = np.clip(theta[:, varying].std(axis=0), 0.05, 2 * prior.tau_scale[varying])
    tilde = np.asarray(tilde_from_theta(theta[:, varying], mu[varying], tau, centred))
    eps = np.array([f.epsilon for f in lsq.subjects])
    init = {"mu": mu, "tau_re": tau, "sigma_t": np.clip(eps.mean(axis=0) / np.sqrt(2), 1e-3, None)}
    for s in range(theta.shape[0]):
        init[subject_site(s)] = tilde[s]
    am_eps = np.array([f.epsilon_am for f in lsq.subjects])
    if np.all(np.isfinite(am_eps)):
        init["sigma_am"] = float(np.clip(am_eps.mean() / np.sqrt(2), 1e-3, None))
    if discrepancy == "gain":
        init["gain_sd"] = np.full(eps.shape[1], 0.05)
        init["gain_slope_sd"] = np.full(eps.shape[1], 0.05)
    return init


def initial_inverse_mass(
    lsq: LsqResult, init: dict, varying: np.ndarray, centred: np.ndarray, prior: PopulationPrior, n_obs: int
) -> dict[tuple[str, ...], np.ndarray]:
    """Starting inverse mass matrix (approximate posterior covariance) from the LSQ fits.

    Per subject, in the sampled coordinates θ̃ (θ = μ + τ^(1−c)(θ̃ − cμ)):
    precision D·F·D + diag(τ^(−2c)), F the Gauss–Newton information of the varying
    parameters, D = diag(τ^(1−c)). Population-level sites get a diagonal guess (log
    scale for τ and the noise scales). Warm-up adaptation refines all of it; a good
    start shortens the early, costly trees.
    """
    tau = init["tau_re"]
    d = tau ** (1 - centred)
    out: dict[tuple[str, ...], np.ndarray] = {}
    n_sub = len(lsq.subjects)
    fisher = np.array([f.fisher for f in lsq.subjects])
    for s in range(n_sub):
        f_vv = fisher[s][np.ix_(varying, varying)]
        prec = d[:, None] * f_vv * d[None, :] + np.diag(tau ** (-2 * centred))
        cov = np.linalg.inv(prec)
        out[(subject_site(s),)] = 0.5 * (cov + cov.T)
    pooled_info = np.einsum("sjj->j", fisher) + prior.scale**-2
    var_mu = 1.0 / pooled_info
    var_mu[varying] = np.where(centred > 0, tau**2 / n_sub, prior.scale[varying] ** 2)
    var_log_tau = np.where(centred > 0, 1.0 / (2 * n_sub), 0.5)
    pop = [var_mu, var_log_tau, np.full(len(init["sigma_t"]), 1.0 / max(n_obs, 1))]
    extra = tuple(k for k in ("sigma_am", "gain_sd", "gain_slope_sd") if k in init)
    for k in extra:  # log-scale variances: noise scales are sharp; gain spreads are learned from 21 subjects
        pop.append(np.full(np.size(init[k]), 1.0 / max(n_obs, 1) if k == "sigma_am" else 1.0 / (2 * n_sub)))
    out[POPULATION_BLOCK + extra] = np.concatenate(pop)
    return out


def _complex_parts(name: str, value: np.ndarray, dims: list[str], coords: dict, dtype=np.float32) -> dict:
    """Real and imaginary parts as two DataArrays (NetCDF has no complex type)."""
    value = np.asarray(value)
    coords = {k: v for k, v in coords.items() if k in dims}
    return {
        f"{name}_re": xr.DataArray(value.real.astype(dtype), dims=dims, coords=coords),
        f"{name}_im": xr.DataArray(value.imag.astype(dtype), dims=dims, coords=coords),
    }


PREDICTIVE_KEYS = ("t_subject", "t_cohort_mean", "t_new_subject", "t_rep", "am_subject", "am_cohort_mean",
                   "am_new_subject")


def posterior_predictive(
    model: str, posture: str, samples: dict, obs: Observations, freqs_full: np.ndarray,
    n_keep: int, seed: int, use_am: bool,
) -> xr.Dataset:
    """Thinned posterior predictive, stored as float32 real/imaginary parts.

    Per kept draw: replicated observations (model + noise) in the band; noise-free
    model curves per subject, their cohort mean, and a new subject drawn from the
    population (cohort-mean body mass) on the data's full frequency grid and on
    the apparent-mass grid.
    """
    fn = jax.vmap(get_model(model).response_function(posture), in_axes=(0, 0, None))
    n_chain, n_draw = samples["mu"].shape[:2]
    step = max(1, int(np.ceil(n_chain * n_draw / n_keep)))
    draw_idx = np.arange(0, n_draw, step)
    freqs_am = obs.freqs_am if use_am else np.zeros(0)
    f_all = jnp.asarray(np.concatenate([freqs_full, freqs_am]))
    n_full = len(freqs_full)
    band_idx = jnp.asarray(np.searchsorted(freqs_full, obs.freqs))
    mass = jnp.asarray(obs.body_mass)
    mean_mass = jnp.full((1,), float(obs.body_mass.mean()))

    def one(args):
        theta, mu, tau, sigma_t, key = args
        k1, k2, k3 = jax.random.split(key, 3)
        t, am = fn(theta, mass, f_all)
        t_new, am_new = fn((mu + tau * jax.random.normal(k1, mu.shape))[None], mean_mass, f_all)
        shape = (theta.shape[0], band_idx.shape[0], t.shape[-1])
        noise = (jax.random.normal(k2, shape) + 1j * jax.random.normal(k3, shape)) * sigma_t
        t_full, am_sub = t[:, :n_full], am[:, n_full:]
        return (t_full, t_full.mean(0), t_new[0, :n_full], t_full[:, band_idx] + noise,
                am_sub, am_sub.mean(0), am_new[0, n_full:])

    def take(name):
        return jnp.asarray(samples[name][:, draw_idx]).reshape((-1,) + samples[name].shape[2:])

    keys = jax.random.split(jax.random.PRNGKey(seed + 1), n_chain * len(draw_idx))
    res = jax.jit(lambda a: jax.lax.map(one, a))((take("theta"), take("mu"), take("tau"), take("sigma_t"), keys))
    arr = {k: np.asarray(v).reshape((n_chain, len(draw_idx)) + v.shape[1:]) for k, v in zip(PREDICTIVE_KEYS, res)}
    coords = {
        "chain": np.arange(n_chain), "draw": draw_idx, "subject": list(obs.subjects), "area": list(obs.areas),
        "frequency_full": freqs_full, "frequency": obs.freqs, "frequency_am": freqs_am,
    }
    cd = ["chain", "draw"]
    layout = {
        "transmissibility": ("t_rep", cd + ["subject", "frequency", "area"]),
        "t_subject": ("t_subject", cd + ["subject", "frequency_full", "area"]),
        "t_cohort_mean": ("t_cohort_mean", cd + ["frequency_full", "area"]),
        "t_new_subject": ("t_new_subject", cd + ["frequency_full", "area"]),
    }
    if use_am:
        layout |= {
            "am_subject": ("am_subject", cd + ["subject", "frequency_am"]),
            "am_cohort_mean": ("am_cohort_mean", cd + ["frequency_am"]),
            "am_new_subject": ("am_new_subject", cd + ["frequency_am"]),
        }
    out = {}
    for name, (key, dims) in layout.items():
        out |= _complex_parts(name, arr[key], dims, coords)
    return xr.Dataset(out)


class SamplerSetup(NamedTuple):
    """Everything NUTS needs for one posterior, built from the data and the configuration."""

    obs: Observations
    prior: PopulationPrior
    model_fn: Callable
    init: dict | None
    inverse_mass: dict | None
    lsq: LsqResult | None
    informed: np.ndarray
    varying: np.ndarray
    use_am: bool
    lsq_seconds: float


def prepare_sampler(
    ds: xr.Dataset, cfg: RunConfig, source: str = "data", log: Callable[[str], None] = print
) -> SamplerSetup:
    """Observations, priors, least-squares start, random-effect layout and the NumPyro model."""
    m = get_model(cfg.model)
    obs = observations_from_dataset(ds, cfg.posture, cfg.band_hz, m.outputs, source=source)
    prior = population_prior(cfg.model, cfg.posture, cfg.prior_n, cfg.tau_scale)
    use_am = cfg.use_apparent_mass and obs.am is not None
    t0 = time.perf_counter()
    lsq = None
    if cfg.init == "lsq":
        log(f"least-squares start: {len(obs.subjects)} subjects ...")
        lsq = fit_lsq(obs, cfg.model, cfg.posture, bound_factor=cfg.prior_n, use_apparent_mass=use_am)
    lsq_seconds = time.perf_counter() - t0
    informed = informed_parameters(lsq, m.n_params)
    varying, centred = random_effect_layout(informed, cfg.random_effects)
    inputs = model_inputs(obs, cfg, centred, varying)
    model_fn = make_numpyro_model(m.response_function(cfg.posture), prior, inputs, cfg)
    init = initial_values(lsq, prior, varying, centred, cfg.discrepancy) if lsq is not None else None
    inv_mass = None
    if init is not None and cfg.dense_mass and not cfg.mass_covariate:
        n_obs = 2 * obs.t.shape[0] * obs.t.shape[1]
        inv_mass = initial_inverse_mass(lsq, init, varying, centred, prior, n_obs=n_obs)
    return SamplerSetup(obs, prior, model_fn, init, inv_mass, lsq, informed, varying, use_am, lsq_seconds)


def calibrate(
    ds: xr.Dataset, cfg: RunConfig, source: str = "data", data_sha256: str = "", progress: bool = True,
    log: Callable[[str], None] = print,
) -> az.InferenceData:
    """Fit the hierarchical model of one posture and return the full InferenceData."""
    m = get_model(cfg.model)
    t0 = time.perf_counter()
    setup = prepare_sampler(ds, cfg, source=source, log=log)
    obs, prior, lsq, informed, varying, use_am = (
        setup.obs, setup.prior, setup.lsq, setup.informed, setup.varying, setup.use_am)
    pooled = [m.param_names[j] for j in range(m.n_params) if j not in set(varying.tolist())]
    log(f"subject random effects: {', '.join(m.param_names[j] for j in varying)}; "
        f"pooled (data cannot resolve subject variation): {', '.join(pooled) or 'none'}")
    log(f"NUTS: {cfg.chains} chains x ({cfg.warmup} warm-up + {cfg.draws} draws), model {cfg.model}, "
        f"posture {cfg.posture}, band {cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz, {len(obs.subjects)} subjects")
    t1 = time.perf_counter()
    mcmc = run_nuts(setup.model_fn, cfg, init_values=setup.init, inverse_mass=setup.inverse_mass,
                    progress=progress)
    samples = jax.block_until_ready(mcmc.get_samples(group_by_chain=True))  # JAX dispatches asynchronously
    t_sample = time.perf_counter() - t1
    extra = mcmc.get_extra_fields(group_by_chain=True)

    names = list(m.param_names)
    subjects = list(obs.subjects)
    post = {"mu": samples["mu"], "tau": samples["tau"], "theta": samples["theta"], "sigma_t": samples["sigma_t"]}
    dims = {"mu": ["parameter"], "tau": ["parameter"], "theta": ["subject", "parameter"], "sigma_t": ["area"],
            "beta_mass": ["parameter"], "gain_sd": ["area"], "gain_slope_sd": ["area"]}
    for k in ("sigma_am", "gain_sd", "gain_slope_sd"):
        if k in samples:
            post[k] = samples[k]
    if "beta_mass" in samples:
        post["beta_mass"] = samples["beta_mass"]
    coords = {"parameter": names, "subject": subjects, "area": list(obs.areas), "frequency": obs.freqs,
              "frequency_am": obs.freqs_am if use_am else np.zeros(0)}
    observed = _complex_parts("transmissibility", obs.t, ["subject", "frequency", "area"], coords, float)
    if use_am:
        am_dims = ["subject", "frequency_am"] if obs.am_per_subject else ["frequency_am"]
        observed |= _complex_parts("apparent_mass", obs.am, am_dims, coords, float)
    freqs_full = ds["frequency"].values.astype(float)
    idata = az.from_dict(
        posterior={k: np.asarray(v) for k, v in post.items()},
        sample_stats={
            "diverging": np.asarray(extra["diverging"]),
            "n_steps": np.asarray(extra["num_steps"]),
            "energy": np.asarray(extra["energy"]),
            "acceptance_rate": np.asarray(extra["accept_prob"]),
        },
        log_likelihood={"log_lik": np.asarray(samples["log_lik_subject"])},
        coords=coords,
        dims=dims | {"log_lik": ["subject"]},
    )
    idata.add_groups(observed_data=xr.Dataset(observed))
    idata.add_groups(constant_data=xr.Dataset({
        "body_mass_kg": xr.DataArray(obs.body_mass, dims=["subject"], coords={"subject": subjects}),
        "coherence": xr.DataArray(obs.coherence.astype(np.float32), dims=["subject", "frequency", "area"],
                                  coords={"subject": subjects, "frequency": obs.freqs, "area": list(obs.areas)}),
        "prior_mu_loc": xr.DataArray(prior.loc, dims=["parameter"], coords={"parameter": names}),
        "prior_mu_scale": xr.DataArray(prior.scale, dims=["parameter"], coords={"parameter": names}),
        "prior_tau_scale": xr.DataArray(prior.tau_scale, dims=["parameter"], coords={"parameter": names}),
        "informed": xr.DataArray(informed.astype(int), dims=["parameter"], coords={"parameter": names}),
        "random_effect": xr.DataArray(np.isin(np.arange(len(names)), varying).astype(int), dims=["parameter"],
                                      coords={"parameter": names}),
    }))
    if lsq is not None:
        idata.constant_data["lsq_theta"] = xr.DataArray(
            np.array([f.theta for f in lsq.subjects]), dims=["subject", "parameter"])
        idata.constant_data["lsq_average_theta"] = xr.DataArray(lsq.average.theta, dims=["parameter"])
    log(f"posterior predictive from {cfg.predictive_draws} thinned draws ...")
    idata.add_groups(posterior_predictive=posterior_predictive(
        cfg.model, cfg.posture, {k: np.asarray(v) for k, v in samples.items()}, obs, freqs_full,
        cfg.predictive_draws, cfg.seed, use_am))
    attrs = {
        "bayesfoot_version": __version__,
        "run_config": cfg.to_json(),
        "model": cfg.model,
        "posture": cfg.posture,
        "band_hz": json.dumps(list(cfg.band_hz)),
        "data_source": str(source),
        "data_sha256": data_sha256,
        "synthetic": int(is_synthetic(ds)),
        "data_title": str(ds.attrs.get("title", "")),
        "lsq_seconds": round(setup.lsq_seconds, 2),
        "sampling_seconds": round(t_sample, 2),
        "total_seconds": round(time.perf_counter() - t0, 2),
        "informed_threshold": INFORMED_THRESHOLD,
        "predictive_storage": "thinned draws, float32 real/imag parts",
    }
    for group in idata.groups():
        idata[group].attrs.update(attrs)
    return idata


def write_run(idata: az.InferenceData, path: str | os.PathLike) -> Path:
    """Write the run file atomically (a temporary file renamed into place)."""
    return atomic_write(path, lambda tmp: idata.to_netcdf(str(tmp)))
