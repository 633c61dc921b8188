"""A NumPyro model's potential (− log density) on one flat unconstrained vector: its mode and curvature.

Shared by the shear's slopes (:mod:`.shear`) and the insole identification's start
(:mod:`bayesfoot.design.identify`): L-BFGS on the jitted potential, and
Hessian–vector products as central differences of the same compiled gradient
(no second compilation, as forward-over-reverse autodiff would need).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from numpyro import handlers
from numpyro.infer.util import potential_energy, unconstrain_fn
from scipy.optimize import OptimizeResult, minimize


def flat_potential(model_fn, init: dict) -> tuple[Callable, np.ndarray, dict[str, np.ndarray]]:
    """Potential energy as a function of one flat unconstrained vector, its start and each site's indices.

    Latent sites missing from ``init`` start at a prior draw. The start is found
    inside ``jax.jit``: tracing the model eagerly evaluates the likelihood op by op.
    """
    z0 = jax.jit(lambda: unconstrain_fn(handlers.seed(model_fn, 0), (), {}, init))()
    x0, unravel = ravel_pytree(z0)
    index = {k: np.asarray(v).astype(int) for k, v in unravel(jnp.arange(x0.size, dtype=x0.dtype)).items()}
    return (lambda x: potential_energy(model_fn, (), {}, unravel(x))), np.asarray(x0), index


def minimise(potential: Callable, x0: np.ndarray, free: np.ndarray | None = None,
             max_iter: int = 1000) -> tuple[np.ndarray, OptimizeResult, Callable]:
    """L-BFGS on ``potential`` from ``x0`` over the coordinates ``free`` (default all; the rest stay at ``x0``).

    Returns the full minimiser, scipy's result and the jitted value-and-gradient (for
    :func:`hessian_vector_product`).
    """
    x0 = np.asarray(x0, dtype=float)
    free = np.arange(x0.size) if free is None else np.asarray(free)
    value_and_grad = jax.jit(jax.value_and_grad(potential))

    def fun(y):
        v, g = value_and_grad(jnp.asarray(x0).at[free].set(y))
        return float(v), np.asarray(g, dtype=float)[free]

    res = minimize(fun, x0[free], jac=True, method="L-BFGS-B", options={"maxiter": max_iter})
    x = x0.copy()
    x[free] = res.x
    return x, res, value_and_grad


def hessian_vector_product(value_and_grad: Callable, x: np.ndarray, v: np.ndarray, step: float = 1e-5) -> np.ndarray:
    """H(x)·v by central differences of the gradient, ``step`` in unconstrained units."""
    x, v = np.asarray(x, dtype=float), np.asarray(v, dtype=float)
    grad = [np.asarray(value_and_grad(jnp.asarray(x + sign * step * v))[1], dtype=float) for sign in (1, -1)]
    return (grad[0] - grad[1]) / (2 * step)
