"""Insoles and shoe soles as an exact series Kelvin–Voigt layer under the sole pads (MODEL.md §6)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesfoot.errors import BayesfootError

REGIONS: tuple[str, ...] = ("heel", "forefoot", "toes")  # in series with pads e, f, g


class Insole(NamedTuple):
    """A massless layer per region (heel, forefoot, toes).

    z_insole(ω) = k·(1 + i·eta) + i·ω·c, with k [N/m], c [N·s/m] and eta the
    hysteretic loss factor [-]. Arrays of shape (3,) in :data:`REGIONS` order.
    """

    k: jnp.ndarray
    c: jnp.ndarray
    eta: jnp.ndarray

    @classmethod
    def viscous(cls, k, c) -> Insole:
        """Layer with stiffness k [N/m] and viscous damping c [N·s/m] per region."""
        k = jnp.asarray(k, dtype=float)
        return cls(k=k, c=jnp.asarray(c, dtype=float), eta=jnp.zeros_like(k))

    @classmethod
    def from_material(cls, storage_modulus_pa, loss_factor, thickness_m, area_m2) -> Insole:
        """Hysteretic layer of a material: k = E′·A/h, z = k(1 + iη) (thesis §1.6, E′A/h).

        ``area_m2`` is the contact area per region (3,); the other arguments are
        scalars or per-region arrays.
        """
        e, eta, h, area = (
            np.broadcast_to(np.asarray(v, dtype=float), (3,))
            for v in (storage_modulus_pa, loss_factor, thickness_m, area_m2)
        )
        for name, v, ok in (
            ("storage modulus", e, e > 0),
            ("thickness", h, h > 0),
            ("contact area", area, area > 0),
            ("loss factor", eta, eta >= 0),
        ):
            if not np.all(ok & np.isfinite(v)):
                raise BayesfootError(f"insole {name} must be positive and finite, got {v.tolist()}")
        k = e * area / h
        return cls(k=jnp.asarray(k), c=jnp.zeros(3), eta=jnp.asarray(eta))

    def impedance(self, omega: jnp.ndarray) -> jnp.ndarray:
        """Complex stiffness [N/m] per region and frequency: shape (3, len(omega))."""
        return self.k[:, None] * (1 + 1j * self.eta[:, None]) + 1j * omega * self.c[:, None]


def series(z_pad: jnp.ndarray, z_layer: jnp.ndarray) -> jnp.ndarray:
    """Exact series combination 1/z = 1/z_pad + 1/z_layer of complex stiffnesses."""
    return z_pad * z_layer / (z_pad + z_layer)


def validate_insole(insole: Insole) -> None:
    """Raise a clear error for a non-physical insole (negative or non-finite values)."""
    for name in ("k", "c", "eta"):
        v = np.asarray(getattr(insole, name), dtype=float)
        if v.shape != (3,):
            raise BayesfootError(f"insole {name} must have 3 values (heel, forefoot, toes), got shape {v.shape}")
        if not np.all(np.isfinite(v)) or np.any(v < 0) or (name == "k" and np.any(v == 0)):
            rule = "positive" if name == "k" else "non-negative"
            raise BayesfootError(f"insole {name} must be {rule} and finite, got {v.tolist()}")
