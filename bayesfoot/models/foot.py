"""Nonlinear kinematics of the four-segment foot shared by the fas7 / fas8 models (MODEL.md §1).

The ankle A moves vertically only; segments I (hindfoot, to the heel H) and II
(to the midfoot joint N) hang from A, segment III runs from N to the metatarsal
heads Mt and segment IV (toes) from Mt to the tip T. θ1–θ3 are measured from the
downward vertical, θ4 above the horizontal (θ4 = 0 at the reference
configuration). Positions are in metres; these functions are differentiated
with ``jax.jacfwd`` at the reference configuration by the generic assembly.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from bayesfoot.models.geometry import Segments


class FootPoints(NamedTuple):
    """2-D positions [m] of the foot's points; each is an array of shape (2,)."""

    A: jnp.ndarray
    H: jnp.ndarray
    N: jnp.ndarray
    Mt: jnp.ndarray
    T: jnp.ndarray


def _unit(x: jnp.ndarray, y: jnp.ndarray) -> jnp.ndarray:
    return jnp.stack([x, y])


def foot_points(y_a, th1, th2, th3, th4, seg: Segments) -> FootPoints:
    """Positions of ankle, heel, midfoot joint, metatarsal heads and toe tip."""
    l1, l2, l3, l4 = seg.length_m
    a = jnp.stack([jnp.zeros_like(y_a), y_a])
    h = a + l1 * _unit(-jnp.sin(th1), -jnp.cos(th1))
    n = a + l2 * _unit(jnp.sin(th2), -jnp.cos(th2))
    mt = n + l3 * _unit(jnp.sin(th3), -jnp.cos(th3))
    t = mt + l4 * _unit(jnp.cos(th4), jnp.sin(th4))
    return FootPoints(A=a, H=h, N=n, Mt=mt, T=t)


def foot_inertial_coords(p: FootPoints, th1, th2, th3, th4) -> jnp.ndarray:
    """(x_G, y_G, angle) of segments I–IV, mass centres at segment midpoints: shape (12,)."""
    centres = ((p.A + p.H) / 2, (p.A + p.N) / 2, (p.N + p.Mt) / 2, (p.Mt + p.T) / 2)
    angles = (th1, th2, th3, th4)
    return jnp.concatenate([jnp.stack([g[0], g[1], th]) for g, th in zip(centres, angles)])


def foot_inertia_diag(seg: Segments) -> jnp.ndarray:
    """Diagonal inertia (m, m, J) per segment matching :func:`foot_inertial_coords`."""
    return jnp.concatenate(
        [jnp.array([m, m, j]) for m, j in zip(seg.mass_kg, seg.inertia_kgm2)]
    )


def foot_elongations(p: FootPoints, th2, th3, th4, u) -> dict[str, jnp.ndarray]:
    """Elongations of the foot's elements b–g (MODEL.md §3) [m or rad]."""
    d = p.Mt - p.H
    return {
        "b": th3 - th2,
        "c": th4 - th3,
        "d": jnp.sqrt(d[0] ** 2 + d[1] ** 2),
        "e": p.H[1] - u,
        "f": p.Mt[1] - u,
        "g": p.T[1] - u,
    }


def foot_outputs(p: FootPoints) -> jnp.ndarray:
    """Vertical displacement of heel, ankle, midfoot, forefoot, toes: shape (5,)."""
    return jnp.stack([p.H[1], p.A[1], p.N[1], p.Mt[1], p.T[1]])
