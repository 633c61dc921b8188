"""The random-effect layout: which log-parameters vary between subjects, and how each is sampled.

Every log-parameter varies between subjects, θ_s = μ + τ ⊙ z_s, unless the user pools it (``RunConfig.pooled``).
How each is sampled is fixed by the experimental design and the noise level of the data, not by the fitted values:

- the design information of one subject is F = Jᵀ Σ⁻¹ J, J the Jacobian of the model's transmissibility (real
  and imaginary parts, fitted areas, the run's frequencies) and, where it is measured per subject, of its
  apparent mass, with respect to the log-parameters at the prior's centre (thesis Table 17, the cohort's mean body
  mass of the thesis), and Σ the covariance of the rows that the likelihood has: diag(σ²), σ the data's own noise
  level (:func:`noise_rows`, from the least-squares residuals that also start σ) or, without it, a nominal
  σ₀ = :data:`NOMINAL_NOISE_SD` per real or imaginary part, plus, with the gain discrepancy, the covariance of
  the gain error the likelihood integrates out (:func:`gain_directions`, at the prior median of its sd,
  :data:`GAIN_DESIGN_SD`), so that what a per-area gain error could explain does not count as information;
- the design sd of parameter j is √((F + I/s²)⁻¹)_jj with s the τ prior's scale, what one subject's data alone
  would leave of its log-value;
- each subject's varying parameters are sampled in shrinkage coordinates built on that sd
  (:func:`bayesfoot.inference.coordinates.theta_from_whitened`): in the normal hierarchy they have unit
  conditional sd at every τ and do not move with μ, non-centred (Papaspiliopoulos, Roberts & Sköld 2007,
  Statist. Sci. 22:59) where τ is small against the sd, centred where it is large. The layout reports, as the
  centring c, how centred that is over the τ prior's range: the mean of c*(τ) = τ²/(τ² + sd²) over log τ
  between the prior's quantiles :data:`TAU_RANGE_QUANTILES` (:func:`centring_by_design`), 1 where one
  subject's data pin its value down, 0 where they leave it to the population.

- two elements of one kind whose natural-unit effects on the design's outputs are nearly collinear (the
  forefoot and toe pads' springs, and their dampers, on the thesis's design) form an additive pair
  (:func:`additive_pairs`): the data see e^(θ_i) + a·e^(θ_j), and each subject's pair is sampled as the log of
  that sum and the weaker element's own value (:func:`bayesfoot.inference.coordinates.theta_from_pair_values`).
  In log coordinates the sum is a curved ridge whose slope grows with e^(θ_j); in these it is straight to
  second order in the weaker element's share. The model is unchanged.

Two cohorts measured on the same design get the same varying parameters and pairs whatever their values, and
the same centring where their noise levels agree; none of it depends on the fitted parameter values.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from bayesfoot._reference import thesis
from bayesfoot.errors import BayesfootError
from bayesfoot.inference.config import GAIN_PRIOR_SCALE
from bayesfoot.inference.observations import band_regressor
from bayesfoot.models import get_model

#: σ₀: nominal measurement noise of a transmissibility or normalised apparent mass per real or imaginary part
NOMINAL_NOISE_SD = 0.03
#: the natural-unit cosine from which two elements of one kind are sampled as their sum (:func:`additive_pairs`)
ADDITIVE_COSINE = 0.7
#: the τ prior's quantiles between which the centring balances the two funnels (:func:`centring_by_design`)
TAU_RANGE_QUANTILES = (0.05, 0.95)
#: g: the gain error's sd in the design information, the median of its HalfNormal(GAIN_PRIOR_SCALE) prior
GAIN_DESIGN_SD = float(scipy.stats.halfnorm.median(scale=GAIN_PRIOR_SCALE))


def design_body_mass_kg() -> float:
    """The thesis cohort's mean body mass [kg] (thesis.toml ``cohort.mass_kg.mean``)."""
    return float(thesis()["cohort"]["mass_kg"]["mean"])


def design_response(model: str, posture: str, freqs: np.ndarray, freqs_am: np.ndarray,
                    area_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One subject's outputs x (N,) at the prior's centre for the design body mass (the fitted areas'
    transmissibility, frequency-major, then, with ``freqs_am`` non-empty, its apparent mass; real then imaginary
    parts) and their (N, P) Jacobian with respect to the log-parameters (module docstring)."""
    m = get_model(model)
    fn = m.response_function(posture)
    fitted = np.flatnonzero(np.asarray(area_mask) > 0)
    n_t = len(freqs)
    f_all = jnp.asarray(np.concatenate([np.asarray(freqs, float), np.asarray(freqs_am, float)]))
    mass = design_body_mass_kg()

    def outputs(theta):
        t, am = fn(theta, mass, f_all)
        x = jnp.concatenate([t[:n_t, fitted].ravel(), am[n_t:]])
        return jnp.concatenate([x.real, x.imag])

    theta0 = jnp.asarray(m.default_log_params(posture))
    return np.asarray(outputs(theta0)), np.asarray(jax.jacfwd(outputs)(theta0))


def design_jacobian(model: str, posture: str, freqs: np.ndarray, freqs_am: np.ndarray,
                    area_mask: np.ndarray) -> np.ndarray:
    """(N, P) Jacobian of :func:`design_response`'s outputs with respect to the log-parameters."""
    return design_response(model, posture, freqs, freqs_am, area_mask)[1]


def gain_directions(outputs: np.ndarray, freqs: np.ndarray, n_areas: int) -> np.ndarray:
    """(N, 4·A) directions in which a complex gain error 1 + g0 + g1·x_f of each fitted area moves the
    :func:`design_response` outputs (``n_areas`` fitted areas over ``freqs``, frequency-major, then any apparent
    mass): per area, T and i·T (g0's real and imaginary parts) and x_f·T, i·x_f·T (g1's), x_f the band
    frequencies scaled to [−½, ½] (observations.band_regressor) as in the likelihood."""
    n = len(outputs) // 2
    n_f = len(freqs)
    t = (outputs[:n] + 1j * outputs[n:])[:n_f * n_areas].reshape(n_f, n_areas)
    x_f = band_regressor(freqs)
    cols = []
    for a in range(n_areas):
        for z in (t[:, a], 1j * t[:, a], x_f * t[:, a], 1j * x_f * t[:, a]):
            full = np.zeros(n, complex)
            full[a:n_f * n_areas:n_areas] = z
            cols.append(np.concatenate([full.real, full.imag]))
    return np.stack(cols, axis=1)


def design_subject_sd(model: str, posture: str, freqs: np.ndarray, freqs_am: np.ndarray, area_mask: np.ndarray,
                      tau_scale: float, noise_sd: np.ndarray | float = NOMINAL_NOISE_SD) -> np.ndarray:
    """(P,) design sd of one subject's log-parameters (module docstring); ``freqs_am`` empty without a per-subject
    apparent mass; ``noise_sd`` per row of the Jacobian (:func:`noise_rows`) or one value for all."""
    return design_sd_from_jacobian(design_jacobian(model, posture, freqs, freqs_am, area_mask), tau_scale, noise_sd)


def design_sd_from_jacobian(jac: np.ndarray, tau_scale: float,
                            noise_sd: np.ndarray | float = NOMINAL_NOISE_SD,
                            gain: np.ndarray | None = None, gain_sd: float = GAIN_DESIGN_SD) -> np.ndarray:
    """(P,) √((Jᵀ Σ⁻¹ J + I/s²)⁻¹)_jj for the (N, P) :func:`design_jacobian` J and the τ prior's scale s, with
    Σ = diag(σ²) (σ the noise sd of each row, or one for all) plus, where ``gain`` holds the (N, K)
    :func:`gain_directions` U, the gain error's g²/2·U Uᵀ (each real or imaginary part of g0, g1 ~ N(0, g²/2),
    g = ``gain_sd``): the information the data keep once the likelihood integrates the gain error out."""
    w = 1.0 / np.broadcast_to(np.asarray(noise_sd, float), (len(jac),))
    jac_w = np.asarray(jac, float) * w[:, None]
    info = jac_w.T @ jac_w
    if gain is not None:
        u_w = np.asarray(gain, float) * w[:, None]
        inner = np.eye(u_w.shape[1]) * 2.0 / gain_sd**2 + u_w.T @ u_w
        proj = u_w.T @ jac_w
        info = info - proj.T @ np.linalg.solve(inner, proj)
    info = info + np.eye(jac_w.shape[1]) / tau_scale**2
    return np.sqrt(np.diag(np.linalg.inv(info)))


def subject_informed(design_sd: np.ndarray, tau_scale: float) -> np.ndarray:
    """(P,) bool: the parameters one subject's data hold more tightly than the τ prior's scale s, i.e. whose sd
    from the data alone, √(1/(sd⁻² − s⁻²)) (the :func:`design_sd_from_jacobian` sd without the prior precision
    1/s² it adds to the parameter itself), is below s: design sd < s/√2."""
    return np.asarray(design_sd, float) < tau_scale / np.sqrt(2.0)


def noise_rows(sigma_t: np.ndarray, n_freqs: int, area_mask: np.ndarray, sigma_am: float | None = None,
               n_freqs_am: int = 0) -> np.ndarray:
    """(N,) noise sd of each row of :func:`design_jacobian`: σ_t of the row's area (``sigma_t`` (A,), per real or
    imaginary part) for the transmissibility, ``sigma_am`` (the nominal σ₀ if None) for the apparent mass; real
    parts, then imaginary."""
    fitted = np.flatnonzero(np.asarray(area_mask) > 0)
    t_rows = np.tile(np.asarray(sigma_t, float)[fitted], n_freqs)  # frequency-major, as design_jacobian
    am_rows = np.full(n_freqs_am, NOMINAL_NOISE_SD if sigma_am is None else float(sigma_am))
    part = np.concatenate([t_rows, am_rows])
    return np.concatenate([part, part])


def additive_pairs(jac: np.ndarray, log_params: np.ndarray, names: tuple[str, ...],
                   min_cosine: float = ADDITIVE_COSINE) -> tuple[tuple[int, int, float], ...]:
    """Pairs (i, j, log a) of elements of one kind whose effects on the design's outputs add in natural units.

    In natural units the columns are n_j = J_j / e^(θ_j) (J the :func:`design_jacobian` at log-values θ). Two
    springs (or two dampers) i and j form a pair when cos(n_i, n_j) ≥ ``min_cosine`` and a = n_i·n_j / |n_i|² > 0:
    the data then see mostly e^(θ_i) + a·e^(θ_j). i is the one whose log-value the data see more (larger |J_i|),
    j the other. Pairs are taken by decreasing cosine, each parameter in one pair at most.
    """
    nat = np.asarray(jac, float) / np.exp(np.asarray(log_params, float))
    norm = np.linalg.norm(nat, axis=0)
    cosine = (nat.T @ nat) / np.maximum(np.outer(norm, norm), 1e-300)
    log_norm = np.linalg.norm(jac, axis=0)
    candidates = sorted(((cosine[i, j], i, j) for i in range(len(names)) for j in range(i + 1, len(names))
                         if names[i][0] == names[j][0] and cosine[i, j] >= min_cosine), reverse=True)
    pairs, used = [], set()
    for _, i, j in candidates:
        if i in used or j in used:
            continue
        strong, weak = (i, j) if log_norm[i] >= log_norm[j] else (j, i)
        pairs.append((strong, weak, float(np.log(nat[:, weak] @ nat[:, strong] / norm[strong] ** 2))))
        used.update((i, j))
    return tuple(pairs)


def centring_by_design(sd: np.ndarray, tau_scale: float) -> np.ndarray:
    """(P,) centring c: the mean of c*(τ) = τ²/(τ² + sd²) over log τ ∈ [log τ_lo, log τ_hi], τ_lo and τ_hi the
    HalfNormal(``tau_scale``) quantiles :data:`TAU_RANGE_QUANTILES`; in closed form
    c = [softplus(2 log(τ_hi/sd)) − softplus(2 log(τ_lo/sd))] / (2 log(τ_hi/τ_lo))."""
    lo, hi = scipy.stats.halfnorm.ppf(TAU_RANGE_QUANTILES, scale=tau_scale)
    log_sd = np.log(np.maximum(np.asarray(sd, float), 1e-300))
    return (np.logaddexp(0.0, 2 * (np.log(hi) - log_sd)) - np.logaddexp(0.0, 2 * (np.log(lo) - log_sd))) / (
        2 * np.log(hi / lo))


def pooled_mask(names: tuple[str, ...], pooled: tuple[str, ...]) -> np.ndarray:
    """Boolean (P,) of the parameters the user pools (one value for every subject); unknown names are refused."""
    unknown = [p for p in pooled if p not in names]
    if unknown:
        raise BayesfootError(f"--pool: unknown parameter {', '.join(unknown)}; the model's are {', '.join(names)}")
    return np.isin(np.asarray(names), np.asarray(pooled, dtype=str))


def random_effect_layout(centring: np.ndarray, pooled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the subject-varying parameters, their centring c: 1 centred, 0 non-centred)."""
    varying = np.flatnonzero(~np.asarray(pooled, bool))
    return varying, np.asarray(centring, float)[varying]


def varying_pairs(pairs: tuple[tuple[int, int, float], ...], varying: np.ndarray) -> tuple[tuple[int, int, float], ...]:
    """The additive pairs whose two parameters both vary between subjects, as positions in ``varying``."""
    where = {int(p): k for k, p in enumerate(np.asarray(varying).tolist())}
    return tuple((where[i], where[j], log_a) for i, j, log_a in pairs if i in where and j in where)


class DesignLayout(NamedTuple):
    """The random-effect layout fixed by the design (module docstring)."""

    design_sd: np.ndarray  # (P,) one subject's design sd of each log-value (the smallest over the postures)
    centring: np.ndarray  # (P,) c of each parameter: 1 centred, 0 non-centred
    varying: np.ndarray  # (V,) indices of the parameters that vary between subjects
    centred: np.ndarray  # (V,) their centring
    pairs: tuple  # per posture, its additive pairs (i, j, log a) as positions in ``varying`` (the same (i, j) in each)


def design_layout(model: str, postures: tuple[str, ...], designs: list[tuple[np.ndarray, np.ndarray]],
                  area_mask: np.ndarray, tau_scale: float, pooled: tuple[str, ...],
                  noise: list[tuple[np.ndarray, float | None]] | None = None, gain: bool = False) -> DesignLayout:
    """The layout of a run on ``designs`` (each posture's transmissibility frequencies and its per-subject
    apparent-mass frequencies, empty without one) [Hz], with each posture's noise level ``noise`` (σ_t (A,) per
    area and σ_am, per real or imaginary part; :func:`noise_rows`) or, when None, the nominal one; with ``gain``
    the likelihood integrates each area's gain error out (``discrepancy`` "gain"). A parameter
    shared by postures is centred as much as the posture that sees it best allows; the pairs are those every
    posture has (they depend on the design alone)."""
    m = get_model(model)
    responses = [design_response(model, p, f, f_am, area_mask)
                 for p, (f, f_am) in zip(postures, designs, strict=True)]
    jacs = [jac for _, jac in responses]
    n_areas = int(np.sum(np.asarray(area_mask) > 0))
    gains = [gain_directions(x, f, n_areas) if gain else None for (x, _), (f, _) in zip(responses, designs)]
    rows = ([NOMINAL_NOISE_SD] * len(postures) if noise is None else
            [noise_rows(s_t, len(f), area_mask, s_am, len(f_am)) for (f, f_am), (s_t, s_am) in zip(designs, noise)])
    design_sd = np.min([design_sd_from_jacobian(j, tau_scale, r, u) for j, r, u in zip(jacs, rows, gains)], axis=0)
    centring = centring_by_design(design_sd, tau_scale)
    varying, centred = random_effect_layout(centring, pooled_mask(m.param_names, pooled))
    per_posture = [additive_pairs(j, m.default_log_params(p), m.param_names) for j, p in zip(jacs, postures)]
    common = set.intersection(*[{(i, j) for i, j, _ in pp} for pp in per_posture])
    pairs = tuple(varying_pairs(tuple(q for q in pp if q[:2] in common), varying) for pp in per_posture)
    return DesignLayout(design_sd, centring, varying, centred, pairs)
