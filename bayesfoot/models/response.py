"""Frequency response of a linearised lumped model (MODEL.md §4).

D(ω) = −ω²M + Σ_j z_j(ω) g_j g_jᵀ with z_j = k_j + iωc_j; the free block is
solved for a unit plate displacement, D_FF X_F = −D_Fc, X = [X_F; 1].
Transmissibilities are P·X; the apparent mass is the plate force over plate
acceleration, either from the constraint-reaction row (D_c·X)/(−ω²) or from the
sum of the sole-pad forces, normalised by the mass carried by one foot (M/2).
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from bayesfoot.errors import BayesfootError
from bayesfoot.models.insole import Insole, series
from bayesfoot.models.linear import LinearModel
from bayesfoot.models.solve import make_symmetric_solver
from bayesfoot.models.spec import ModelSpec

AM_METHODS = ("reaction", "pads")

ResponseFn = Callable[..., tuple[jnp.ndarray, jnp.ndarray]]


def _nonzero(v: float) -> bool:
    return v != 0.0


def make_response_function(spec: ModelSpec, lin: LinearModel, am_method: str = "reaction") -> ResponseFn:
    """Pure ``fn(log_params, body_mass_kg, freqs_hz, insole=None) -> (T, am)``.

    ``T``: complex (…, n_freq, n_outputs); ``am``: complex (…, n_freq), apparent
    mass normalised by body_mass/2. Jit-able, vmap-able and differentiable in
    ``log_params`` (natural logs of k then c, element order of the spec).
    """
    if am_method not in AM_METHODS:
        raise ValueError(f"am_method must be one of {AM_METHODS}, got {am_method!r}")
    g, p_out, m0, m1 = lin
    n_el, n_q = g.shape
    c = n_q - 1  # the constrained plate coordinate
    w = np.einsum("ji,jk->jik", g, g)  # element stiffness shape functions
    mass_nz = (m0 != 0) | (m1 != 0)
    pattern = mass_nz | (w != 0).any(axis=0)
    keys, solve = make_symmetric_solver(pattern[:c, :c])
    pads = [spec.letters.index(letter) for letter in spec.pad_elements]

    def entry(i: int, k: int, z, w2, half_mass):
        val = None
        if mass_nz[i, k]:
            val = -w2 * (m0[i, k] + half_mass * m1[i, k])
        for j in range(n_el):
            if _nonzero(w[j, i, k]):
                term = w[j, i, k] * z[j]
                val = term if val is None else val + term
        return val

    def fn(log_params, body_mass, freqs, insole: Insole | None = None):
        log_params = jnp.asarray(log_params)
        if log_params.shape != (2 * n_el,):  # shapes are static, so this holds under jit/vmap too
            raise BayesfootError(
                f"model {spec.name!r} takes {2 * n_el} log-parameters per subject, got shape {log_params.shape}"
            )
        omega = 2 * jnp.pi * jnp.asarray(freqs)
        w2 = omega**2
        k = jnp.exp(log_params[:n_el])
        damp = jnp.exp(log_params[n_el:])
        z = [k[j] + 1j * omega * damp[j] for j in range(n_el)]
        if insole is not None:
            z_layer = insole.impedance(omega)
            for r, j in enumerate(pads):
                z[j] = series(z[j], z_layer[r])
        half_mass = jnp.asarray(body_mass) / 2
        zero = jnp.zeros_like(z[0])
        entries = tuple(entry(i, kk, z, w2, half_mass) for i, kk in keys)
        rhs = tuple(
            zero if (e := entry(i, c, z, w2, half_mass)) is None else -e for i in range(c)
        )
        x = solve(entries, rhs)
        outputs = []
        for o in range(p_out.shape[0]):
            t = p_out[o, c] + zero
            for i in range(c):
                if _nonzero(p_out[o, i]):
                    t = t + p_out[o, i] * x[i]
            outputs.append(t)
        if am_method == "reaction":
            force = entry(c, c, z, w2, half_mass)
            for i in range(c):
                if pattern[c, i]:
                    force = force + entry(c, i, z, w2, half_mass) * x[i]
        else:
            force = zero
            for j in pads:
                elong = g[j, c] + sum(g[j, i] * x[i] for i in range(c) if _nonzero(g[j, i]))
                force = force - z[j] * elong
        am = force / (-w2) / half_mass
        return jnp.stack(outputs, axis=-1), am

    return fn
