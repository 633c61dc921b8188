"""``fas8``: the 8-d.o.f. foot–ankle model with the Matsumoto–Griffin model 2a body.

Free coordinates yA, yB, yC [m], θ1–θ4 [rad]; the plate displacement u is
prescribed. The body above the ankle is model 2a (Matsumoto & Griffin 2003):
ankle —(a)— m_B = 0.574·M/2 —(h)— m_C = 0.394·M/2 (thesis Table 8).
Defaults: thesis Table 17 (mean of single-subject fits) per posture.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from bayesfoot._reference import thesis
from bayesfoot.models.core import register_model
from bayesfoot.models.foot import (
    foot_elongations,
    foot_inertia_diag,
    foot_inertial_coords,
    foot_outputs,
    foot_points,
)
from bayesfoot.models.foot_elements import ELEMENTS_FAS8, table17_params
from bayesfoot.models.geometry import foot_segments
from bayesfoot.models.spec import Kinematics, ModelSpec

COORDS = ("yA", "yB", "yC", "theta1", "theta2", "theta3", "theta4", "u")


def kinematics(q: jnp.ndarray, angles: jnp.ndarray) -> Kinematics:
    y_a, y_b, y_c, d1, d2, d3, d4, u = q
    th1, th2, th3, th4 = angles[0] + d1, angles[1] + d2, angles[2] + d3, d4
    p = foot_points(y_a, th1, th2, th3, th4, foot_segments())
    el = foot_elongations(p, th2, th3, th4, u)
    elong = jnp.stack([y_b - y_a, el["b"], el["c"], el["d"], el["e"], el["f"], el["g"], y_c - y_b])
    inertial = jnp.concatenate([foot_inertial_coords(p, th1, th2, th3, th4), jnp.stack([y_b, y_c])])
    return Kinematics(inertial=inertial, elongations=elong, outputs=foot_outputs(p))


def inertia() -> tuple[np.ndarray, np.ndarray]:
    mg = thesis()["mg2a"]
    foot = np.asarray(foot_inertia_diag(foot_segments()))
    const = np.concatenate([foot, [0.0, 0.0]])
    per_half_mass = np.concatenate([np.zeros_like(foot), [mg["m1_kg_per_kg"], mg["m2_kg_per_kg"]]])
    return const, per_half_mass


SPEC = ModelSpec(
    name="fas8",
    description="8-d.o.f. foot-ankle model with the Matsumoto-Griffin 2a body (16 parameters)",
    coords=COORDS,
    elements=ELEMENTS_FAS8,
    kinematics=kinematics,
    inertia=inertia,
    default_params=lambda posture: table17_params(posture, tuple("abcdefgh")),
)

MODEL = register_model(SPEC)
