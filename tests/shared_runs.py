"""Small SYNTHETIC datasets, and the tiny runs that several test files read, made once per test run.

A tiny calibration costs about a minute here, nearly all of it XLA compilation. Several test files check
different things about the same run (its groups and names, the reports made from it, PSIS-LOO, the
apparent-mass discrepancy it stores), so each such run is made once for the whole test run, by whichever
test process (xdist worker) asks first, while the others wait on a file lock, and every process reads the
same run file. The runs are far too short to converge: they check plumbing, not posteriors.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bayesfoot.data.schema import AREAS, build_dataset
from bayesfoot.models import POSTURES, get_model

#: where the controller of the test run keeps the shared run files (tests/conftest.py sets it)
SHARED_RUNS_VAR = "BAYESFOOT_TEST_SHARED_RUNS"

#: the single-posture run: 2 chains x (25 + 25), 20 predictive draws; otherwise the defaults (every parameter
#: varying, the gain discrepancy, dense subject blocks regularised at this warm-up length; the test data carry no H1
#: kernel moments)
TINY = dict(chains=2, warmup=25, draws=25, predictive_draws=20, max_tree_depth=5)
#: the joint run through the command line: its defaults (each subject's deviation per posture, dense subject
#: blocks), with the toes' factor and the apparent-mass discrepancy (off by default) and two parameters pooled,
#: without the shear that pooling turns on (test_shear.py covers it; its mode search would double this run's time)
#: (the likelihood and layout without them, and without the deviations, are checked on the traced model in
#: test_joint.py)
JOINT_ARGS = ["--chains", "1", "--warmup", "10", "--draws", "8", "--pool", "k_c", "c_f"]
JOINT_CONFIG = """[model]
toe_resonance = true
am_discrepancy = true
[sampler]
predictive_draws = 4
max_tree_depth = 4
shear = false
"""
#: the single-posture run through the command line: the default gain discrepancy and dense subject blocks, and the
#: toes left out of the likelihood
CLI_ARGS = ["--chains", "2", "--warmup", "15", "--draws", "10", "--exclude-areas", "toes"]
CLI_CONFIG = """[sampler]
predictive_draws = 4
max_tree_depth = 5
"""
#: a run of the optional components, off by default, with the default gain discrepancy: each subject's own toe
#: resonance and the apparent-mass discrepancy
OPTIONS = dict(chains=1, warmup=15, draws=10, predictive_draws=4, max_tree_depth=5,
               toe_resonance=True, toe_resonance_per_subject=True, am_discrepancy=True, discrepancy="gain")


def make_dataset(n_subjects=3, posture="backward", noise=0.02, seed=0, per_subject_am=True, postures=None):
    """Area-level data from fas8 with subject effects and complex noise; returns (ds, truth).

    ``postures`` (a list) makes a multi-posture file whose subjects keep one shared
    deviation from each posture's default parameters; truth is then (n_postures, S, P).
    """
    rng = np.random.default_rng(seed)
    m = get_model("fas8")
    postures = list(postures or [posture])
    f = np.arange(10.0, 121.0, 5.0)
    fam = np.arange(1.0, 20.01, 1.0)
    mass = 70.0 + 10.0 * rng.standard_normal(n_subjects)
    dev = 0.1 * rng.standard_normal((n_subjects, m.n_params))
    truth = np.array([m.default_log_params(p) + dev for p in postures])
    t = np.zeros((n_subjects, len(postures), len(AREAS), len(f)), complex)
    am = np.zeros((n_subjects, len(postures), len(fam)), complex)
    for j, p in enumerate(postures):
        fn = m.response_function(p)
        for s in range(n_subjects):
            tt, aa = fn(truth[j, s], mass[s], np.concatenate([f, fam]))
            t[s, j] = np.asarray(tt[: len(f)]).T
            am[s, j] = np.asarray(aa[len(f):])
    t += noise * (rng.standard_normal(t.shape) + 1j * rng.standard_normal(t.shape))
    am += noise * (rng.standard_normal(am.shape) + 1j * rng.standard_normal(am.shape))
    ds = build_dataset(
        transmissibility=t, coherence=np.full(t.shape, 0.99), frequency=f,
        subjects=[f"S{i + 1:02d}" for i in range(n_subjects)], postures=postures, locations=list(AREAS),
        anthropometry={"body_mass_kg": mass},
        apparent_mass=am if per_subject_am else am.mean(axis=0), frequency_am=fam,
        attrs={"synthetic": 1, "title": "SYNTHETIC test data"},
    )
    return ds, (truth[0] if len(postures) == 1 else truth)


def joint_dataset():
    """2 subjects in all three postures (the joint run's data)."""
    return make_dataset(n_subjects=2, postures=list(POSTURES), seed=3)


def _calibrate(path: Path, data_sha256: str = "", **config) -> None:
    """``calibrate`` with ``RunConfig(posture="backward", **config)`` on the 3 subjects of ``make_dataset()``,
    written to ``path``."""
    from bayesfoot.inference import RunConfig, calibrate, write_run

    write_run(calibrate(make_dataset()[0], RunConfig(posture="backward", **config), source="test",
                        data_sha256=data_sha256, progress=False, log=lambda s: None), path)


def _cli_sample(path: Path, ds, args: list[str], config: str) -> None:
    """``bayesfoot sample`` on ``ds`` (saved beside ``path``) with the configuration file of text ``config``;
    the exit code and console output are kept in ``path.with_suffix('.out')``, its first line the code."""
    from bayesfoot.cli import main
    from bayesfoot.data import save_measurements

    data = save_measurements(ds, path.with_name(f"{path.stem}_data.nc"))
    toml = path.with_name(f"{path.stem}.toml")
    toml.write_text(config)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        # progress as lines: not a terminal
        rc = main(["sample", "--data", str(data), *args, "--config", str(toml), "--out", str(path)])
    path.with_suffix(".out").write_text(f"{rc}\n{out.getvalue()}")


BUILDERS: dict[str, Callable[[Path], None]] = {
    # the default single-posture model (10-100 Hz) in float64
    "tiny_run": lambda path: _calibrate(path, "test-sha", band_hz=(10.0, 100.0), seed=0, **TINY),
    # OPTIONS (no shear: its own tests cover it with these options)
    "options_run": lambda path: _calibrate(path, **OPTIONS),
    "cli_run": lambda path: _cli_sample(path, make_dataset()[0], CLI_ARGS, CLI_CONFIG),
    "joint_cli_run": lambda path: _cli_sample(path, joint_dataset()[0], ["--posture", "all", *JOINT_ARGS],
                                              JOINT_CONFIG),
}


def cli_output(run_file: Path) -> tuple[int, str]:
    """(exit code, console output) of a shared command-line run."""
    rc, text = run_file.with_suffix(".out").read_text().split("\n", 1)
    return int(rc), text


def read_with_config(run_file: Path):
    """(InferenceData, RunConfig) of a shared run file: the run and the configuration it was made with."""
    from bayesfoot.inference import RunConfig
    from bayesfoot.inference.run_file import read_run

    idata = read_run(run_file)
    return idata, RunConfig.from_json(idata.posterior.attrs["run_config"])


def shared_run(name: str) -> Path:
    """The run file ``name`` (a key of BUILDERS), made by the first test process that asks for it."""
    root = Path(os.environ[SHARED_RUNS_VAR])
    path = root / f"{name}.nc"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, also when the builder raises
        if not path.exists():
            BUILDERS[name](path)
    return path


def sample_config(*argv: str, toml: str = "", command: str = "sample"):
    """The RunConfig that ``bayesfoot <command> *argv`` would run, with a configuration file of text ``toml``
    (none if empty); ``sample``'s posture, ``batch``'s base settings."""
    import tempfile

    from bayesfoot.cli import build_parser
    from bayesfoot.cli.batch_cmd import batch_base_config
    from bayesfoot.cli.sample_cmd import run_config_from_args

    with tempfile.TemporaryDirectory() as tmp:
        if toml:
            path = Path(tmp) / "options.toml"
            path.write_text(toml)
            argv = (*argv, "--config", str(path))
        if command == "batch":
            args = build_parser().parse_args(["batch", "--out", tmp, *argv])
            return batch_base_config(args, args.posture or list(POSTURES))
        args = build_parser().parse_args([command, *argv])
        return run_config_from_args(args, args.posture)
