"""Model specifications: a model is data (coordinates, elements, kinematics, inertia).

A new model variant is one module that builds a :class:`ModelSpec` and calls
:func:`bayesfoot.models.register_model`; the generic linearisation and solver
in :mod:`bayesfoot.models.linear` / :mod:`bayesfoot.models.response` do the rest.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

OUTPUTS: tuple[str, ...] = ("heel", "ankle", "midfoot", "forefoot", "toes")


@dataclass(frozen=True)
class Element:
    """A Kelvin–Voigt element (spring k parallel to dashpot c).

    ``letter`` is the canonical id of MODEL.md §3; ``slug`` the descriptive name
    used in aliases such as ``k_heel_pad``; ``rotational`` elements act on
    relative angles (k in N·m/rad, c in N·m·s/rad), the others on lengths
    (k in N/m, c in N·s/m).
    """

    letter: str
    slug: str
    label: str
    rotational: bool = False

    @property
    def k_units(self) -> str:
        return "N·m/rad" if self.rotational else "N/m"

    @property
    def c_units(self) -> str:
        return "N·m·s/rad" if self.rotational else "N·s/m"


class Kinematics(NamedTuple):
    """Nonlinear kinematic quantities of a configuration q (all 1-D arrays).

    inertial: coordinates whose inertia is ``inertia_diag`` (x_G, y_G, angles, body masses);
    elongations: one per element in spec order; outputs: vertical displacement per output.
    """

    inertial: np.ndarray
    elongations: np.ndarray
    outputs: np.ndarray


class ParamInfo(NamedTuple):
    """One log-parameter: canonical name (``k_e``), alias (``k_heel_pad``), label and units."""

    name: str
    alias: str
    label: str
    units: str


@dataclass(frozen=True)
class ModelSpec:
    """Everything that defines one lumped-parameter model.

    ``kinematics(q, angles_rad)`` maps the configuration perturbation q (free
    coordinates, then the constrained plate displacement u last) to
    :class:`Kinematics`; ``inertia(half_body_mass_kg)`` returns the diagonal inertia
    matching ``Kinematics.inertial`` as ``(constant, per_kg_of_half_body_mass)``.
    ``default_params(posture)`` returns linear-scale ``(k, c)`` per element.
    ``pad_elements`` are the sole pads in contact with the plate (heel, forefoot,
    toes), in series with which an insole acts.
    """

    name: str
    description: str
    coords: tuple[str, ...]
    elements: tuple[Element, ...]
    kinematics: Callable
    inertia: Callable[[], tuple[np.ndarray, np.ndarray]]
    default_params: Callable[[str], tuple[np.ndarray, np.ndarray]]
    pad_elements: tuple[str, ...] = ("e", "f", "g")
    outputs: tuple[str, ...] = OUTPUTS
    notes: tuple[str, ...] = field(default=())

    @property
    def n_free(self) -> int:
        return len(self.coords) - 1

    @property
    def letters(self) -> tuple[str, ...]:
        return tuple(e.letter for e in self.elements)
