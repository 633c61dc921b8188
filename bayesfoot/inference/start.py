"""Where NUTS starts: least-squares start values, the random-effect layout, the starting inverse mass matrix,
and the set-up (:class:`SamplerSetup`) a sampler is built from."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from bayesfoot.inference import am_discrepancy
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.coordinates import (
    Whitening,
    pair_jacobian,
    pair_values_from_theta,
    shrinkage,
    site_reference,
    theta_from_whitened,
    tilde_from_theta,
    whitened_from_theta,
)
from bayesfoot.inference.hierarchical import TOE_SUBJECT_SITES, ModelInputs, subject_site, toe_subject_site
from bayesfoot.inference.layout import DesignLayout, design_layout, subject_informed
from bayesfoot.inference.lsq import LsqResult
from bayesfoot.inference.observations import (
    Observations,
)
from bayesfoot.inference.priors import PopulationPrior, toe_resonance_prior, toe_spread_prior
from bayesfoot.inference.sampling import (
    OPTIONAL_POPULATION_SITES,
    POPULATION_BLOCK,
    subject_block,
)

#: refits of the noise-weighted least-squares start; on the bundled SYNTHETIC cohort
#: one, two or three gave the same Laplace sds within 6 % (BENCHMARKS.md §2)
LSQ_NOISE_PASSES = 2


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


def fitted_whitening(design_sd: np.ndarray, tau_scale: float, varying: np.ndarray, prior_loc: np.ndarray,
                     fits: list[LsqResult], pairs: list, per_posture: bool = False) -> Whitening:
    """The shrinkage coordinates of the varying parameters: their design sds and the reference
    (:func:`~bayesfoot.inference.coordinates.site_reference`, informed by :func:`~.layout.subject_informed`) from
    the least-squares ``fits`` of each posture, with that posture's ``pairs`` (the sites hold the pairs' values).
    ``per_posture`` (the joint model's posture deviations): one reference per parameter and posture (V, n_post);
    else the first posture's (V,). Without fits (``fits`` empty) the prior's centre (V,)."""
    fitted = None if not fits else np.stack([  # (n_post, S, V)
        pair_values_from_theta(np.array([f.theta for f in r.subjects])[:, varying], pp) for r, pp in zip(fits, pairs)])
    loc = site_reference(fitted, prior_loc[varying], subject_informed(design_sd, tau_scale)[varying])
    return Whitening(design_sd[varying], loc if fitted is None else loc.T if per_posture else loc[0])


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


def lsq_toe_variance(lsq: LsqResult) -> np.ndarray | None:
    """(S, 2) starting variances of the subjects' toe logs (log f_r, log ζ): diag((F_toe + I/v₀)⁻¹), F_toe a fit's
    information of its toe factor (``LsqFit.toe_information``) and v₀ = :data:`TOE_START_VARIANCE`, the start
    without data; None if the fits had no toe factor."""
    info = [f.toe_information for f in lsq.subjects]
    if not info[0].size:
        return None
    prior = np.eye(len(info[0])) / TOE_START_VARIANCE
    return np.array([np.diag(np.linalg.inv(f + prior)) for f in info])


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
    parameters, whose sites hold their values v (:func:`~.coordinates.theta_from_pair_values`). ``whiten``: the
    sites' shrinkage coordinates (:func:`~.coordinates.theta_from_whitened`); None: the fixed centring ``centred``.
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
    log_omega_var: np.ndarray | None = None,
) -> dict[tuple[str, ...], np.ndarray]:
    """Starting inverse mass matrix (approximate posterior covariance) from the LSQ fits.

    Per subject, in the sampled coordinates θ̃ (θ = μ + τ^(1−c)(θ̃ − cμ)):
    precision D·F·D + diag(τ^(−2c)), F the Gauss–Newton information of the varying
    parameters, D = diag(τ^(1−c)). Population-level sites get a diagonal guess (log
    scale for τ and the noise scales; posture offsets δ of a joint model get twice
    the variance of μ, or ``delta_var_varying`` (V,) for the varying parameters; log ω of a joint model's posture
    deviations ``log_omega_var`` (V,), by default 1/(2S)). ``fisher``: (S, P, P)
    per-subject information (summed over postures for a joint model). Warm-up adaptation refines all of it; a
    good start shortens the early, costly trees. With additive ``pairs`` F is taken to the pairs' values v,
    GᵀFG with G = ∂θ/∂v at the start. With ``whiten`` the sites are the shrinkage coordinates u: D = diag(s) and
    the prior precision (s/τ)² (:func:`~.coordinates.theta_from_whitened`), and a parameter counts as centred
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
        elif k == "omega_re" and log_omega_var is not None:
            pop.append(np.asarray(log_omega_var, dtype=float))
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
    pairs: tuple = ()  # additive pairs (i, j, log a), positions in ``varying`` (coordinates.theta_from_pair_values)
