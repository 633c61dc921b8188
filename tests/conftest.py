"""Settings for every test process, made before JAX compiles anything in it.

- One XLA CPU device per chain of the tiny two-chain runs, as ``bayesfoot sample`` sets up
  (:func:`bayesfoot.inference.sampling.configure_host_devices`): their chains then run in parallel and
  are traced and compiled once, not once per chain. An ``XLA_FLAGS`` that already sets the device count
  is kept.
- One JAX persistent compilation cache for the whole run: every pytest process (the controller and each
  xdist worker) and every process the tests start (Dask workers, CLI subprocesses)
  reads and writes it, through the environment they inherit. Many tests compile the same programs (the
  same tiny runs on the same synthetic data, in several processes); each is then compiled once per run.
  The folder is fresh and temporary, deleted at the end of the run, so nothing compiled from other code is
  ever read. There is no size limit, so JAX writes without a lock (a limit makes it lock and rescan the
  folder at every write, which made the suite slower). Two processes may then write one entry at once; a
  process that reads such an entry half-written gets a zlib error, which JAX reports as a warning and
  answers by compiling the program itself (``jax._src.compiler._cache_read``), so a race costs time, not
  correctness.
- The tiny runs that several test files read (``tests/shared_runs.py``), made once per run, in a folder
  of the same temporary root.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from shared_runs import SHARED_RUNS_VAR, make_dataset, shared_run

TEST_HOST_DEVICES = 2
_CACHE_ENV = {
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
}
_OWNER_VAR = "BAYESFOOT_TEST_ROOT_OWNER"
_ROOT_VAR = "BAYESFOOT_TEST_ROOT"


def pytest_configure(config) -> None:
    if _OWNER_VAR not in os.environ:
        # the controller, or a run without xdist: it makes the folder and deletes it; the processes it
        # starts (xdist workers included) inherit the variables
        root = Path(tempfile.mkdtemp(prefix="bayesfoot-test-"))
        for sub in ("jax-cache", "runs"):
            (root / sub).mkdir()
        os.environ.update(_CACHE_ENV, **{_OWNER_VAR: str(os.getpid()), _ROOT_VAR: str(root),
                                         "JAX_COMPILATION_CACHE_DIR": str(root / "jax-cache"),
                                         SHARED_RUNS_VAR: str(root / "runs")})
    import jax

    from bayesfoot._jax import use_float64
    from bayesfoot.inference.sampling import configure_host_devices

    configure_host_devices(TEST_HOST_DEVICES)  # importing JAX does not start its backend; this precedes that
    use_float64()  # tests make arrays before they call bayesfoot's entry points, which switch it on themselves
    # in case JAX was imported before the variables were set (JAX reads them at import)
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


#: the shared runs made only for integration tests: a test that reads one is marked so
INTEGRATION_RUNS = {"options_run_file", "joint_cli_run_file"}


@pytest.hookimpl(tryfirst=True)  # before -m deselects
def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        if INTEGRATION_RUNS & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)


def pytest_unconfigure(config) -> None:
    if os.environ.get(_OWNER_VAR) == str(os.getpid()):
        shutil.rmtree(os.environ[_ROOT_VAR], ignore_errors=True)
        for name in (_OWNER_VAR, _ROOT_VAR, "JAX_COMPILATION_CACHE_DIR", SHARED_RUNS_VAR):
            os.environ.pop(name, None)


@pytest.fixture(scope="session")
def tiny_run_file() -> Path:
    """The default single-posture model on 3 SYNTHETIC subjects, 2 chains x (25 + 25) (read-only)."""
    return shared_run("tiny_run")


@pytest.fixture(scope="session")
def options_run_file() -> Path:
    """``shared_runs.OPTIONS`` (each subject's toe resonance, the apparent-mass discrepancy) on the same 3
    SYNTHETIC subjects."""
    return shared_run("options_run")


@pytest.fixture(scope="session")
def cli_run_file() -> Path:
    """``bayesfoot sample`` (``shared_runs.CLI_ARGS``, ``CLI_CONFIG``) on the same 3
    SYNTHETIC subjects; ``shared_runs.cli_output``: its exit code and console output."""
    return shared_run("cli_run")


@pytest.fixture(scope="session")
def joint_cli_run_file() -> Path:
    """``bayesfoot sample --posture all`` with ``shared_runs.JOINT_ARGS`` on 2 SYNTHETIC subjects;
    ``shared_runs.cli_output``: as above."""
    return shared_run("joint_cli_run")


@pytest.fixture(scope="session")
def dataset_factory():
    """``shared_runs.make_dataset``: small SYNTHETIC area-level datasets."""
    return make_dataset


@pytest.fixture(scope="session")
def small_dataset():
    return make_dataset()


@pytest.fixture(scope="session")
def small_data_file(tmp_path_factory, small_dataset):
    from bayesfoot.data import save_measurements

    path = tmp_path_factory.mktemp("data") / "small.nc"
    save_measurements(small_dataset[0], path)
    return path
