"""``bayesfoot batch``: many fits at once (data files × postures × bands) on Dask."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from bayesfoot.cli.defaults import BATCH_POSTURES, DEFAULT_MODEL, MODELS, POSTURES
from bayesfoot.cli.sample_cmd import EXIT_UNCONVERGED, FLAG_OPTIONS, add_run_args, run_config_from_args

if TYPE_CHECKING:
    from bayesfoot.inference.config import RunConfig


def register(subparsers) -> None:
    p = subparsers.add_parser("batch", help="many fits at once (files x postures x bands) on Dask")
    p.add_argument("--data", nargs="+", metavar="FILE",
                   help="measurement NetCDFs (default: bundled SYNTHETIC)")
    p.add_argument("--posture", nargs="+", choices=BATCH_POSTURES, default=None, metavar="P",
                   help="postures; all: joint (default: the three)")
    p.add_argument("--band", nargs=2, type=float, action="append", metavar=("LO", "HI"),
                   help="band [Hz], repeatable (default: 10 100)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder of run files and batch.json")
    p.add_argument("--workers", type=int, default=1, metavar="N", help="local Dask worker processes")
    p.add_argument("--scheduler", metavar="ADDR",
                   help="Dask scheduler, tcp://host:port (default: none)")
    p.add_argument("--overwrite", action="store_true",
                   help="refit outputs of other settings")
    p.add_argument("--retries", type=int, default=2, metavar="N", help="retries of a failed fit")
    p.add_argument("--model", default=None, choices=MODELS, help=f"model (default: {DEFAULT_MODEL})")
    add_run_args(p)
    p.set_defaults(func=run_batch_cmd)


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_table(entries: list[dict]) -> str:
    """fit, status, R-hat, min ESS, divergences, seconds, convergence checks."""
    width = max([len(e["fit"]) for e in entries] + [3])
    lines = [f"{'fit':{width}s} {'status':8s} {'R-hat':>6s} {'min ESS':>8s} {'div.':>5s} {'seconds':>8s}  checks"]
    for e in entries:
        d = e["diagnostics"] or {}
        checks = "-" if not d else ("pass" if d["ok"] else "FAIL")
        status = e["status"] + (" *" if e.get("resumed") else "")
        lines.append(f"{e['fit']:{width}s} {status:8s} {_fmt(d.get('max_rhat'), '6.3f')} "
                     f"{_fmt(d.get('min_ess_bulk'), '8.0f')} {_fmt(d.get('divergences'), '5d')} "
                     f"{_fmt(e['seconds'], '8.0f')}  {checks}")
    if any(e.get("resumed") for e in entries):
        lines.append("* done by an earlier run (same configuration and data): not refitted")
    return "\n".join(lines)


def batch_base_config(args: argparse.Namespace, postures: list[str]) -> RunConfig:
    """The batch's shared settings; each fit sets its posture and band (``RunConfig.for_job``). They are read for
    the joint model when the batch has a joint fit, so that its own options (``posture_deviation``) are
    accepted; a single-posture fit then leaves those at their defaults."""
    flags = {flag: name for flag, name in FLAG_OPTIONS.items() if flag != "band"}  # --band: one per fit
    return run_config_from_args(args, "all" if "all" in postures else "backward", flags=flags)


def run_batch_cmd(args: argparse.Namespace) -> int:
    from bayesfoot._compile_cache import enable_compile_cache
    from bayesfoot.data import default_cohort_path
    from bayesfoot.orchestration.batch import MANIFEST_NAME, plan_batch, run_batch

    enable_compile_cache()  # before the first compilation; workers started here inherit it

    postures = args.posture or list(POSTURES)
    base = batch_base_config(args, postures)
    plan = plan_batch(args.data or [default_cohort_path()], postures,
                      [tuple(b) for b in (args.band or [base.band_hz])], base, args.out, overwrite=args.overwrite)
    synthetic = sorted({j.data for j in plan.jobs if j.synthetic})
    if synthetic:
        print(f"*** SYNTHETIC DATA: {', '.join(synthetic)} ***")
    try:
        entries = run_batch(plan, workers=args.workers, scheduler=args.scheduler, retries=args.retries)
    except KeyboardInterrupt:
        print(f"interrupted: finished fits are in {plan.out} (see {MANIFEST_NAME}); "
              "run the same command again to resume", file=sys.stderr)
        return 130
    print(format_table(entries))
    if synthetic:
        print("*** these fits are of SYNTHETIC data, not measurements of people ***")
    print(f"wrote {plan.out / MANIFEST_NAME}")
    failed = [e["fit"] for e in entries if e["status"] != "ok"]
    if failed:
        print(f"bayesfoot: {len(failed)} of {len(entries)} fits failed: {', '.join(failed)} "
              f"(messages in {plan.out / MANIFEST_NAME})", file=sys.stderr)
        return 1
    unconverged = [e["fit"] for e in entries if not e["diagnostics"]["ok"]]
    if unconverged:
        print(f"bayesfoot: {len(unconverged)} of {len(entries)} fits failed their convergence checks: "
              f"{', '.join(unconverged)} (exit {EXIT_UNCONVERGED})", file=sys.stderr)
        return EXIT_UNCONVERGED
    return 0
