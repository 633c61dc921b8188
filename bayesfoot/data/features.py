"""Peak features of area responses, compared with the published ones (thesis §2.4.3).

``thesis.toml`` [published_features] gives, for natural (neutral) standing,
the range of the average peak frequency and magnitude of the toes, midfoot
and ankle, and the heel's peak frequency (16 Hz, the lowest of all markers).
Here a feature is measured on the cohort-average magnitude of an area's
response: ``mean over subjects of |area average|`` (the area average being
the complex mean of its markers, DATA.md), its maximum over the band.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bayesfoot._reference import thesis

#: Tolerance for the heel's single published peak frequency [Hz].
HEEL_PEAK_TOL_HZ = 4.0


class FeatureCheck(NamedTuple):
    """One published feature against the achieved value."""

    area: str
    quantity: str  # "peak_hz" or "peak_mag"
    low: float
    high: float
    achieved: float

    @property
    def met(self) -> bool:
        return self.low <= self.achieved <= self.high

    @property
    def miss(self) -> float:
        """Distance outside the published range (0 when met); negative = below it."""
        if self.achieved < self.low:
            return self.achieved - self.low
        if self.achieved > self.high:
            return self.achieved - self.high
        return 0.0


def published_targets() -> dict[tuple[str, str], tuple[float, float]]:
    """{(area, quantity): (low, high)} from thesis.toml [published_features]."""
    pf = thesis()["published_features"]
    out: dict[tuple[str, str], tuple[float, float]] = {}
    for area in ("toes", "midfoot", "ankle"):
        for q in ("peak_hz", "peak_mag"):
            lo, hi = pf[f"{area}_{q}"]
            out[(area, q)] = (float(lo), float(hi))
    heel = float(pf["heel_peak_hz"])
    out[("heel", "peak_hz")] = (heel - HEEL_PEAK_TOL_HZ, heel + HEEL_PEAK_TOL_HZ)
    return out


def peak(freqs: np.ndarray, magnitude: np.ndarray) -> tuple[float, float]:
    """(frequency [Hz], value) of the maximum of ``magnitude`` (last axis = frequency)."""
    i = int(np.argmax(magnitude))
    return float(freqs[i]), float(magnitude[i])


def check_features(freqs: np.ndarray, area_magnitude: dict[str, np.ndarray]) -> list[FeatureCheck]:
    """Compare cohort-average area magnitudes {area: (F,)} with the published features."""
    rows = []
    for (area, q), (lo, hi) in published_targets().items():
        if area not in area_magnitude:
            continue
        f_pk, m_pk = peak(freqs, area_magnitude[area])
        rows.append(FeatureCheck(area, q, lo, hi, f_pk if q == "peak_hz" else m_pk))
    return rows


def cohort_area_magnitude(ds, posture: str = "neutral") -> dict[str, np.ndarray]:
    """Mean over subjects of |area-averaged transmissibility|, per area, for one posture."""
    from bayesfoot.data.areas import area_average
    from bayesfoot.data.schema import transmissibility

    t = transmissibility(area_average(ds)).sel(posture=posture)
    mag = np.abs(t).mean("subject")
    return {str(a): mag.sel(location=a).values for a in mag["location"].values}


def format_table(rows: list[FeatureCheck]) -> str:
    """Markdown table: area, feature, published range, achieved, met / miss."""
    lines = ["| area | feature | published | achieved | met |", "|---|---|---|---|---|"]
    for r in rows:
        unit = " Hz" if r.quantity == "peak_hz" else ""
        fmt = ".0f" if r.quantity == "peak_hz" else ".2f"
        status = "yes" if r.met else f"no ({r.miss:+{fmt}}{unit})"
        lines.append(f"| {r.area} | {r.quantity} | {r.low:{fmt}}-{r.high:{fmt}}{unit} | "
                     f"{r.achieved:{fmt}}{unit} | {status} |")
    return "\n".join(lines)
