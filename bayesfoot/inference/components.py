"""Which optional components a data set needs: the toes' soft-tissue factor and the apparent-mass discrepancy.

Each component left at its default is switched on when the per-subject least-squares fits with it explain the
data better than those without it by a Bayesian information criterion margin

    ΔBIC = 2·(ℓ₁ − ℓ₀) − k·ln N > :data:`BIC_THRESHOLD`,

ℓ the Gaussian log-likelihood at the fits with each block's noise at its maximum-likelihood value, k the
component's extra parameters and N the real observations it is judged on (Schwarz 1978, Ann. Statist. 6:461;
ΔBIC > 10 is "very strong" evidence in Kass & Raftery 1995, JASA 90:773).

- Toes' soft-tissue factor (:mod:`bayesfoot.models.soft_tissue`): every subject is fitted twice (noise-weighted
  passes, as the sampler's start), without and with its own (f_r, ζ); k = 2 per subject, N the real parts of all
  the fitted transmissibilities and apparent masses.
- Apparent-mass discrepancy (:mod:`.am_discrepancy`): the shared spline factor 1 + δ(f) is fitted linearly to
  the apparent-mass residuals of the fits without it (with the toe factor where that is chosen or set; the subjects'
  mean curve where the data hold the cohort mean); k = 2K (real and imaginary weights), N the apparent mass's
  real parts.

The choice is made before sampling, reported on the console and stored in the run file (:data:`ATTR`). An option
the user sets is never changed.
"""

from __future__ import annotations

import json
from typing import NamedTuple

import numpy as np

from bayesfoot.inference.am_discrepancy import spline_basis
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.lsq import LsqFit, LsqResult, fit_lsq
from bayesfoot.inference.observations import Observations
from bayesfoot.models import get_model

#: ΔBIC above which a component is switched on
BIC_THRESHOLD = 10.0
#: run-file attribute holding the choice (JSON)
ATTR = "component_choice"
#: the options this module may choose
CHOSEN = ("toe_resonance", "am_discrepancy")


class ComponentChoice(NamedTuple):
    """ΔBIC of each optional component (nan where not compared) and the options it chose."""

    toe_delta_bic: float
    am_delta_bic: float
    chosen: dict  # option name -> bool, only for the options that were compared

    def to_json(self) -> str:
        finite = lambda v: None if not np.isfinite(v) else round(float(v), 1)  # noqa: E731
        return json.dumps({"toe_delta_bic": finite(self.toe_delta_bic), "am_delta_bic": finite(self.am_delta_bic),
                           "chosen": self.chosen, "threshold": BIC_THRESHOLD}, sort_keys=True)


def stored_choice(attrs: dict) -> ComponentChoice | None:
    """The choice a run file stores in its attributes (:data:`ATTR`), or None where it holds none."""
    if ATTR not in attrs:
        return None
    d = json.loads(attrs[ATTR])
    nan = lambda v: float("nan") if v is None else float(v)  # noqa: E731
    return ComponentChoice(nan(d["toe_delta_bic"]), nan(d["am_delta_bic"]), dict(d["chosen"]))


def fit_loglik(fit: LsqFit, n_t: int, n_am: int, area_mask: np.ndarray) -> float:
    """Gaussian log-likelihood (up to a constant) at a fit, each fitted area's and the apparent mass's noise at its
    ML value: per block of n complex residuals with r.m.s. ε, −2n·ln(ε/√2)."""
    eps = np.asarray(fit.epsilon)[np.asarray(area_mask) > 0]
    ll = -2.0 * n_t * float(np.sum(np.log(eps / np.sqrt(2))))
    if n_am:
        ll -= 2.0 * n_am * float(np.log(fit.epsilon_am / np.sqrt(2)))
    return ll


def toe_delta_bic(plain: LsqResult, toe: LsqResult, n_t: int, n_am: int, area_mask: np.ndarray) -> float:
    """ΔBIC of each subject's toe factor (2 parameters per subject) over all subjects' fits."""
    n_obs = 2 * (n_t * int(np.sum(np.asarray(area_mask) > 0)) + n_am) * len(plain.subjects)
    gain = sum(fit_loglik(b, n_t, n_am, area_mask) - fit_loglik(a, n_t, n_am, area_mask)
               for a, b in zip(plain.subjects, toe.subjects))
    return 2.0 * gain - 2 * len(plain.subjects) * np.log(n_obs)


def am_delta_bic(obs: Observations, fits: LsqResult, model: str, posture: str, n_basis: int) -> float:
    """ΔBIC of the shared apparent-mass factor 1 + δ(f) fitted linearly to the residuals of the fits ``fits``."""
    fn = get_model(model).response_function(posture)
    am = np.array([np.asarray(fn(f.theta, float(mass), obs.freqs_am)[1])
                   for f, mass in zip(fits.subjects, obs.body_mass)])
    model_am = am if obs.am_per_subject else am.mean(axis=0, keepdims=True)
    basis = spline_basis(obs.freqs_am, n_basis)
    u = (model_am[:, :, None] * basis[None]).reshape(-1, n_basis)
    r = (np.atleast_2d(obs.am) - model_am).ravel()
    design = np.block([[u.real, -u.imag], [u.imag, u.real]])
    y = np.concatenate([r.real, r.imag])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    rss0, rss1 = float(y @ y), float(np.sum((y - design @ coef) ** 2))
    return y.size * np.log(rss0 / max(rss1, 1e-300)) - design.shape[1] * np.log(y.size)


def compared(cfg: RunConfig, obs: Observations, area_mask: np.ndarray, use_am: bool) -> tuple[bool, bool]:
    """(compare the toe factor, compare the apparent-mass discrepancy): left at its default, and possible."""
    extras = cfg.posture != "all" or bool(cfg.posture_deviation)  # the joint model's need its deviations
    toe = ("toe_resonance" in cfg.defaulted and extras and "toes" in obs.areas
           and bool(area_mask[obs.areas.index("toes")] > 0))
    am = "am_discrepancy" in cfg.defaulted and extras and use_am and obs.am is not None
    return toe, am


def choose_components(cfg: RunConfig, per_posture: list[tuple[str, Observations]], area_mask: np.ndarray,
                      use_am: bool, noise_passes: int) -> tuple[ComponentChoice, list[LsqResult] | None]:
    """Compare the optional components on the postures' observations (ΔBIC summed over postures). The
    apparent-mass discrepancy is judged on the fits of the transmissibility model chosen first (with the toe
    factor where it is chosen or the user sets it), so that a toe misfit does not show up as an apparent-mass
    one. Returns the choice and those fits, one per posture (the sampler's least-squares start; None when
    nothing was compared)."""
    do_toe, do_am = compared(cfg, per_posture[0][1], area_mask, use_am)
    if not (do_toe or do_am):
        return ComponentChoice(float("nan"), float("nan"), {}), None
    options = dict(bound_factor=cfg.prior_n, use_apparent_mass=use_am, area_mask=area_mask,
                   noise_passes=noise_passes)
    def fits_of(toe_factor: bool) -> list[LsqResult]:
        return [fit_lsq(obs, cfg.model, posture, toe_factor=toe_factor, **options) for posture, obs in per_posture]

    chosen, toe_bic, am_bic = {}, float("nan"), float("nan")
    if do_toe:
        plain, toe = fits_of(False), fits_of(True)
        toe_bic = sum(toe_delta_bic(a, b, len(obs.freqs), len(obs.freqs_am) if use_am else 0, area_mask)
                      for a, b, (_, obs) in zip(plain, toe, per_posture))
        chosen["toe_resonance"] = bool(toe_bic > BIC_THRESHOLD)
        fits = toe if chosen["toe_resonance"] else plain
    else:  # the user's setting decides the transmissibility model
        fits = fits_of(bool(cfg.toe_resonance))
    if do_am:
        am_bic = sum(am_delta_bic(obs, fit, cfg.model, posture, cfg.am_discrepancy_basis)
                     for fit, (posture, obs) in zip(fits, per_posture))
        chosen["am_discrepancy"] = bool(am_bic > BIC_THRESHOLD)
    return ComponentChoice(float(toe_bic), float(am_bic), chosen), fits


def describe(choice: ComponentChoice) -> str | None:
    """One console line on the choice, or None when nothing was compared."""
    parts = []
    for name, label, bic in (("toe_resonance", "toes' soft-tissue factor", choice.toe_delta_bic),
                             ("am_discrepancy", "apparent-mass discrepancy", choice.am_delta_bic)):
        if name in choice.chosen:
            parts.append(f"{label} {'on' if choice.chosen[name] else 'off'} (ΔBIC {bic:+.0f})")
    if not parts:
        return None
    return (f"optional components, chosen by the least-squares fits (on where ΔBIC > {BIC_THRESHOLD:g}; "
            f"toe_resonance and am_discrepancy in [model] of --config set them): " + ", ".join(parts))
