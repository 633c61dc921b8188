"""Inference: the hierarchical NumPyro model, NUTS, the least-squares baseline.

The public face, loaded on first use (so that ``bayesfoot.inference.config`` can be read without loading JAX)::

    from bayesfoot.inference import RunConfig, calibrate, read_config_file, write_run
    idata = calibrate(ds, RunConfig(posture="backward", **read_config_file("my_run.toml")))
    write_run(idata, "run_backward.nc")
"""

from __future__ import annotations

import importlib

#: public name -> the module that defines it
_PUBLIC = {
    "ModelOptions": "config",
    "RunConfig": "config",
    "read_config_file": "config",
    "calibrate": "calibration",
    "fit_lsq": "lsq",
    "thesis_epsilon": "lsq",
    "read_run": "run_file",
    "write_run": "run_file",
    "configure_host_devices": "sampling",
    "diagnose": "sampling",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_PUBLIC[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
