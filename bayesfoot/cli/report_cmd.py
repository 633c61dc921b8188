"""``bayesfoot report``: HTML uncertainty report of a run; ``bayesfoot compare``: PSIS-LOO comparison of runs."""

from __future__ import annotations

import argparse
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="self-contained HTML uncertainty report of a run file")
    p.add_argument("run", metavar="RUN.nc", help="run file written by 'bayesfoot sample'")
    p.add_argument("--out", metavar="DIR", help="output folder (default: RUN_report beside the run file)")
    p.set_defaults(func=run_report)

    c = subparsers.add_parser("compare", help="PSIS-LOO comparison of runs fitted to the same data")
    c.add_argument("runs", metavar="RUN.nc", nargs="+", help="two or more run files")
    c.add_argument("--out", metavar="DIR", help="output folder (default: ./compare_report)")
    c.set_defaults(func=run_compare)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr)


def run_report(args: argparse.Namespace) -> int:
    from bayesfoot.reports.report import REPORT_HTML, build_report
    from bayesfoot.reports.runfile import is_synthetic_run, load_run

    if is_synthetic_run(load_run(args.run)):
        print("*** SYNTHETIC DATA ***")
    out = build_report(args.run, args.out, log=_log)
    print(f"wrote {out / REPORT_HTML} (open it in any browser; figures as PNG and tables as CSV in {out})")
    return 0


def run_compare(args: argparse.Namespace) -> int:
    from bayesfoot.reports.compare import COMPARE_HTML, compare_runs

    out, cmp = compare_runs(args.runs, args.out, log=_log)
    cols = ["run", "rank", "elpd_loo", "p_loo", "elpd_diff", "dse", "weight", "warning", "convergence"]
    print(cmp.table[[c for c in cols if c in cmp.table]].to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    for name, verdict in (cmp.verdicts or {}).items():
        print(f"{'WARNING ' if not verdict.startswith('passed') else ''}{name} {verdict}")
    for note in cmp.warnings:
        print(f"WARNING {note}")
    print(f"wrote {out / COMPARE_HTML}")
    return 0
