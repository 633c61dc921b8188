"""Command-line interface: parses arguments and calls one library function per command.

Each command group lives in its own module with a ``register(subparsers)``
function; add a module to ``COMMAND_MODULES`` to add a group.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from bayesfoot import __version__
from bayesfoot.errors import BayesfootError

COMMAND_MODULES = (
    "bayesfoot.cli.model_cmd",
    "bayesfoot.cli.sample_cmd",
    "bayesfoot.cli.data_cmd",
    "bayesfoot.cli.frf_cmd",
    "bayesfoot.cli.report_cmd",
    "bayesfoot.cli.insole_cmd",
    "bayesfoot.cli.sbc_cmd",
    "bayesfoot.cli.batch_cmd",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bayesfoot",
        description="Bayesian calibration of foot-ankle vibration models.",
    )
    parser.add_argument("--version", action="version", version=f"bayesfoot {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BayesfootError as err:
        print(f"bayesfoot: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
