"""Command-line interface: parses arguments and calls one library function per command.

Each command group lives in its own module with a ``register(subparsers)``
function; add a module to ``COMMAND_MODULES`` to add a group. Building the parser
imports no JAX (choices and defaults come from :mod:`bayesfoot.cli.defaults`), so
``--help``, ``--version`` and usage errors answer at once; a command imports what it
needs when it runs.

Exit codes (README.md, "Exit codes"): 0 done; 1 a bayesfoot error in the input or the
run (one line); 2 a usage error (one line); 3 a run that failed its convergence checks;
130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable

from bayesfoot import __version__
from bayesfoot.errors import BayesfootError

COMMAND_MODULES = (
    "bayesfoot.cli.model_cmd",
    "bayesfoot.cli.sample_cmd",
    "bayesfoot.cli.fit_cmd",
    "bayesfoot.cli.data_cmd",
    "bayesfoot.cli.frf_cmd",
    "bayesfoot.cli.report_cmd",
    "bayesfoot.cli.insole_cmd",
    "bayesfoot.cli.sbc_cmd",
    "bayesfoot.cli.batch_cmd",
)
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
_PARSER_ATTR = "_bayesfoot_command_parser"
#: seconds a Ctrl-C waits for a command to stop cleanly before the process exits at once (code inside XLA, such
#: as a compilation, or the interpreter's exit waiting for a running computation, may not notice it for minutes)
INTERRUPT_GRACE_S = 3.0
#: called (in order) before an interrupted command is ended at once: each removes what its command was writing
FORCED_EXIT_CLEANUPS: list[Callable[[], None]] = []
_interrupt_reported = threading.Event()
_watching = threading.Event()
_wakeup_sockets: list[socket.socket] = []


def _report_interrupt() -> None:
    """Print ``bayesfoot: interrupted`` to stderr, once per process."""
    if not _interrupt_reported.is_set():
        _interrupt_reported.set()
        print("bayesfoot: interrupted", file=sys.stderr, flush=True)


def _force_exit(grace_s: float) -> None:
    """After ``grace_s``: run FORCED_EXIT_CLEANUPS, kill child processes, say so, and exit 130 at once."""
    time.sleep(grace_s)
    for cleanup in FORCED_EXIT_CLEANUPS:
        try:
            cleanup()
        except Exception:  # noqa: BLE001 (the exit must happen)
            pass
    if "multiprocessing" in sys.modules:  # e.g. processes of an embedded Dask cluster
        for child in sys.modules["multiprocessing"].active_children():
            child.kill()
    _report_interrupt()
    os._exit(EXIT_INTERRUPTED)


def watch_interrupts(grace_s: float = INTERRUPT_GRACE_S) -> None:
    """Make a Ctrl-C end the process within ``grace_s`` even while the main thread is inside XLA.

    The signal still raises KeyboardInterrupt in the main thread (a clean stop, handled by :func:`main`);
    the C-level handler also writes to a wakeup socket, which a daemon thread reads at once, and that
    thread ends the process if the clean stop has not done so in time. Call from the main thread.
    """
    if _watching.is_set() or threading.current_thread() is not threading.main_thread():
        return
    _watching.set()
    reader, writer = socket.socketpair()
    _wakeup_sockets.extend((reader, writer))  # kept open for the life of the process
    writer.setblocking(False)
    signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)

    def watch() -> None:
        while True:
            if signal.SIGINT in reader.recv(64):
                _force_exit(grace_s)

    threading.Thread(target=watch, name="bayesfoot-interrupt", daemon=True).start()


def format_default(value: object) -> str:
    """An option's default as typed on the command line: ``10 100`` for a pair, ``0.5`` for a float."""
    if isinstance(value, (list, tuple)):
        return " ".join(format_default(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help unless the help states it (a flag: off; an empty list: none);
    options are listed in a column 30 characters wide."""

    def __init__(self, prog: str, **kwargs) -> None:
        super().__init__(prog, max_help_position=30, **kwargs)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "default" in text or not action.option_strings or default is None or default is argparse.SUPPRESS:
            return text
        shown = "off" if default is False else "none" if default == () else format_default(default)
        return f"{text} (default: {shown.replace('%', '%%')})"


class ArgumentParser(argparse.ArgumentParser):
    """argparse with :class:`HelpFormatter` and one-line usage errors (exit 2) that name the command's --help."""

    def __init__(self, *args, formatter_class: type[argparse.HelpFormatter] = HelpFormatter, **kwargs) -> None:
        super().__init__(*args, formatter_class=formatter_class, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        line = " ".join(message.split())
        self.exit(EXIT_USAGE, f"{self.prog}: error: {line} ({self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if not hasattr(namespace, _PARSER_ATTR):  # the innermost command's parser finishes first
            setattr(namespace, _PARSER_ATTR, self)
        return namespace, extras

    def parse_args(self, args=None, namespace=None) -> argparse.Namespace:  # type: ignore[override]
        """As argparse, but unrecognised arguments are reported by the command they were given to."""
        namespace, extras = self.parse_known_args(args, namespace)
        parser = vars(namespace).pop(_PARSER_ATTR, self)
        if extras:
            parser.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="bayesfoot",
        description="Bayesian calibration of foot-ankle vibration models.",
    )
    parser.add_argument("--version", action="version", version=f"bayesfoot {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit code (usage errors, ``--help`` and ``--version`` exit from argparse)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return EXIT_USAGE
    if getattr(args, "watch_interrupts", False):
        watch_interrupts()
    os.environ["JAX_ENABLE_X64"] = "1"  # float64 (bayesfoot._jax) from JAX's first array, here and in Dask workers
    try:
        return int(args.func(args) or 0)
    except BayesfootError as err:
        print(f"bayesfoot: error: {err}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        _report_interrupt()
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
