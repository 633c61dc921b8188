"""Identify an insole's k, c per region from transmissibility measured with it, the foot posterior held fixed.

The Bayesian version of thesis Tables 18–19. The insole is the exact series
layer of MODEL.md §6, viscous per region (heel, forefoot, toes):
z = k + iωc with log k, log c sampled, so k, c > 0 by construction (the
thesis's static-limit formula gave negative values).

Foot posterior held fixed ("cut" / modular inference): the barefoot run's
posterior is not updated by the insole data. For each of J fixed foot
posterior draws θ^(j) the insole posterior p(insole | y, θ^(j)) is sampled
(one NUTS run over J independent copies), and the J sets of draws are pooled:

    p_cut(insole | y) = ∫ p(insole | y, θ) p(θ | barefoot data) dθ ≈ (1/J) Σ_j p(insole | y, θ^(j))

θ_s^(j) is the subject's own posterior draw when the data's subjects are in the
run file (``foot="subject"``), else a new subject θ = μ + τ⊙z of the population
(``foot="population"``, which adds the between-subject spread to the insole's
uncertainty). This propagates the foot's uncertainty into the insole's. (A
mixture likelihood (1/J)Σ_j p(y | θ^(j), insole) — full Bayes by importance
sampling — was tried first and rejected: with sharp data one foot draw takes
all the weight and the insole intervals are too narrow and biased.) The
likelihood is complex Gaussian per area with its own σ_t, as in the barefoot
model. ``foot_share`` reports how much of each insole parameter's posterior
variance comes from the foot draws (between-draw variance / total).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import xarray as xr
from jax.flatten_util import ravel_pytree
from numpyro.infer import MCMC, NUTS
from numpyro.infer.util import potential_energy

from bayesfoot import __version__
from bayesfoot._jax import float64
from bayesfoot.data.schema import is_synthetic
from bayesfoot.design.population import RunPosterior, design_response_function, draw_indices
from bayesfoot.errors import BayesfootError
from bayesfoot.inference.observations import Observations, observations_from_dataset
from bayesfoot.inference.potential import hessian_vector_product, minimise
from bayesfoot.models import get_model
from bayesfoot.models.insole import REGIONS, Insole

FOOT_MODES = ("auto", "subject", "population")


class IdentifyConfig(NamedTuple):
    """Priors and sampler settings of the insole identification (units in the names)."""

    band_hz: tuple[float, float] | None = None  # default: the barefoot run's band
    n_foot_draws: int = 12
    foot: str = "auto"
    prior_k_median_n_per_m: float = 3.0e5
    prior_c_median_ns_per_m: float = 100.0
    prior_log_sd: float = 2.0  # central 95 % prior interval: median ×/÷ e^(1.96·2) ≈ 50
    sigma_scale: float = 0.1
    warmup: int = 200
    draws: int = 200
    max_tree_depth: int = 8
    seed: int = 0
    target_accept: float = 0.85


def foot_draws(run: RunPosterior, obs: Observations, cfg: IdentifyConfig) -> tuple[np.ndarray, str]:
    """Fixed foot log-parameters (J, S, P) for the data's subjects, and the mode used."""
    mode = cfg.foot
    if mode not in FOOT_MODES:
        raise BayesfootError(f"unknown foot mode {mode!r}; expected one of {', '.join(FOOT_MODES)}")
    known = set(run.subjects)
    matched = all(s in known for s in obs.subjects)
    if mode == "auto":
        mode = "subject" if matched else "population"
    if mode == "subject" and not matched:
        missing = [s for s in obs.subjects if s not in known]
        raise BayesfootError(
            f"subjects {', '.join(missing[:5])} of the insole data are not in the barefoot run file; "
            "use --foot population")
    idx = draw_indices(run.n_draws, cfg.n_foot_draws)
    if mode == "subject":
        cols = [run.subjects.index(s) for s in obs.subjects]
        return run.theta[idx][:, cols, :], mode
    z = np.random.default_rng(cfg.seed + 7).standard_normal((cfg.n_foot_draws, len(obs.subjects), run.mu.shape[1]))
    return run.mu[idx][:, None, :] + run.tau[idx][:, None, :] * z, mode


def subject_loglik(response_fn, thetas, masses, freqs, t_obs, insole: Insole, sigma):
    """log p(y_s | θ_s, insole, σ) per subject: (S,). ``thetas`` (S, P), ``t_obs`` complex (S, F, A)."""
    batched = jax.vmap(response_fn, in_axes=(0, 0, None, None))
    t, _ = batched(thetas, masses, freqs, insole)
    r2 = jnp.abs(t - t_obs) ** 2
    ll = -0.5 * r2 / sigma**2 - 2 * jnp.log(sigma) - jnp.log(2 * jnp.pi)
    return ll.sum(axis=(1, 2))


def make_insole_model(response_fn, thetas, masses, freqs, t_obs, cfg: IdentifyConfig) -> Callable:
    """NumPyro model of J independent copies of the insole posterior, copy j given foot draws θ^(j) (S, P).

    Sites log_k, log_c (J, 3), σ_t (J, A): the joint density factorises over j, so
    one NUTS run samples every p(insole | y, θ^(j)) at once (one compilation, the
    responses of all copies vectorised).
    """
    thetas, masses, freqs, t_obs = (jnp.asarray(v) for v in (thetas, masses, freqs, t_obs))
    n_j, n_area = thetas.shape[0], t_obs.shape[-1]
    loc_k, loc_c = np.log(cfg.prior_k_median_n_per_m), np.log(cfg.prior_c_median_ns_per_m)

    def one(theta_j, log_k, log_c, sigma):
        ins = Insole(k=jnp.exp(log_k), c=jnp.exp(log_c), eta=jnp.zeros(3))
        return subject_loglik(response_fn, theta_j, masses, freqs, t_obs, ins, sigma).sum()

    def model():
        log_k = numpyro.sample("log_k", dist.Normal(jnp.full((n_j, 3), loc_k), cfg.prior_log_sd))
        log_c = numpyro.sample("log_c", dist.Normal(jnp.full((n_j, 3), loc_c), cfg.prior_log_sd))
        sigma = numpyro.sample("sigma_t", dist.HalfNormal(jnp.full((n_j, n_area), cfg.sigma_scale)))
        numpyro.deterministic("k", jnp.exp(log_k))
        numpyro.deterministic("c", jnp.exp(log_c))
        numpyro.factor("likelihood", jax.vmap(one)(thetas, log_k, log_c, sigma).sum())

    return model


def posterior_mode(potential: Callable, flat0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mode (L-BFGS on the unconstrained potential) and a diagonal inverse mass there.

    Starting NUTS at the prior would spend most of the warm-up walking from the
    prior to a posterior thousands of times narrower. The inverse mass is
    1 / diag(Hessian) of the potential, by central differences of its gradient.
    """
    x, _, vg = minimise(potential, np.asarray(flat0, dtype=float), max_iter=1000)
    hess_diag = np.array([hessian_vector_product(vg, x, e)[i] for i, e in enumerate(np.eye(len(x)))])
    return x, 1.0 / np.clip(hess_diag, 1e-8, None)


def foot_share(samples: np.ndarray) -> np.ndarray:
    """Share of posterior variance from the foot draws: var of per-draw means / total var. (J, N, …) → (…)."""
    between = samples.mean(axis=1).var(axis=0)
    total = samples.reshape((-1,) + samples.shape[2:]).var(axis=0)
    return between / np.where(total > 0, total, 1.0)


@float64
def identify_insole(
    ds: xr.Dataset, run: RunPosterior, cfg: IdentifyConfig, source: str = "data", progress: bool = True,
    log: Callable[[str], None] = print,
) -> az.InferenceData:
    """Cut posterior of the insole's k, c per region given insole measurements ``ds`` and the barefoot ``run``.

    The posterior's ``chain`` dimension indexes the fixed foot draw (one NUTS chain each).
    """
    m = get_model(run.model)
    band = tuple(cfg.band_hz) if cfg.band_hz is not None else run.band_hz
    if band[0] < run.band_hz[0] - 1e-9 or band[1] > run.band_hz[1] + 1e-9 or not 0 < band[0] < band[1]:
        raise BayesfootError(
            f"band {band[0]:g}-{band[1]:g} Hz lies outside the model's calibrated range "
            f"{run.band_hz[0]:g}-{run.band_hz[1]:g} Hz (run file band_hz)")
    for name, v in (("warmup", cfg.warmup), ("draws", cfg.draws), ("foot draws", cfg.n_foot_draws)):
        if v < 1:
            raise BayesfootError(f"{name} must be at least 1, got {v}")
    obs = observations_from_dataset(ds, run.posture, band, m.outputs, source=source)
    thetas, mode = foot_draws(run, obs, cfg)
    fn = design_response_function(run)
    model = make_insole_model(fn, thetas, obs.body_mass, obs.freqs, obs.t, cfg)
    n_j = cfg.n_foot_draws
    log(f"insole identification: {len(obs.subjects)} subjects, {len(obs.freqs)} frequencies "
        f"{obs.freqs[0]:g}-{obs.freqs[-1]:g} Hz, {n_j} fixed foot draws ({mode}), "
        f"NUTS {cfg.warmup} warm-up + {cfg.draws} draws")
    log("  start: posterior mode of every copy (L-BFGS on the NumPyro potential) ...")
    # Unconstrained coordinates: log k, log c as sampled, log σ_t; everything jitted (no eager model runs).
    start = {"log_k": jnp.full((n_j, 3), np.log(cfg.prior_k_median_n_per_m)),
             "log_c": jnp.full((n_j, 3), np.log(cfg.prior_c_median_ns_per_m)),
             "sigma_t": jnp.full((n_j, len(m.outputs)), np.log(cfg.sigma_scale))}
    flat0, unravel = ravel_pytree(start)

    def potential(flat):
        return potential_energy(model, (), {}, unravel(flat))

    t0 = time.perf_counter()
    x_mode, inv_mass = posterior_mode(potential, np.asarray(flat0))
    log(f"  mode found in {time.perf_counter() - t0:.0f} s; NUTS ...")
    kernel = NUTS(potential_fn=jax.jit(potential), target_accept_prob=cfg.target_accept,
                  inverse_mass_matrix=jnp.asarray(inv_mass), max_tree_depth=cfg.max_tree_depth)
    mcmc = MCMC(kernel, num_warmup=cfg.warmup, num_samples=cfg.draws, num_chains=1, progress_bar=progress)
    mcmc.run(jax.random.PRNGKey(cfg.seed), init_params=jnp.asarray(x_mode), extra_fields=("diverging",))
    flat = np.asarray(mcmc.get_samples())  # (N, dim) unconstrained
    z = jax.vmap(unravel)(jnp.asarray(flat))
    # (N, J, ...) → chains = foot draws: (J, N, ...)
    samples = {"log_k": z["log_k"], "log_c": z["log_c"], "k": jnp.exp(z["log_k"]), "c": jnp.exp(z["log_c"]),
               "sigma_t": jnp.exp(z["sigma_t"])}
    samples = {k: np.moveaxis(np.asarray(v), 1, 0) for k, v in samples.items()}
    div = np.asarray(mcmc.get_extra_fields()["diverging"])
    diverging = np.broadcast_to(div[None], (n_j, div.shape[0]))
    region_dims = ["region"]
    idata = az.from_dict(
        posterior=samples,
        sample_stats={"diverging": diverging},
        coords={"region": list(REGIONS), "area": list(m.outputs)},
        dims={"log_k": region_dims, "log_c": region_dims, "k": region_dims, "c": region_dims, "sigma_t": ["area"]},
    )
    idata.add_groups(constant_data=xr.Dataset({
        "foot_share_log_k": xr.DataArray(foot_share(samples["log_k"]), dims=["region"],
                                         coords={"region": list(REGIONS)}),
        "foot_share_log_c": xr.DataArray(foot_share(samples["log_c"]), dims=["region"],
                                         coords={"region": list(REGIONS)}),
        "body_mass_kg": xr.DataArray(obs.body_mass, dims=["subject"], coords={"subject": list(obs.subjects)}),
    }))
    attrs = {
        "bayesfoot_version": __version__, "kind": "insole_identification", "model": run.model,
        "posture": run.posture, "band_hz": f"[{band[0]}, {band[1]}]", "barefoot_run": run.path,
        "foot_mode": mode, "n_foot_draws": n_j, "data_source": str(source),
        "synthetic": int(is_synthetic(ds) or run.synthetic), "config": str(cfg._asdict()),
        "chain_is_foot_draw": 1,
        "barefoot_convergence": run.convergence_note,
        "barefoot_failed_checks": int(run.failed_checks),
        "insole_layer": "viscous z = k + i*omega*c per region, in series with sole pads e, f, g (MODEL.md 6)",
    }
    for g in idata.groups():
        idata[g].attrs.update(attrs)
    return idata


def insole_summary(idata: az.InferenceData) -> list[dict]:
    """Median and 90 % interval of k [N/m] and c [N·s/m] per region."""
    post = idata.posterior
    rows = []
    for r in REGIONS:
        row = {"region": r}
        for v in ("k", "c"):
            x = post[v].sel(region=r).values.ravel()
            q05, q50, q95 = np.quantile(x, [0.05, 0.5, 0.95])
            row |= {f"{v}_median": float(q50), f"{v}_q05": float(q05), f"{v}_q95": float(q95)}
        rows.append(row)
    return rows
