"""64-bit floats in JAX, switched on by the functions that compute, not by importing bayesfoot.

The physics is written for float64 (MODEL.md). JAX's setting is process-wide: :func:`use_float64` turns it on
(``jax_enable_x64``), and the entry points that build or run models (:func:`bayesfoot.models.get_model`,
:func:`bayesfoot.inference.calibrate`, …) carry :func:`float64`, so it is on before they make an array.
The command line sets ``JAX_ENABLE_X64=1`` before JAX loads.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)


def use_float64() -> None:
    """Switch JAX to 64-bit floats for this process (a no-op where they are on)."""
    import jax

    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)


def float64(fn: F) -> F:
    """``fn`` with :func:`use_float64` called before it runs."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        use_float64()
        return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
