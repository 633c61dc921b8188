"""bayesfoot: hierarchical Bayesian calibration of lumped-parameter foot-ankle models.

Physics lives in :mod:`bayesfoot.models` (pure JAX), data in :mod:`bayesfoot.data`,
inference in :mod:`bayesfoot.inference`, figures in :mod:`bayesfoot.reports`.
Importing this package loads no JAX, and importing a subpackage changes no JAX setting: the functions that
build or run models switch JAX to float64 when called (:mod:`bayesfoot._jax`).
"""

from bayesfoot._compile_cache import quiet_xla_log_on_command_line

quiet_xla_log_on_command_line()  # before anything loads JAX: XLA reads its log level then

__version__ = "0.1.0"
