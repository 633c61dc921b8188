"""Inference: priors, the hierarchical NumPyro model, NUTS, the least-squares baseline."""

from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.lsq import fit_lsq, thesis_epsilon
from bayesfoot.inference.run import calibrate, write_run
from bayesfoot.inference.sampling import configure_host_devices, diagnose

__all__ = ["RunConfig", "calibrate", "configure_host_devices", "diagnose", "fit_lsq", "thesis_epsilon", "write_run"]
