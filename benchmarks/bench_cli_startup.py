"""Wall time of the command line's instant answers: ``bayesfoot --help``, ``--version``, ``sample --help``.

Each command runs in a fresh interpreter (``python -m bayesfoot``), ``--repeat`` times; the median and the range
are printed in seconds. ``--check-imports`` also reports whether building the parser imported JAX. ``--tree DIR``
times the package in DIR instead (put first on PYTHONPATH), e.g. an earlier commit's
``git archive COMMIT bayesfoot | tar -x -C DIR``.

    python benchmarks/bench_cli_startup.py --repeat 7 --check-imports
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

COMMANDS: tuple[tuple[str, ...], ...] = (("--help",), ("--version",), ("sample", "--help"))


def _env(tree: str | None) -> dict[str, str]:
    """The environment with ``tree`` first on PYTHONPATH (unchanged for None)."""
    env = dict(os.environ)
    if tree:
        env["PYTHONPATH"] = os.pathsep.join([tree, *filter(None, [env.get("PYTHONPATH")])])
    return env


def time_command(argv: tuple[str, ...], repeat: int, tree: str | None = None) -> list[float]:
    """Wall seconds of ``python -m bayesfoot ARGV`` in ``repeat`` fresh processes (each must exit 0)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "bayesfoot", *argv], check=True, stdout=subprocess.DEVNULL,
                       env=_env(tree))
        times.append(time.perf_counter() - t0)
    return times


def jax_imported_by_parser(tree: str | None = None) -> bool:
    """Whether ``import bayesfoot.cli`` and ``build_parser()`` load JAX, in a fresh interpreter."""
    code = "import sys, bayesfoot.cli as c; c.build_parser(); print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=_env(tree))
    return out.stdout.strip() == "True"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="fresh processes per command (default: 7)")
    ap.add_argument("--check-imports", action="store_true", help="also report whether the parser imports JAX")
    ap.add_argument("--tree", metavar="DIR", help="time the bayesfoot package in DIR (default: the installed one)")
    args = ap.parse_args()
    print(f"{'command':28s} {'median [s]':>10s} {'min [s]':>8s} {'max [s]':>8s}  (n = {args.repeat})")
    for argv in COMMANDS:
        t = time_command(argv, args.repeat, args.tree)
        print(f"{'bayesfoot ' + ' '.join(argv):28s} {statistics.median(t):10.3f} {min(t):8.3f} {max(t):8.3f}")
    if args.check_imports:
        print(f"building the parser imports JAX: {jax_imported_by_parser(args.tree)}")


if __name__ == "__main__":
    main()
