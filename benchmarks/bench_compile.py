"""Benchmark: XLA compilation time, the start-up cost of every run and most of the test suite's time.

Two measurements, in one process:
  1. Compiling a standard-normal draw of one size laid out in several shapes, side by side:
     ``jax.random.normal(key, shape)`` against the same numbers drawn flat and reshaped (identical values,
     checked). ``white_complex_noise`` (the posterior predictive's replicated noise) draws flat.
  2. One tiny calibration (the tests' size by default: 3 SYNTHETIC subjects, 2 chains x (15 + 10), float64),
     timed per stage, with the XLA compile time and the number of compiled programs of each stage, from JAX's
     compile events and log.

  3. ``--cold-warm``: ``bayesfoot sample --posture backward`` on the bundled SYNTHETIC cohort twice, each in a
     fresh process, with one persistent compilation cache folder (``XDG_CACHE_HOME`` pointed at a new temporary
     folder): cold (the folder empty), then warm. Per run: wall time, XLA compile seconds (JAX's
     backend-compile events, which on a cache hit time the cache read), tracing and lowering seconds, and the
     cache's hits and misses. ``--sample-args`` replaces the sampler settings (default a reduced
     ``--chains 2 --warmup 30 --draws 30``: what is compiled does not depend on the number of iterations).

Usage: python benchmarks/bench_compile.py [--subjects 3] [--skip-run] [--cold-warm [--sample-args "..."]]
"""

from __future__ import annotations

import argparse
import logging
import math
import platform
import re
import time

import jax
import numpy as np

from bayesfoot._jax import use_float64

use_float64()  # the physics in float64 (bayesfoot._jax)

SHAPES = [(2, 3, 19, 5), (2, 3, 95), (2, 285), (570,)]


def compile_seconds(fn, *args) -> float:
    """Wall time [s] to lower and compile ``jax.jit(fn)`` for ``args`` (no execution)."""
    t0 = time.perf_counter()
    jax.jit(fn).lower(*args).compile()
    return time.perf_counter() - t0


def random_normal_table() -> list[str]:
    key = jax.random.PRNGKey(0)
    rows = ["| shape of the draw | shaped draw: compile s | flat draw, reshaped: compile s | same values |",
            "|---|---|---|---|"]
    for shape in SHAPES:
        n = math.prod(shape)
        shaped = compile_seconds(lambda k, s=shape: jax.random.normal(k, s), key)
        flat = compile_seconds(lambda k, s=shape, n=n: jax.random.normal(k, (n,)).reshape(s), key)
        same = np.array_equal(jax.random.normal(key, shape), jax.random.normal(key, (n,)).reshape(shape))
        rows.append(f"| {shape} | {shaped:.2f} | {flat:.2f} | {same} |")
    return rows


class CompileLog(logging.Handler):
    """Counts the programs JAX compiles (its ``jax_log_compiles`` messages) and their compile seconds."""

    PATTERN = re.compile(r"Finished XLA compilation of (.+?) in ([\d.e-]+) sec")

    def __init__(self):
        super().__init__()
        self.programs: list[tuple[str, float]] = []

    def emit(self, record):
        m = self.PATTERN.search(record.getMessage())
        if m:
            self.programs.append((m.group(1), float(m.group(2))))


def tiny_calibration_table(n_subjects: int) -> list[str]:
    """Stages of one tiny calibration: wall time, compile time and programs compiled in each."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from shared_runs import make_dataset  # the tests' SYNTHETIC data

    from bayesfoot.inference import RunConfig, calibrate

    ds, _ = make_dataset(n_subjects=n_subjects)
    handler = CompileLog()
    logger = logging.getLogger("jax")
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING)
    logger.propagate = False
    jax.config.update("jax_log_compiles", True)
    cfg = RunConfig(posture="backward", band_hz=(10.0, 100.0), chains=2, warmup=15, draws=10, predictive_draws=4,
                    max_tree_depth=5)
    marks = []  # (stage that starts, time, programs so far)
    t0 = time.perf_counter()

    def log(message: str) -> None:
        stage = message.split(":")[0] if ":" in message else " ".join(message.split()[:2])
        marks.append((stage, time.perf_counter() - t0, len(handler.programs)))

    calibrate(ds, cfg, source="benchmark", progress=False, log=log)
    marks.append(("end", time.perf_counter() - t0, len(handler.programs)))
    jax.config.update("jax_log_compiles", False)
    stages: dict[str, list[float]] = {}  # stage -> [wall s, compile s, programs], consecutive messages merged
    begin = [("set-up (observations, priors)", 0.0, 0)] + marks[:-1]
    for (stage, t_a, n_a), (_, t_b, n_b) in zip(begin, marks):
        row = stages.setdefault(stage, [0.0, 0.0, 0])
        row[0] += t_b - t_a
        row[1] += sum(t for _, t in handler.programs[n_a:n_b])
        row[2] += n_b - n_a
    rows = ["| stage (from the run's log) | wall s | XLA compile s | programs compiled |", "|---|---|---|---|"]
    rows += [f"| {stage} | {w:.1f} | {c:.1f} | {n} |" for stage, (w, c, n) in stages.items() if w >= 0.05 or n]
    total = sum(t for _, t in handler.programs)
    rows.append(f"| **total** | **{marks[-1][1]:.1f}** | **{total:.1f}** | **{len(handler.programs)}** |")
    return rows


#: the child process of a ``--cold-warm`` run: ``bayesfoot sample`` with JAX's compile events summed into a JSON file
CHILD = r"""
import json, logging, sys, time
from jax import monitoring
out, argv = sys.argv[1], sys.argv[2:]
t = {"backend_compile_s": 0.0, "programs": 0, "trace_s": 0.0, "lower_s": 0.0, "cache_hits": 0, "cache_misses": 0}
names = {"/jax/core/compile/backend_compile_duration": "backend_compile_s",
         "/jax/core/compile/jaxpr_trace_duration": "trace_s",
         "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s"}
slow = []
def on_duration(event, duration, **kw):
    if event in names:
        t[names[event]] += duration
        t["programs"] += event.endswith("backend_compile_duration")
        if event.endswith("backend_compile_duration"):
            slow.append((round(duration, 1), str(kw.get("fun_name", "?"))))
class Misses(logging.Handler):
    def emit(self, record):
        if "PERSISTENT COMPILATION CACHE MISS" in record.getMessage():
            t.setdefault("missed", []).append(str(record.args[0]))
log = logging.getLogger("jax._src.compiler")
log.addHandler(Misses())
log.setLevel(logging.DEBUG)
def on_event(event, **kw):
    for k in ("cache_hits", "cache_misses"):
        t[k] += event == "/jax/compilation_cache/" + k
monitoring.register_event_duration_secs_listener(on_duration)
monitoring.register_event_listener(on_event)
from bayesfoot.cli import main
t0 = time.perf_counter()
rc = main(argv)
t["wall_s"], t["rc"] = time.perf_counter() - t0, rc
t["slowest"] = sorted(slow, reverse=True)[:3]
open(out, "w").write(json.dumps(t))
"""
DEFAULT_SAMPLE_ARGS = "--chains 2 --warmup 30 --draws 30"
#: XLA's slow-compile alarm, a C++ LOG(ERROR) that the ``bayesfoot`` command keeps off its console
ALARM = "Very slow compile"


def cold_warm_table(sample_args: str, keep: str | None = None) -> list[str]:
    """Cold and warm ``bayesfoot sample --posture backward`` in fresh processes sharing one new cache folder
    (under ``keep``, kept, if given: then the first run is cold only if that folder is new)."""
    import contextlib
    import json
    import os
    import shlex
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    rows = ["| run | wall s | XLA compile s | programs | cache hits | cache misses | trace s | lower s |",
            "|---|---|---|---|---|---|---|---|"]
    notes = []
    with (contextlib.nullcontext(keep) if keep else tempfile.TemporaryDirectory(prefix="bayesfoot-bench-")) as tmp:
        env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "BAYESFOOT_NO_COMPILE"))}
        env["XDG_CACHE_HOME"] = str(Path(tmp) / "cache")
        for label in ("cold (empty cache)", "warm (same cache)"):
            stats = Path(tmp) / "stats.json"
            argv = ["sample", "--posture", "backward", *shlex.split(sample_args),
                    "--out", str(Path(tmp) / "run.nc")]
            proc = subprocess.run([sys.executable, "-c", CHILD, str(stats), *argv], env=env, capture_output=True,
                                  text=True)
            if not stats.exists():
                raise SystemExit(f"{label}: bayesfoot sample failed (exit {proc.returncode}): {proc.stderr[-2000:]}")
            t = json.loads(stats.read_text())
            alarms = proc.stderr.count(ALARM)
            rows.append(f"| {label} | {t['wall_s']:.1f} | {t['backend_compile_s']:.1f} | {t['programs']} | "
                        f"{t['cache_hits']} | {t['cache_misses']} | {t['trace_s']:.1f} | {t['lower_s']:.1f} |"
                        + (f" ({alarms} slow-compile alarms on stderr)" if alarms else ""))
            notes.append(f"{label}: slowest programs (s, name) {t['slowest']}; missed {t.get('missed', [])[:5]}")
        entries = sum(1 for _ in (Path(tmp) / "cache" / "bayesfoot" / "jax").iterdir())
    rows.append(f"\ncache folder after both runs: {entries} entries; sampler settings: {sample_args}")
    return rows + notes


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=3)
    parser.add_argument("--skip-run", action="store_true", help="only the random-draw table")
    parser.add_argument("--cold-warm", action="store_true",
                        help="only the cold and warm 'bayesfoot sample --posture backward' runs")
    parser.add_argument("--keep", metavar="DIR", help="with --cold-warm: work (and keep the cache) in DIR")
    parser.add_argument("--sample-args", default=DEFAULT_SAMPLE_ARGS,
                        help=f"sampler settings of those runs (default: {DEFAULT_SAMPLE_ARGS})")
    args = parser.parse_args(argv)
    if args.cold_warm:
        print(f"# {platform.processor() or platform.machine()}, jax {jax.__version__}")
        print("\n".join(cold_warm_table(args.sample_args, args.keep)))
        return 0
    from bayesfoot.inference.sampling import configure_host_devices

    configure_host_devices(2)  # as `bayesfoot sample` and the tests: one device per chain
    print(f"# {platform.processor() or platform.machine()}, jax {jax.__version__}, {len(jax.devices())} devices")
    print("\n".join(random_normal_table()))
    if not args.skip_run:
        print()
        print("\n".join(tiny_calibration_table(args.subjects)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
