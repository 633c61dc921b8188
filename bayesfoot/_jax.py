"""Imported first by every subpackage that computes with JAX: enables float64 before any array exists.

The physics is written for float64 (MODEL.md). ``bayesfoot`` itself and ``bayesfoot.cli`` do not import
this module, so that ``bayesfoot --help`` starts without loading JAX.
"""

import jax

jax.config.update("jax_enable_x64", True)
