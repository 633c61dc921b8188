"""bayesfoot: hierarchical Bayesian calibration of lumped-parameter foot-ankle models.

Physics lives in :mod:`bayesfoot.models` (pure JAX), data in :mod:`bayesfoot.data`,
inference in :mod:`bayesfoot.inference`, figures in :mod:`bayesfoot.reports`.
"""

import jax

# The physics is written for float64 (see MODEL.md and the developers' brief).
jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
