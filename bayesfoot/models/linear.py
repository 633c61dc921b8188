"""Linearisation about the reference configuration: element gradients, outputs, mass matrix."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bayesfoot.models.spec import ModelSpec


class LinearModel(NamedTuple):
    """Constant matrices of the linearised model at q0 for one posture.

    G: (n_elements, n_q) element elongation gradients g_j = ∂δ_j/∂q;
    P: (n_outputs, n_q) output gradients ∂y_P/∂q;
    M0, M1: (n_q, n_q) mass matrix = M0 + (M/2)·M1 [kg, kg·m, kg·m²], M the body mass [kg].
    The last coordinate is the prescribed plate displacement u.
    """

    G: np.ndarray
    P: np.ndarray
    M0: np.ndarray
    M1: np.ndarray


def linearise(spec: ModelSpec, angles_rad: np.ndarray) -> LinearModel:
    """Jacobians of the spec's kinematics at q0 = 0 (exact, by forward-mode AD)."""
    q0 = jnp.zeros(len(spec.coords), dtype=jnp.float64)
    angles = jnp.asarray(angles_rad, dtype=jnp.float64)
    jac = jax.jacfwd(lambda q: spec.kinematics(q, angles))(q0)
    j_inertial = np.asarray(jac.inertial)
    const, per_half_mass = (np.asarray(v, dtype=float) for v in spec.inertia())
    m0 = j_inertial.T @ (const[:, None] * j_inertial)
    m1 = j_inertial.T @ (per_half_mass[:, None] * j_inertial)
    return LinearModel(
        G=np.asarray(jac.elongations), P=np.asarray(jac.outputs), M0=m0, M1=m1
    )
