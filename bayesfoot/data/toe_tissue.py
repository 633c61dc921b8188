"""The SYNTHETIC cohort's unmodelled toe soft-tissue resonance: its population (:class:`ToeResonance`) and
the base-excited single-degree-of-freedom factor it multiplies the toe markers' response by."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ToeResonance:
    """Unmodelled toe soft-tissue resonance: base-excited SDOF factor on the toe markers.

    R(f) = (1 + 2i zeta f/fr) / (1 - (f/fr)^2 + 2i zeta f/fr); subject
    fr ~ median * exp(N(0, sd)) clipped to [fr_min, fr_max], marker fr within
    3 %, zeta lognormal. T*P1 markers get R, T*P2 markers 1 + 0.5 (R - 1).
    """

    fr_median_hz: float = 125.0
    fr_sd: float = 0.06
    fr_min_hz: float = 110.0
    fr_max_hz: float = 140.0
    fr_marker_sd: float = 0.03
    zeta_median: float = 0.14
    zeta_sd: float = 0.20
    p2_fraction: float = 0.5


def sdof_factor(f: np.ndarray, fr: float, zeta: float) -> np.ndarray:
    """R(f) = (1 + 2iζ f/f_r) / (1 − (f/f_r)² + 2iζ f/f_r) at frequencies ``f`` [Hz], ``fr`` [Hz]."""
    r = f / fr
    num = 1 + 2j * zeta * r
    return num / (1 - r**2 + 2j * zeta * r)
