"""Priors of the hierarchical model (MODEL.md §7)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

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
