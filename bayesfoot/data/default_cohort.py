"""The bundled SYNTHETIC cohort: the shipped file, or the same cohort simulated once into a cache."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import xarray as xr

from bayesfoot.data.cohort_config import COHORT_FILE, DEFAULT_SEED
from bayesfoot.data.io import load_measurements, save_measurements
from bayesfoot.data.synthetic import simulate_cohort


# ------------------------------------------------------------------ default cohort
def _cache_dir() -> Path:
    root = os.environ.get("BAYESFOOT_CACHE") or os.environ.get("XDG_CACHE_HOME")
    return Path(root) / "bayesfoot" if root else Path.home() / ".cache" / "bayesfoot"


def shipped_cohort_path() -> Path:
    """Where the package ships the default cohort (may be absent in a source checkout)."""
    return Path(str(resources.files("bayesfoot.data").joinpath("cohort", COHORT_FILE)))


def default_cohort_path() -> Path:
    """Path of the default synthetic cohort (seed 2018), generated on first use if not shipped."""
    shipped = shipped_cohort_path()
    if shipped.is_file():
        return shipped
    cached = _cache_dir() / COHORT_FILE
    if not cached.is_file():
        cached.parent.mkdir(parents=True, exist_ok=True)
        save_measurements(simulate_cohort(DEFAULT_SEED), cached)
    return cached


def load_default_cohort() -> xr.Dataset:
    """Load (and validate) the default synthetic cohort."""
    return load_measurements(default_cohort_path())
