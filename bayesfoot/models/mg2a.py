"""Matsumoto & Griffin (2003) model 2a: closed-form apparent mass of the standing body.

Two mass–spring–damper stages in series on a massless support; thesis eq. for
M_2a(iω) and its Table 8 values (mean normalised apparent mass of 12 standing
subjects, per kg of body mass).
"""

from __future__ import annotations

import jax.numpy as jnp

from bayesfoot._jax import float64
from bayesfoot._reference import thesis


def mg2a_defaults() -> dict[str, float]:
    """Normalised model 2a parameters (per kg) of thesis Table 8."""
    t = thesis()["mg2a"]
    return {
        "k1": t["k1_N_per_m_kg"],
        "c1": t["c1_Ns_per_m_kg"],
        "m1": t["m1_kg_per_kg"],
        "k2": t["k2_N_per_m_kg"],
        "c2": t["c2_Ns_per_m_kg"],
        "m2": t["m2_kg_per_kg"],
    }


@float64
def mg2a_apparent_mass(freqs, **overrides: float) -> jnp.ndarray:
    """Complex apparent mass of model 2a at ``freqs`` [Hz].

    With the default (normalised) parameters the result is per kg of supported
    mass; pass ``k1, c1, m1, k2, c2, m2`` to override ([N/m], [N·s/m], [kg]).
    """
    p = mg2a_defaults() | overrides
    w = 2 * jnp.pi * jnp.asarray(freqs, dtype=float)
    z1 = p["k1"] + 1j * w * p["c1"]
    z2 = p["k2"] + 1j * w * p["c2"]
    d2 = -p["m2"] * w**2 + z2
    num = z1 * (p["m1"] * d2 + p["m2"] * z2)
    den = (-p["m1"] * w**2 + z1 + z2) * d2 - z2**2
    return num / den
