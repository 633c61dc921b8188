"""Settings for every test process, made before JAX compiles anything in it.

- One XLA CPU device per chain of the tiny two-chain runs, as ``bayesfoot sample`` sets up
  (:func:`bayesfoot.inference.sampling.configure_host_devices`): their chains then run in parallel and
  are traced and compiled once, not once per chain. An ``XLA_FLAGS`` that already sets the device count
  is kept.
- A JAX persistent compilation cache in each pytest process (each xdist worker). Many test files
  compile the same programs (the same tiny runs on the same synthetic data); the cache compiles each once
  per process. It is a fresh temporary folder, deleted at the end of the run, so nothing compiled from
  other code is ever read. It is set in this process only, not through the environment: the processes the
  tests start (Dask workers, the float32 sampler, CLI subprocesses) compile for themselves, and no two
  processes ever write one cache entry at once (JAX writes its entries without a lock unless its cache
  has a size limit, and that limit rescans the folder at every write, which made the suite slower).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

TEST_HOST_DEVICES = 2
_CACHE_ROOT_VAR = "BAYESFOOT_TEST_JAX_CACHE_ROOT"


def pytest_configure(config) -> None:
    import jax

    from bayesfoot.inference.sampling import configure_host_devices

    configure_host_devices(TEST_HOST_DEVICES)  # importing JAX does not start its backend; this precedes that
    worker = getattr(config, "workerinput", {}).get("workerid")
    if worker is None:  # the controller, or a run without xdist: it owns the folder (workers inherit its name)
        os.environ[_CACHE_ROOT_VAR] = tempfile.mkdtemp(prefix="bayesfoot-test-jax-cache-")
    jax.config.update("jax_compilation_cache_dir", str(Path(os.environ[_CACHE_ROOT_VAR]) / (worker or "main")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def pytest_unconfigure(config) -> None:
    if not hasattr(config, "workerinput") and _CACHE_ROOT_VAR in os.environ:
        shutil.rmtree(os.environ.pop(_CACHE_ROOT_VAR), ignore_errors=True)
