"""Priors of the hierarchical model (MODEL.md §7)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bayesfoot._reference import thesis
from bayesfoot.models import get_model


class PopulationPrior(NamedTuple):
    """μ ~ Normal(loc, scale) per log-parameter; τ ~ HalfNormal(tau_scale)."""

    loc: np.ndarray
    scale: np.ndarray
    tau_scale: np.ndarray


def population_prior(model: str, posture: str, n: float, tau_scale: float) -> PopulationPrior:
    """Centre on the thesis value V0 (Table 17); central 95 % interval [V0/n, n·V0]."""
    m = get_model(model)
    loc = m.default_log_params(posture)
    scale = np.full_like(loc, np.log(n) / 1.959963984540054)
    return PopulationPrior(loc=loc, scale=scale, tau_scale=np.full_like(loc, tau_scale))


def toe_resonance_prior() -> dict[str, tuple[float, float]]:
    """Log-normal (log-mean, log-sd) priors of the toe soft-tissue resonance (``toe_resonance``).

    f_r: its central 95 % interval is the thesis's toe peak band, 93–147 Hz (thesis §2.4.3,
    thesis.toml ``toes_peak_hz``). ζ: centred on 0.25, 95 % within 0.08–0.8. A base-excited
    SDOF peaks at about 1/(2ζ); the thesis's toe peaks of 1.35–2.45 (``toes_peak_mag``, which
    include the foot's own response) suggest ζ ≈ 0.2–0.45, and the prior is wider than that.
    """
    lo, hi = thesis()["published_features"]["toes_peak_hz"]
    return {"toe_fr_hz": (float(np.log(np.sqrt(lo * hi))), float(np.log(hi / lo) / (2 * 1.959963984540054))),
            "toe_zeta": (float(np.log(0.25)), 0.6)}


def toe_spread_prior() -> dict[str, float]:
    """HalfNormal scales of the subjects' log-spread of the toe f_r and ζ (``toe_resonance_per_subject``).

    f_r: the thesis's toe peaks span 93–147 Hz over markers and postures (thesis §2.4.3). Were that
    log-range of 0.46 all between subjects, it would be about ±2 sd of 0.12; HalfNormal(0.1) puts 0.12
    near its 75th percentile, so it allows that spread and favours less. ζ: HalfNormal(0.3) has its
    median at 0.2, with which 95 % of subjects lie within a factor of 1.5 of the population's ζ.
    """
    return {"toe_fr_sd": 0.1, "toe_zeta_sd": 0.3}
