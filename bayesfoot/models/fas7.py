"""``fas7``: the 7-d.o.f. foot–ankle model with a single body mass m_B = M/2.

Free coordinates yA, yB [m], θ1–θ4 [rad]; plate displacement u prescribed.
Elements a–g as in fas8 (no second body stage). **Decision:** the defaults are
the thesis Table 17 values of elements a–g for the posture (the thesis gives
posture-resolved values only for fas8; its fas7 fits, Tables 5, 7 and 12, are
neutral only and mutually inconsistent).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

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

COORDS = ("yA", "yB", "theta1", "theta2", "theta3", "theta4", "u")


def kinematics(q: jnp.ndarray, angles: jnp.ndarray) -> Kinematics:
    y_a, y_b, d1, d2, d3, d4, u = q
    th1, th2, th3, th4 = angles[0] + d1, angles[1] + d2, angles[2] + d3, d4
    p = foot_points(y_a, th1, th2, th3, th4, foot_segments())
    el = foot_elongations(p, th2, th3, th4, u)
    elong = jnp.stack([y_b - y_a, el["b"], el["c"], el["d"], el["e"], el["f"], el["g"]])
    inertial = jnp.concatenate([foot_inertial_coords(p, th1, th2, th3, th4), y_b[None]])
    return Kinematics(inertial=inertial, elongations=elong, outputs=foot_outputs(p))


def inertia() -> tuple[np.ndarray, np.ndarray]:
    foot = np.asarray(foot_inertia_diag(foot_segments()))
    return np.concatenate([foot, [0.0]]), np.concatenate([np.zeros_like(foot), [1.0]])


SPEC = ModelSpec(
    name="fas7",
    description="7-d.o.f. foot-ankle model with one body mass M/2 (14 parameters)",
    coords=COORDS,
    elements=ELEMENTS_FAS8[:7],
    kinematics=kinematics,
    inertia=inertia,
    default_params=lambda posture: table17_params(posture, tuple("abcdefg")),
)

MODEL = register_model(SPEC)
