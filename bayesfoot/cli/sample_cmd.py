"""``bayesfoot sample``: hierarchical Bayesian calibration with NUTS."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from bayesfoot.cli import FORCED_EXIT_CLEANUPS
from bayesfoot.cli.defaults import DEFAULT_MODEL, MODELS, POSTURES

#: exit code of a run that failed its convergence checks (README.md, "Exit codes")
EXIT_UNCONVERGED = 3


def add_data_args(p: argparse.ArgumentParser, postures: tuple[str, ...] = POSTURES) -> None:
    """--data, --posture, --band, --model (``sample`` and ``fit``); --band and --model default to None, so that
    a configuration file's values apply where they are not given."""
    p.add_argument("--data", metavar="FILE", help="measurement NetCDF (default: bundled SYNTHETIC)")
    p.add_argument("--posture", default="backward", choices=postures, metavar="P",
                   help="|".join(postures))
    p.add_argument("--band", nargs=2, type=float, default=None, metavar=("LO", "HI"),
                   help="transmissibility band [Hz] (default: 10 100)")
    p.add_argument("--model", default=None, choices=MODELS, help=f"model (default: {DEFAULT_MODEL})")


def add_run_args(p: argparse.ArgumentParser) -> None:
    """The options of a posterior run a lab sets every day (``sample`` and ``batch``); the rest come from
    ``--config FILE.toml`` (:func:`bayesfoot.inference.config.read_config_file`; docs/guide.md, "Configuration
    file"). Each defaults to None: unset, the file's value or RunConfig's default applies."""
    p.add_argument("--config", metavar="TOML", help="file of further options (default: none)")
    p.add_argument("--chains", type=int, metavar="N", help="NUTS chains, run in parallel (default: 4)")
    p.add_argument("--warmup", type=int, metavar="N", help="warm-up steps per chain (default: 500)")
    p.add_argument("--draws", type=int, metavar="N", help="draws/chain, more if unconverged (default: 1000)")
    p.add_argument("--seed", type=int, metavar="N", help="random seed (default: 0)")
    p.add_argument("--pool", nargs="+", metavar="P", help="parameters pooled over subjects (default: none)")
    p.add_argument("--exclude-areas", nargs="+", metavar="A", help="areas not fitted, still predicted (default: none)")


#: command-line option -> RunConfig option, for the options of :func:`add_data_args` and :func:`add_run_args`
FLAG_OPTIONS = {"model": "model", "band": "band_hz", "chains": "chains", "warmup": "warmup", "draws": "draws",
                "seed": "seed", "pool": "pooled", "exclude_areas": "exclude_areas"}


def run_config_from_args(args: argparse.Namespace, posture: str, flags: dict[str, str] = FLAG_OPTIONS):
    """The RunConfig of ``--config`` (if given) with the command line's ``flags`` (option -> RunConfig option)
    over it."""
    from bayesfoot.inference.config import RunConfig, read_config_file

    options = read_config_file(args.config) if getattr(args, "config", None) else {}
    for flag, name in flags.items():
        value = getattr(args, flag, None)
        if value is not None:
            options[name] = tuple(value) if isinstance(value, list) else value
    return RunConfig(posture=posture, **options)


def register(subparsers) -> None:
    p = subparsers.add_parser("sample", help="hierarchical Bayesian calibration (NUTS)",
                              epilog="--posture all: one joint model of every posture. --config: docs/guide.md.")
    add_data_args(p, POSTURES + ("all",))
    p.add_argument("--out", metavar="FILE", help="run file (default: run_<posture>.nc)")
    add_run_args(p)
    p.add_argument("--no-progress", action="store_true", help="no chain progress, stages only")
    p.set_defaults(func=run_sample, watch_interrupts=True)


def load_data(args):
    from bayesfoot.data import default_cohort_path, load_measurements
    from bayesfoot.inference.run_file import file_sha256

    path = args.data or default_cohort_path()
    ds = load_measurements(path)
    return ds, str(path), file_sha256(path)


def remove_partial_writes(out: Path) -> None:
    """Delete this process's half-written temporary files of ``out`` (``bayesfoot._files.atomic_write`` names)."""
    for tmp in out.resolve().parent.glob(f".{out.name}.{os.getpid()}.*.tmp"):
        tmp.unlink(missing_ok=True)


def run_sample(args: argparse.Namespace) -> int:
    from bayesfoot._compile_cache import enable_compile_cache
    from bayesfoot.inference.sampling import configure_host_devices

    cfg = run_config_from_args(args, args.posture)  # a bad option or file fails before JAX loads
    configure_host_devices(cfg.chains)  # must precede any JAX computation
    enable_compile_cache()
    from bayesfoot.inference import calibrate, write_run
    from bayesfoot.inference.progress import say, stage
    from bayesfoot.inference.summary import format_summary
    from bayesfoot.inference.verdict import stored_diagnostics

    out = Path(args.out or f"run_{args.posture}.nc")
    if not out.resolve().parent.is_dir():
        from bayesfoot.errors import BayesfootError

        raise BayesfootError(f"--out {out}: directory {out.resolve().parent} does not exist")
    FORCED_EXIT_CLEANUPS.append(lambda: remove_partial_writes(out))
    ds, source, sha = load_data(args)
    idata = calibrate(ds, cfg, source=source, data_sha256=sha, progress=not args.no_progress)
    diag = stored_diagnostics(idata)
    stage(say, f"writing {out}")
    write_run(idata, out)
    print(format_summary(idata, diag))
    print(f"wrote {out}")
    if not diag.ok:
        print(f"bayesfoot: convergence checks failed: {'; '.join(diag.failures)} (exit {EXIT_UNCONVERGED})",
              file=sys.stderr)
        return EXIT_UNCONVERGED
    return 0
