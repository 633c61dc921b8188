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
from bayesfoot.errors import BayesfootError
from bayesfoot.inference import am_discrepancy, components
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.hierarchical import (
    TOE_SUBJECT_SITES,
    ModelInputs,
    Whitening,
    estimator_nodes,
    make_numpyro_model,
    model_inputs,
    pair_jacobian,
    pair_values_from_theta,
    shrinkage,
    subject_site,
    theta_from_whitened,
    through_estimator,
    tilde_from_theta,
    toe_subject_site,
    white_complex_noise,
    whitened_from_theta,
)
from bayesfoot.inference.layout import DesignLayout, design_layout
from bayesfoot.inference.lsq import LsqResult, fit_lsq
from bayesfoot.inference.observations import (
    Observations,
    fitted_area_mask,
    frf_note,
    observations_from_dataset,
)
from bayesfoot.inference.priors import PopulationPrior, population_prior, toe_resonance_prior, toe_spread_prior
from bayesfoot.inference.progress import ChainMonitor, Report, progress_mode, say, stage
from bayesfoot.inference.sampling import (
    OPTIONAL_POPULATION_SITES,
    POPULATION_BLOCK,
    diagnose,
    run_nuts,
    subject_block,
)
from bayesfoot.inference.shear import apply_shear, sheared_inputs, with_toe_start
from bayesfoot.inference.verdict import stamp_diagnostics
from bayesfoot.models import get_model
from bayesfoot.models.soft_tissue import with_soft_tissue

#: ``--posture all``: one joint model of every posture in the data
ALL_POSTURES = "all"
#: refits of the noise-weighted least-squares start; on the bundled SYNTHETIC cohort
#: one, two or three gave the same Laplace sds within 6 % (BENCHMARKS.md §2)
LSQ_NOISE_PASSES = 2


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


#: the data inform a parameter's population median when the median subject Laplace sd, over √(subjects), is
#: below this fraction of the μ prior's sd: the data alone would then shrink the prior's variance by 75 % or more
POPULATION_INFORMED_RATIO = 0.5


def subject_laplace_sds(lsq: LsqResult) -> np.ndarray:
    """(S, P) least-squares Laplace sds of the subjects' log-parameters; ∞ where the information is singular."""
    sd = np.array([f.laplace_sd for f in lsq.subjects])
    return np.where(np.isfinite(sd), sd, np.inf)


def population_informed(lsq: LsqResult | None, prior_scale: np.ndarray,
                        ratio: float = POPULATION_INFORMED_RATIO) -> np.ndarray | None:
    """Whether the cohort's data inform each population median μ: median subject sd / √S < ratio · prior sd.

    The median rather than the summed information 1/Σ sd⁻²: where the data bound a parameter on one
    side only, most subjects' fits run to the bound the data do not see (flat there, sd ≫ the prior's),
    while the few that stop short have a local curvature that would add up to a spurious precision.
    None without a least-squares start.
    """
    if lsq is None:
        return None
    sd = subject_laplace_sds(lsq)
    return np.median(sd, axis=0) / np.sqrt(sd.shape[0]) < ratio * np.asarray(prior_scale)


def run_layout(obs: Observations, cfg: RunConfig, area_mask: np.ndarray, use_am: bool,
               lsq: LsqResult | None = None) -> DesignLayout:
    """The design's layout (:mod:`.layout`) on this run's frequencies and fitted areas, at the noise level of the
    least-squares residuals (:func:`noise_start`; the nominal one without ``lsq``); the apparent mass counts
    where it is measured per subject."""
    freqs_am = obs.freqs_am if use_am and obs.am_per_subject else np.zeros(0)
    noise = None if lsq is None else [noise_start(*lsq_errors(lsq))]
    return design_layout(cfg.model, (cfg.posture,), [(obs.freqs, freqs_am)], area_mask, cfg.tau_scale, cfg.pooled,
                         noise, cfg.discrepancy == "gain")


def lsq_errors(lsq: LsqResult) -> tuple[np.ndarray, np.ndarray]:
    """The fits' errors ε (S, A) and ε_am (S,) (LsqFit.epsilon, epsilon_am)."""
    return (np.array([f.epsilon for f in lsq.subjects]), np.array([f.epsilon_am for f in lsq.subjects]))


def noise_start(eps: np.ndarray, am_eps: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """σ_t (..., A) and σ_am (...) (None where ε_am is not finite) per real or imaginary part, in the likelihood's
    noise units, from the fits' r.m.s. errors ε (..., S, A) and ε_am (..., S) of complex values: mean over
    subjects / √2, floored at 10⁻³."""
    sigma_t = np.clip(eps.mean(axis=-2) / np.sqrt(2), 1e-3, None)
    sigma_am = np.clip(am_eps.mean(axis=-1) / np.sqrt(2), 1e-3, None) if np.all(np.isfinite(am_eps)) else None
    return sigma_t, sigma_am


def initial_values(
    lsq: LsqResult, prior: PopulationPrior, varying: np.ndarray, centred: np.ndarray, discrepancy: str = "none",
    toe_resonance: bool = False, am_basis: int = 0, pairs: tuple = (), whiten: Whitening | None = None,
) -> dict:
    """Start every chain near the least-squares fits (subject values, their mean and spread)."""
    theta = np.array([f.theta for f in lsq.subjects])
    eps, am_eps = lsq_errors(lsq)
    return start_from_fits(theta, eps, am_eps, prior, varying, centred, discrepancy, toe_resonance, am_basis,
                           lsq_toe_values(lsq), pairs, whiten)


def lsq_toe_values(lsq: LsqResult) -> np.ndarray | None:
    """(S, 2) log f_r and log ζ of the subjects' least-squares toe factors, or None if the fits had none."""
    toe = np.array([f.toe for f in lsq.subjects])
    return toe if toe.size else None


def with_subject_toe_start(init: dict, n_sub: int, toe_start: np.ndarray | None = None) -> dict:
    """``init`` plus the start of ``toe_resonance_per_subject``: each subject at its least-squares f_r and ζ
    (``toe_start``, (S, 2) logs; (n_post, S, 2) in a joint model), or without those at the population's."""
    out = dict(init)
    for sd_site, _ in TOE_SUBJECT_SITES.values():
        out[sd_site] = 0.5 * toe_spread_prior()[sd_site]
    pop = np.log(np.stack([init[pop_site] for pop_site in TOE_SUBJECT_SITES], axis=-1))  # (2,) or (n_post, 2)
    for s in range(n_sub):
        own = pop if toe_start is None else np.asarray(toe_start, dtype=float)[..., s, :]
        out[toe_subject_site(s)] = own.copy()
    return out


def with_toe_block(cov: np.ndarray, init: dict, s: int) -> np.ndarray:
    """Subject s's starting inverse mass block ``cov`` extended by its toe log-values when ``init`` has them
    (``toe_resonance_per_subject``; their own block, :data:`TOE_START_VARIANCE` each)."""
    if toe_subject_site(s) not in init:
        return cov
    n_toe = np.size(init[toe_subject_site(s)])
    return np.block([[cov, np.zeros((len(cov), n_toe))],
                     [np.zeros((n_toe, len(cov))), TOE_START_VARIANCE * np.eye(n_toe)]])


def start_from_fits(
    theta: np.ndarray, eps: np.ndarray, am_eps: np.ndarray, prior: PopulationPrior, varying: np.ndarray,
    centred: np.ndarray, discrepancy: str = "none", toe_resonance: bool = False, am_basis: int = 0,
    toe_start: np.ndarray | None = None, pairs: tuple = (), whiten: Whitening | None = None,
) -> dict:
    """Initial values from per-subject fits: θ (S, P); errors ε (..., S, A) in the likelihood's noise units
    (LsqFit.epsilon) and ε_am (..., S).

    Leading axes of ε and ε_am (postures of a joint model) give noise scales per posture.
    ``am_basis``: basis functions of the apparent-mass discrepancy (0 without it), started at δ = 0.
    ``toe_start`` (..., S, 2): the fits' log f_r and log ζ of the toes, whose medians over subjects start
    the toe resonance (without them: the prior medians). ``pairs``: the additive pairs among the varying
    parameters, whose sites hold their values v (:func:`~.hierarchical.theta_from_pair_values`). ``whiten``: the
    sites' shrinkage coordinates (:func:`~.hierarchical.theta_from_whitened`); None: the fixed centring ``centred``.
    """
    mu = theta.mean(axis=0)
    tau = np.clip(theta[:, varying].std(axis=0), 0.05, 2 * prior.tau_scale[varying])
    values = pair_values_from_theta(theta[:, varying], pairs)
    tilde = np.asarray(tilde_from_theta(values, mu[varying], tau, centred) if whiten is None
                       else whitened_from_theta(values, mu[varying], tau, whiten.sd, whiten.loc))
    sigma_t, sigma_am = noise_start(eps, am_eps)
    init = {"mu": mu, "tau_re": tau, "sigma_t": sigma_t}
    for s in range(theta.shape[0]):
        init[subject_site(s)] = tilde[s]
    if sigma_am is not None:
        init["sigma_am"] = sigma_am
    if discrepancy == "gain":
        init["gain_sd"] = np.full(sigma_t.shape, 0.05)
        init["gain_slope_sd"] = np.full(sigma_t.shape, 0.05)
    if toe_resonance:
        for i, (site, (loc, _)) in enumerate(toe_resonance_prior().items()):
            start = loc if toe_start is None else np.median(toe_start[..., i], axis=-1)
            init[site] = np.broadcast_to(np.exp(start), sigma_t.shape[:-1]).copy()
    if am_basis and "sigma_am" in init:
        init[am_discrepancy.SITE] = np.zeros(np.shape(init["sigma_am"]) + (am_basis, 2))
    return init


#: starting variance of every toe-resonance site in the dense mass (log scale; the prior sds are 0.12 for f_r and 0.6
#: for ζ), whether it sits in the population block or, per subject, in that subject's block
TOE_START_VARIANCE = 0.01


def initial_inverse_mass(
    fisher: np.ndarray, init: dict, varying: np.ndarray, centred: np.ndarray, prior: PopulationPrior, n_obs: int,
    delta_var_varying: np.ndarray | None = None, pairs: tuple = (), whiten: Whitening | None = None,
) -> dict[tuple[str, ...], np.ndarray]:
    """Starting inverse mass matrix (approximate posterior covariance) from the LSQ fits.

    Per subject, in the sampled coordinates θ̃ (θ = μ + τ^(1−c)(θ̃ − cμ)):
    precision D·F·D + diag(τ^(−2c)), F the Gauss–Newton information of the varying
    parameters, D = diag(τ^(1−c)). Population-level sites get a diagonal guess (log
    scale for τ and the noise scales; posture offsets δ of a joint model get twice
    the variance of μ, or ``delta_var_varying`` (V,) for the varying parameters). ``fisher``: (S, P, P)
    per-subject information (summed over postures for a joint model). Warm-up adaptation refines all of it; a
    good start shortens the early, costly trees. With additive ``pairs`` F is taken to the pairs' values v,
    GᵀFG with G = ∂θ/∂v at the start. With ``whiten`` the sites are the shrinkage coordinates u: D = diag(s) and
    the prior precision (s/τ)² (:func:`~.hierarchical.theta_from_whitened`), and a parameter counts as centred
    where c* > ½ at the start's τ.
    """
    tau = init["tau_re"]
    mu_v = np.asarray(init["mu"])[varying] if "mu" in init else None  # used only with pairs or ``whiten``
    if whiten is None:
        d, prior_prec = tau ** (1 - centred), tau ** (-2 * centred)
        values_of = lambda site: mu_v + d * (site - centred * mu_v)  # noqa: E731
    else:
        d, centred = (np.asarray(x) for x in shrinkage(tau, whiten.sd))
        prior_prec = (d / tau) ** 2
        values_of = lambda site: np.asarray(theta_from_whitened(site, mu_v, tau, whiten.sd, whiten.loc))  # noqa: E731
    out: dict[tuple[str, ...], np.ndarray] = {}
    n_sub = fisher.shape[0]
    for s in range(n_sub):
        f_vv = fisher[s][np.ix_(varying, varying)]
        if pairs:
            g = pair_jacobian(values_of(init[subject_site(s)]), pairs)
            f_vv = g.T @ f_vv @ g
        prec = d[:, None] * f_vv * d[None, :] + np.diag(prior_prec)
        cov = with_toe_block(np.linalg.inv(prec), init, s)  # the block holds the toe values too (sampling.mass_blocks)
        out[subject_block(s, init)] = 0.5 * (cov + cov.T)
    pooled_info = np.einsum("sjj->j", fisher) + prior.scale**-2
    var_mu = 1.0 / pooled_info
    var_mu[varying] = np.where(centred > 0.5, tau**2 / n_sub, prior.scale[varying] ** 2)
    var_log_tau = np.where(centred > 0.5, 1.0 / (2 * n_sub), 0.5)
    pop = [var_mu, var_log_tau, np.full(np.size(init["sigma_t"]), 1.0 / max(n_obs, 1))]
    extra = tuple(k for k in OPTIONAL_POPULATION_SITES if k in init)
    for k in extra:  # log-scale variances: noise scales are sharp; gain spreads are learned from 21 subjects
        if k == "delta":
            var_delta = 2.0 * var_mu
            if delta_var_varying is not None:
                var_delta[varying] = delta_var_varying
            pop.append(np.tile(var_delta, np.shape(init[k])[0]))
        elif k.startswith("rho"):  # logit scale
            pop.append(np.full(np.size(init[k]), 0.1))
        elif k.startswith("toe_"):
            pop.append(np.full(np.size(init[k]), TOE_START_VARIANCE))
        elif k == am_discrepancy.SITE:  # weights of δ; 21 subjects' curves pin the shared misfit down
            pop.append(np.full(np.size(init[k]), 0.01))
        else:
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


PREDICTIVE_KEYS = ("t_subject", "t_cohort_mean", "t_new_subject", "t_rep", "t_expected", "am_subject",
                   "am_cohort_mean", "am_new_subject")


def toe_predictive_values(samples: dict, take, n: int, n_sub: int):
    """Per kept draw: the subjects' toe f_r and ζ (n, S) each, and (f_r, ζ, their log-spreads) (n, 4).

    Without per-subject values every subject has the population's and the spreads are 0;
    without a toe resonance all are ones and zeros (unused).
    """
    if "toe_fr_hz" not in samples:
        return jnp.ones((n, n_sub)), jnp.ones((n, n_sub)), jnp.concatenate([jnp.ones((n, 2)), jnp.zeros((n, 2))], 1)
    pop = [take(k) for k in TOE_SUBJECT_SITES]
    per_subject = [take(v) if v in samples else jnp.broadcast_to(p[:, None], (n, n_sub))
                   for p, (_, v) in zip(pop, TOE_SUBJECT_SITES.values())]
    spread = [take(sd) if sd in samples else jnp.zeros(n) for sd, _ in TOE_SUBJECT_SITES.values()]
    return per_subject[0], per_subject[1], jnp.stack(pop + spread, axis=1)


def posterior_predictive(
    model: str, posture: str, samples: dict, obs: Observations, freqs_full: np.ndarray,
    n_keep: int, seed: int, use_am: bool,
    estimator: tuple[np.ndarray, np.ndarray | None] | None = None,
) -> xr.Dataset:
    """Thinned posterior predictive, stored as float32 real/imaginary parts.

    Per kept draw: replicated observations (model + white noise of sd σ_t per real or imaginary part) in the
    band, about what the H1 estimator measures
    of the subject's model where the run models it (``estimator``: hierarchical.estimator_nodes's nodes and
    stencil; that expectation is also stored, as ``t_expected``), else about the model itself; noise-free
    model curves per subject, their cohort mean, and a new subject drawn from the
    population (cohort-mean body mass) on the data's full frequency grid and on
    the apparent-mass grid. With ``toe_fr_hz`` in the draws (``toe_resonance``) the
    toes' curves include the soft-tissue factor (``toe_resonance_per_subject``: each
    subject's own; a new subject's drawn from the subjects' spread); with ``am_delta`` (``am_discrepancy``)
    the apparent-mass curves include the fitted discrepancy factor 1 + δ(f).
    """
    fn = jax.vmap(get_model(model).response_function(posture), in_axes=(0, 0, None))
    n_chain, n_draw = samples["mu"].shape[:2]
    step = max(1, int(np.ceil(n_chain * n_draw / n_keep)))
    draw_idx = np.arange(0, n_draw, step)
    freqs_am = obs.freqs_am if use_am else np.zeros(0)
    stencil = None if estimator is None else estimator[1]
    nodes = np.zeros(0) if stencil is None else np.asarray(estimator[0])
    f_all = jnp.asarray(np.concatenate([freqs_full, nodes, freqs_am]))
    n_full = len(freqs_full)
    n_t = n_full + len(nodes)  # the transmissibility's frequencies in f_all: the full grid, then the nodes
    band_idx = jnp.asarray(np.searchsorted(freqs_full, obs.freqs))
    mass = jnp.asarray(obs.body_mass)
    mean_mass = jnp.full((1,), float(obs.body_mass.mean()))

    toe = obs.areas.index("toes") if "toe_fr_hz" in samples else -1
    with_delta = use_am and am_discrepancy.SITE in samples
    basis = jnp.asarray(am_discrepancy.spline_basis(freqs_am, samples[am_discrepancy.SITE].shape[-2])
                        if with_delta else np.zeros((len(freqs_am), 1)))

    def one(args):
        theta, mu, tau, sigma_t, toe_fr, toe_zeta, toe_new, delta_w, key = args
        k1, k2, k3 = jax.random.split(key, 3)
        t, am = fn(theta, mass, f_all)
        t_new, am_new = fn((mu + tau * jax.random.normal(k1, mu.shape))[None], mean_mass, f_all)
        if toe >= 0:  # the subjects' own f_r and ζ (S,); a new subject's drawn about the population's
            fr_new, zeta_new = toe_new[:2] * jnp.exp(toe_new[2:] * jax.random.normal(k3, (2,)))
            t = with_soft_tissue(t, f_all, toe, toe_fr[:, None], toe_zeta[:, None])
            t_new = with_soft_tissue(t_new, f_all, toe, fr_new, zeta_new)
        shape = (theta.shape[0], band_idx.shape[0], t.shape[-1])
        noise = white_complex_noise(k2, shape, sigma_t)
        am_factor = am_discrepancy.factor(basis, delta_w) if with_delta else 1.0
        t_full, am_sub, am_new = t[:, :n_full], am[:, n_t:] * am_factor, am_new[0, n_t:] * am_factor
        t_band = (t_full[:, band_idx] if stencil is None
                  else through_estimator(jnp.asarray(stencil), t[:, n_full:n_t]))
        return (t_full, t_full.mean(0), t_new[0, :n_full], t_band + noise, t_band,
                am_sub, am_sub.mean(0), am_new)

    def take(name):
        return jnp.asarray(samples[name][:, draw_idx]).reshape((-1,) + samples[name].shape[2:])

    keys = jax.random.split(jax.random.PRNGKey(seed + 1), n_chain * len(draw_idx))
    toe_fr, toe_zeta, toe_new = toe_predictive_values(samples, take, len(keys), len(obs.subjects))
    delta_w = take(am_discrepancy.SITE) if with_delta else jnp.zeros((len(keys), 1, 2))
    res = jax.jit(lambda a: jax.lax.map(one, a))(
        (take("theta"), take("mu"), take("tau"), take("sigma_t"), toe_fr, toe_zeta, toe_new, delta_w, keys))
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
    if stencil is not None:
        layout["t_expected"] = ("t_expected", cd + ["subject", "frequency", "area"])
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
    design_sd: np.ndarray  # (P,) layout.design_subject_sd: what one subject's data leave of each log-value
    centring: np.ndarray  # (P,) layout.centring_by_design: 1 centred, 0 non-centred
    varying: np.ndarray
    use_am: bool
    lsq_seconds: float
    area_mask: np.ndarray  # (A,) 1.0 for the areas the likelihood fits
    mu_informed: np.ndarray | None = None  # (P,) or per posture (n_post, P): population_informed
    inputs: ModelInputs | None = None  # what ``model_fn`` closes over (one posture)
    pairs: tuple = ()  # additive pairs (i, j, log a), positions in ``varying`` (hierarchical.theta_from_pair_values)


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
    whiten = Whitening(design_sd[varying], prior.loc[varying])
    inputs = model_inputs(obs, cfg, centred, varying, pairs, whiten)
    model_fn = make_numpyro_model(m.response_function(cfg.posture), prior, inputs, cfg)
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
                                                    sheared_inputs(inputs, sh), cfg),
            init, varying, m.n_params, len(obs.subjects), log)
        inputs = inputs if shear is None else sheared_inputs(inputs, shear)
    inv_mass = None
    if init is not None and cfg.dense_mass:
        n_obs = 2 * obs.t.shape[0] * obs.t.shape[1]
        fisher = np.array([f.fisher for f in lsq.subjects])
        inv_mass = initial_inverse_mass(fisher, init, varying, centred, prior, n_obs=n_obs, pairs=inputs.pairs,
                                        whiten=whiten)
        inv_mass = with_toe_start(inv_mass, None if shear is None else shear.toe_variance)  # the mode's
    return SamplerSetup(obs, prior, model_fn, init, inv_mass, lsq, design_sd, centring, varying, use_am, lsq_seconds,
                        area_mask, population_informed(lsq, prior.scale), inputs, inputs.pairs)


#: posterior variables written to the run file, with their dimensions after (chain, draw)
POSTERIOR_DIMS = {"mu": ["parameter"], "tau": ["parameter"], "omega": ["parameter"],
                  "theta": ["subject", "parameter"], "sigma_t": ["area"], "sigma_am": [],
                  "gain_sd": ["area"], "gain_slope_sd": ["area"],
                  "toe_fr_hz": [], "toe_zeta": [], "toe_fr_sd": [], "toe_zeta_sd": [],
                  "toe_fr_subject_hz": ["subject"], "toe_zeta_subject": ["subject"],
                  am_discrepancy.SITE: ["am_basis_hz", "part"]}


def am_discrepancy_coords(obs: Observations, cfg: RunConfig) -> dict:
    """Coordinates of the apparent-mass discrepancy weights (none without it)."""
    if not cfg.am_discrepancy or obs.am is None:
        return {}
    return {"am_basis_hz": am_discrepancy.basis_centres_hz(obs.freqs_am, cfg.am_discrepancy_basis),
            "part": ["re", "im"]}


def observed_group(obs: Observations, use_am: bool) -> xr.Dataset:
    """Observed band transmissibility (and apparent mass) as real/imaginary parts."""
    coords = {"subject": list(obs.subjects), "area": list(obs.areas), "frequency": obs.freqs,
              "frequency_am": obs.freqs_am}
    observed = _complex_parts("transmissibility", obs.t, ["subject", "frequency", "area"], coords, float)
    if use_am:
        am_dims = ["subject", "frequency_am"] if obs.am_per_subject else ["frequency_am"]
        observed |= _complex_parts("apparent_mass", obs.am, am_dims, coords, float)
    return xr.Dataset(observed)


def coherence_array(obs: Observations) -> xr.DataArray:
    return xr.DataArray(obs.coherence.astype(np.float32), dims=["subject", "frequency", "area"],
                        coords={"subject": list(obs.subjects), "frequency": obs.freqs, "area": list(obs.areas)})


def pair_arrays(setup: SamplerSetup, per_parameter: Callable) -> dict:
    """The additive pairs as per-parameter arrays: on each pair's stronger element, the weaker one's index
    (``additive_pair_partner``, −1 elsewhere) and a (``additive_pair_a``, averaged over postures; 0 elsewhere)."""
    partner = np.full(len(setup.design_sd), -1)
    weight = np.zeros(len(setup.design_sd))
    for i, j, log_a in setup.pairs:
        partner[setup.varying[i]] = setup.varying[j]
        weight[setup.varying[i]] = np.exp(np.mean(log_a))
    return {"additive_pair_partner": per_parameter(partner), "additive_pair_a": per_parameter(weight)}


def constant_group(obs: Observations, setup: SamplerSetup, names: list[str]) -> xr.Dataset:
    """Inputs a report needs besides the draws: body masses, coherence, priors, random-effect layout."""
    subjects = list(obs.subjects)
    par = {"parameter": names}

    def per_parameter(v):
        return xr.DataArray(np.asarray(v), dims=["parameter"], coords=par)

    out = {
        "body_mass_kg": xr.DataArray(obs.body_mass, dims=["subject"], coords={"subject": subjects}),
        "coherence": coherence_array(obs),
        "prior_mu_loc": per_parameter(setup.prior.loc),
        "prior_mu_scale": per_parameter(setup.prior.scale),
        "prior_tau_scale": per_parameter(setup.prior.tau_scale),
        "design_sd": per_parameter(setup.design_sd),
        "centring": per_parameter(setup.centring),
        "random_effect": per_parameter(np.isin(np.arange(len(names)), setup.varying).astype(int)),
        **pair_arrays(setup, per_parameter),
        "area_fitted": xr.DataArray(setup.area_mask.astype(int), dims=["area"], coords={"area": list(obs.areas)}),
    }
    return xr.Dataset(out)


def run_attributes(cfg: RunConfig, ds: xr.Dataset, source: str, data_sha256: str, timings: dict) -> dict:
    """Attributes stored on every group: configuration, provenance, timings."""
    return {
        "bayesfoot_version": __version__,
        "run_config": cfg.to_json(),
        "model": cfg.model,
        "posture": cfg.posture,
        "band_hz": json.dumps(list(cfg.band_hz)),
        "data_source": str(source),
        "data_sha256": data_sha256,
        "synthetic": int(is_synthetic(ds)),
        "data_title": str(ds.attrs.get("title", "")),
        **{k: round(v, 2) for k, v in timings.items()},
        "predictive_storage": "thinned draws, float32 real/imag parts",
    }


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
    log(f"NUTS: {cfg.chains} chains x ({cfg.warmup} warm-up + {cfg.draws} draws), model {cfg.model}, "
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
        return sample_model(setup.model_fn, cfg, setup.init, setup.inverse_mass, monitor if progress else None)
    finally:
        monitor.close()


def sample_model(model_fn, cfg: RunConfig, init: dict | None, inverse_mass: dict | None,
                 progress: Report | bool | None) -> tuple[dict, dict, float]:
    """NUTS on ``model_fn``: (samples by chain, sampler statistics, seconds).

    ``progress``: as :func:`~bayesfoot.inference.sampling.run_nuts`'s."""
    t1 = time.perf_counter()
    mcmc = run_nuts(model_fn, cfg, init_values=init, inverse_mass=inverse_mass, progress=progress)
    samples = jax.block_until_ready(mcmc.get_samples(group_by_chain=True))  # JAX dispatches asynchronously
    t_sample = time.perf_counter() - t1
    extra = mcmc.get_extra_fields(group_by_chain=True)
    stats = {"diverging": extra["diverging"], "n_steps": extra["num_steps"], "energy": extra["energy"],
             "acceptance_rate": extra["accept_prob"], "step_size": extra["adapt_state.step_size"]}
    return ({k: np.asarray(v) for k, v in samples.items()}, {k: np.asarray(v) for k, v in stats.items()}, t_sample)


def assemble(posterior: dict, dims: dict, stats: dict, log_lik: np.ndarray, coords: dict, groups: dict,
             attrs: dict) -> az.InferenceData:
    """InferenceData from draws, sampler statistics, per-subject log-likelihood and extra groups."""
    dims = {k: v for k, v in dims.items() if k in posterior} | {"log_lik": ["subject"]}
    idata = az.from_dict(posterior=posterior, sample_stats=stats, log_likelihood={"log_lik": log_lik},
                         coords=coords, dims=dims)
    for name, group in groups.items():
        idata.add_groups({name: group})
    for group in idata.groups():
        idata[group].attrs.update(attrs)
    return idata


def calibrate(
    ds: xr.Dataset, cfg: RunConfig, source: str = "data", data_sha256: str = "", progress: bool = True,
    log: Callable[[str], None] = say,
) -> az.InferenceData:
    """Fit the hierarchical model of one posture (or all, ``posture="all"``) and return the InferenceData.

    ``log`` gets each stage (``stage: ...``) and the run's notes; ``progress``: the chains' progress too
    (:func:`sample_posterior`).

    Every group's ``diagnostics`` attribute holds the run's convergence verdict
    (:func:`bayesfoot.inference.verdict.stored_diagnostics` reads it).
    """
    cfg, choice, fits = with_chosen_components(ds, cfg, source, log)
    if cfg.posture == ALL_POSTURES:
        from bayesfoot.inference.joint import calibrate_joint

        idata = calibrate_joint(ds, cfg, source=source, data_sha256=data_sha256, progress=progress, log=log,
                                lsq_starts=fits)
    else:
        idata = calibrate_posture(ds, cfg, source, data_sha256, progress, log, None if fits is None else fits[0])
    if choice is not None:
        for group in idata.groups():
            idata[group].attrs[components.ATTR] = choice.to_json()
    return idata


def with_chosen_components(ds: xr.Dataset, cfg: RunConfig, source: str, log: Callable[[str], None]
                           ) -> tuple[RunConfig, components.ComponentChoice | None, list[LsqResult] | None]:
    """``cfg`` with the optional components left at their defaults chosen for ``ds`` (:mod:`.components`), the
    choice, and the least-squares fits per posture under the returned ``cfg`` (both None when there was nothing
    to choose)."""
    if not set(components.CHOSEN) & set(cfg.defaulted):
        return cfg, None, None
    m = get_model(cfg.model)
    if cfg.posture == ALL_POSTURES:
        from bayesfoot.inference.joint import joint_postures

        postures = joint_postures(ds, source)
    else:
        postures = (cfg.posture,)
    per_posture = [(p, observations_from_dataset(ds, p, cfg.band_hz, m.outputs, source=source,
                                                 stride=cfg.frequency_stride)) for p in postures]
    use_am = cfg.use_apparent_mass and all(o.am is not None for _, o in per_posture)
    area_mask = fitted_area_mask(per_posture[0][1].areas, cfg.exclude_areas)
    if not any(components.compared(cfg, per_posture[0][1], area_mask, use_am)):
        return cfg, None, None
    stage(log, "choosing the optional components (least squares with and without them)")
    choice, fits = components.choose_components(cfg, per_posture, area_mask, use_am, LSQ_NOISE_PASSES)
    log(components.describe(choice))
    return cfg.with_components(choice.chosen), choice, fits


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


def read_run(path: str | os.PathLike) -> az.InferenceData:
    """Open a run file; a missing or unreadable file gets a one-line :class:`BayesfootError`."""
    path = Path(path)
    if not path.is_file():
        raise BayesfootError(f"{path}: run file not found")
    try:
        return az.from_netcdf(str(path))
    except Exception as err:  # noqa: BLE001 - any reader failure means a bad file
        msg = f"{type(err).__name__}: {err}".splitlines()[0][:200]
        raise BayesfootError(f"{path}: cannot be read as an ArviZ run file: {msg}") from None


def write_run(idata: az.InferenceData, path: str | os.PathLike) -> Path:
    """Write the run file atomically (a temporary file renamed into place)."""
    return atomic_write(path, lambda tmp: idata.to_netcdf(str(tmp)))
