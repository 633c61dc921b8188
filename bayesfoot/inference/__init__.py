"""Inference: priors, the hierarchical NumPyro model, NUTS, the least-squares baseline."""

import bayesfoot._jax  # noqa: F401  (float64 in JAX before any array is made)
from bayesfoot.inference.calibrate import calibrate
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.lsq import fit_lsq, thesis_epsilon
from bayesfoot.inference.run_file import write_run
from bayesfoot.inference.sampling import configure_host_devices, diagnose

__all__ = ["RunConfig", "calibrate", "configure_host_devices", "diagnose", "fit_lsq", "thesis_epsilon", "write_run"]
