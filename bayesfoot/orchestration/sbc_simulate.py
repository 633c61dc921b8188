"""One SBC replication: draw a population from the prior, simulate a SYNTHETIC dataset, fit, rank.

The generator is the fitted model's own joint distribution (MODEL.md §7 priors of
:class:`~bayesfoot.inference.config.RunConfig`, with the SBC configuration's
prior settings):
μ_j ~ N(log V0_j, log(n)/1.96), τ_j ~ HalfNormal(tau_scale), θ_sj = μ_j + τ_j·z_sj,
σ_t,a ~ HalfNormal(sigma_scale) per area, σ_am ~ HalfNormal(sigma_scale);
observations = model response (bayesfoot.models) + N(0, σ) on real and imaginary
parts — the likelihood's noise model exactly, without the gain discrepancy, the toe factor and the
apparent-mass discrepancy, which the replications' fits leave out. Every parameter varies between subjects,
in the generator and in the fit (unless the SBC configuration pools some, which it does not).

The fit uses the code path of ``bayesfoot sample``: ``prepare_sampler`` (least-
squares start, random-effect layout, dense mass) and ``run_nuts``.

A conjugate-normal ``toy`` replication (exact posterior, optionally mis-scaled)
exercises the same orchestration in tests at negligible cost.
"""

from __future__ import annotations

import os
import time

import numpy as np
import xarray as xr

from bayesfoot.orchestration.sbc_config import SbcConfig
from bayesfoot.orchestration.sbc_stats import rank_of_truth, thin


def replication_rng(seed: int, index: int, stream: int = 0) -> np.random.Generator:
    """Independent, reproducible random stream per (seed, replication, purpose)."""
    return np.random.default_rng(np.random.SeedSequence([seed, index, stream]))


def frequency_grid(spec: tuple[float, float, float]) -> np.ndarray:
    """(start, stop, step) [Hz] → inclusive grid."""
    lo, hi, step = spec
    return np.arange(lo, hi + step / 2, step)


# --------------------------------------------------------------------------- model replications


def draw_population(prior, n_area: int, sigma_scale: float, rng: np.random.Generator) -> dict:
    """Population parameters from the prior: μ (log scale), τ, σ_t (per area), σ_am."""
    mu = prior.loc + prior.scale * rng.standard_normal(prior.loc.shape)
    tau = np.abs(prior.tau_scale * rng.standard_normal(prior.loc.shape))
    sigma_t = np.abs(sigma_scale * rng.standard_normal(n_area))
    sigma_am = float(abs(sigma_scale * rng.standard_normal()))
    return {"mu": mu, "tau": tau, "sigma_t": sigma_t, "sigma_am": sigma_am}


def draw_subjects(truth: dict, n_subjects: int, body_mass_kg: tuple[float, float], rng: np.random.Generator):
    """Subject log-parameters θ_s = μ + τ·z_s and body masses [kg] (normal, clipped to 45–120 kg)."""
    z = rng.standard_normal((n_subjects, truth["mu"].shape[0]))
    theta = truth["mu"] + truth["tau"] * z
    mass = np.clip(body_mass_kg[0] + body_mass_kg[1] * rng.standard_normal(n_subjects), 45.0, 120.0)
    return theta, mass


def simulate_dataset(
    model: str, posture: str, theta: np.ndarray, mass: np.ndarray, truth: dict,
    freqs: np.ndarray, freqs_am: np.ndarray, rng: np.random.Generator, title: str,
) -> xr.Dataset:
    """Area-level SYNTHETIC dataset in the measurement schema: response + complex Gaussian noise."""
    from bayesfoot.data.schema import build_dataset, validate
    from bayesfoot.models import get_model

    m = get_model(model)
    fn = m.response_function(posture)
    n_s, n_f, n_a = theta.shape[0], len(freqs), len(m.outputs)
    f_all = np.concatenate([freqs, freqs_am])
    t = np.zeros((n_s, 1, n_a, n_f), complex)
    am = np.zeros((n_s, 1, len(freqs_am)), complex)
    for s in range(n_s):
        tt, aa = fn(theta[s], mass[s], f_all)
        t[s, 0] = np.asarray(tt)[:n_f].T
        am[s, 0] = np.asarray(aa)[n_f:]
    sig = truth["sigma_t"][None, None, :, None]
    t = t + sig * (rng.standard_normal(t.shape) + 1j * rng.standard_normal(t.shape))
    am = am + truth["sigma_am"] * (rng.standard_normal(am.shape) + 1j * rng.standard_normal(am.shape))
    ds = build_dataset(
        transmissibility=t, coherence=np.full(t.shape, 0.99), frequency=freqs,
        subjects=[f"SBC{s + 1:02d}" for s in range(n_s)], postures=[posture], locations=list(m.outputs),
        anthropometry={"body_mass_kg": mass}, apparent_mass=am, frequency_am=freqs_am,
        attrs={"synthetic": 1, "title": title, "source": "bayesfoot.orchestration.sbc_simulate (SYNTHETIC)"},
    )
    return validate(ds, source=title)


def _quiet(_msg: str) -> None:
    pass


def fit_model_replication(cfg, index: int) -> dict:
    """Simulate from the prior and fit with prepare_sampler + run_nuts; ranks of μ, τ, σ."""
    import jax
    from numpyro.diagnostics import effective_sample_size

    from bayesfoot.inference.priors import population_prior
    from bayesfoot.inference.run import prepare_sampler
    from bayesfoot.inference.sampling import run_nuts
    from bayesfoot.models import get_model

    m = get_model(cfg.model)
    rc = cfg.run_config(index)
    prior = population_prior(cfg.model, cfg.posture, cfg.prior_n, cfg.tau_scale)
    rng = replication_rng(cfg.seed, index)
    truth = draw_population(prior, len(m.outputs), cfg.sigma_scale, rng)
    theta, mass = draw_subjects(truth, cfg.n_subjects, cfg.body_mass_kg, rng)
    freqs, freqs_am = frequency_grid(cfg.freq_hz), frequency_grid(cfg.freq_am_hz)
    ds = simulate_dataset(cfg.model, cfg.posture, theta, mass, truth, freqs, freqs_am, rng,
                          f"SYNTHETIC SBC replication {index}")
    t0 = time.perf_counter()
    setup = prepare_sampler(ds, rc, source=f"SBC replication {index}", log=_quiet)
    mcmc = run_nuts(setup.model_fn, rc, init_values=setup.init, inverse_mass=setup.inverse_mass, progress=False)
    samples = {k: np.asarray(v) for k, v in jax.block_until_ready(mcmc.get_samples(group_by_chain=True)).items()}
    fit_s = time.perf_counter() - t0
    extra = mcmc.get_extra_fields(group_by_chain=True)
    names = list(m.param_names)
    varying = set(int(j) for j in setup.varying)

    def flat(x):  # (chain, draw, ...) → (chain·draw, ...)
        return x.reshape((-1,) + x.shape[2:])

    ranks: dict[str, int | None] = {}
    post = {"mu": thin(flat(samples["mu"]), cfg.n_rank_draws), "tau": thin(flat(samples["tau"]), cfg.n_rank_draws),
            "sigma_t": thin(flat(samples["sigma_t"]), cfg.n_rank_draws)}
    r_mu, r_tau = rank_of_truth(post["mu"], truth["mu"]), rank_of_truth(post["tau"], truth["tau"])
    for j, name in enumerate(names):
        ranks[f"mu[{name}]"] = int(r_mu[j])
        ranks[f"tau[{name}]"] = int(r_tau[j]) if j in varying else None  # pooled: τ ≡ 0 in the fit
    for a, area in enumerate(m.outputs):
        ranks[f"sigma_t[{area}]"] = int(rank_of_truth(post["sigma_t"][:, a], truth["sigma_t"][a]))
    if "sigma_am" in samples:
        ranks["sigma_am"] = int(rank_of_truth(thin(flat(samples["sigma_am"]), cfg.n_rank_draws), truth["sigma_am"]))
    ess_mu = np.asarray(effective_sample_size(samples["mu"]))
    depth = np.log2(np.asarray(extra["num_steps"]) + 1)
    return {
        "ranks": ranks,
        "truth": {"mu": truth["mu"].tolist(), "tau": truth["tau"].tolist(), "sigma_t": truth["sigma_t"].tolist(),
                  "sigma_am": truth["sigma_am"], "body_mass_kg": mass.tolist()},
        "posterior_mean_mu": flat(samples["mu"]).mean(axis=0).tolist(),
        "random_effects": [names[j] for j in sorted(varying)],
        "diagnostics": {
            "divergences": int(np.asarray(extra["diverging"]).sum()),
            "tree_depth_saturation": float(np.mean(depth >= rc.max_tree_depth - 1e-9)),
            "min_ess_mu": float(np.min(ess_mu)),
            "median_ess_mu": float(np.median(ess_mu)),
            "mean_leapfrog_steps": float(np.mean(np.asarray(extra["num_steps"]))),
        },
        "fit_seconds": round(fit_s, 2),
    }


# --------------------------------------------------------------------------- toy replications


def fit_toy_replication(cfg, index: int) -> dict:
    """Conjugate normal: μ ~ N(0, 1), y_i ~ N(μ, 1), i = 1..toy_n_obs; exact posterior draws.

    ``toy_posterior_scale`` ≠ 1 multiplies the posterior sd (a deliberately wrong
    "sampler"); ``toy_prior_scale`` ≠ 1 fits with a wrong prior sd. ``toy_delay_s``
    makes each replication last that long (orchestration tests).
    """
    rng = replication_rng(cfg.seed, index)
    mu = rng.standard_normal()
    y = mu + rng.standard_normal(cfg.toy_n_obs)
    prior_var = cfg.toy_prior_scale**2
    post_var = 1.0 / (1.0 / prior_var + cfg.toy_n_obs)
    post_mean = post_var * y.sum()
    draws = post_mean + cfg.toy_posterior_scale * np.sqrt(post_var) * rng.standard_normal(cfg.n_rank_draws)
    if cfg.toy_delay_s > 0:
        time.sleep(cfg.toy_delay_s)
    return {"ranks": {"mu": int(rank_of_truth(draws, mu))}, "truth": {"mu": float(mu)},
            "posterior_mean_mu": [float(post_mean)], "random_effects": [], "diagnostics": {}, "fit_seconds": 0.0}


def run_replication(cfg_json: str, index: int) -> dict:
    """The Dask task: one replication from the configuration's JSON; failures are returned, not raised."""
    cfg = SbcConfig.from_json(cfg_json)
    t0 = time.perf_counter()
    fit = fit_toy_replication if cfg.fit == "toy" else fit_model_replication
    try:
        out = fit(cfg, index) | {"status": "ok"}
    except Exception as err:  # noqa: BLE001 - a failed fit is an SBC outcome and must be counted, not lost
        out = {"status": "failed", "error": f"{type(err).__name__}: {err}"[:500], "ranks": {}}
    finally:
        if cfg.fit == "model":
            # every replication compiles a new model; without this a long-lived worker accumulates
            # compiled code until LLVM cannot map more (seen after 55 replications: "Cannot allocate memory")
            import jax

            jax.clear_caches()
    return out | {"index": index, "config_sha256": cfg.sha256(), "worker_pid": os.getpid(),
                  "seconds": round(time.perf_counter() - t0, 2)}
