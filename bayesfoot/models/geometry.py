"""Foot geometry and postures (thesis Tables 3, 4 and 15; MODEL.md §1–2, §5)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bayesfoot._reference import thesis
from bayesfoot.errors import BayesfootError

POSTURES: tuple[str, ...] = ("neutral", "forward", "backward")


class Segments(NamedTuple):
    """Foot segments I–IV (hindfoot, midfoot, forefoot, toes), thesis Table 4."""

    mass_kg: np.ndarray  # (4,) [kg]
    length_m: np.ndarray  # (4,) [m]
    inertia_kgm2: np.ndarray  # (4,) centroidal [kg·m²]

    @property
    def total_mass_kg(self) -> float:
        return float(self.mass_kg.sum())


def foot_segments() -> Segments:
    """Segment masses, lengths and inertias of thesis Table 4."""
    seg = thesis()["geometry"]["segments"]
    return Segments(
        mass_kg=np.asarray(seg["mass_kg"], dtype=float),
        length_m=np.asarray(seg["length_m"], dtype=float),
        inertia_kgm2=np.asarray(seg["inertia_kgm2"], dtype=float),
    )


def posture_angles_rad(posture: str) -> np.ndarray:
    """Angles (θ1, θ2, θ3) [rad] from the downward vertical for a posture (thesis Table 3/15)."""
    if not isinstance(posture, str) or posture not in POSTURES:
        raise BayesfootError(
            f"unknown posture {posture!r}; expected one of {', '.join(POSTURES)}"
        )
    return np.deg2rad(np.asarray(thesis()["geometry"]["angles_deg"][posture], dtype=float))
