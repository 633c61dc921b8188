"""Ctrl-C during ``bayesfoot sample``: one line, exit 130, no run file."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time

import pytest

from bayesfoot.cli import EXIT_INTERRUPTED

pytestmark = pytest.mark.timeout(300)


def _default_sigint() -> None:
    """In the child before it starts: SIGINT's default action, which a shell's background job (``nohup … &``)
    would otherwise pass on as ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for(proc: subprocess.Popen, text: str, timeout_s: float) -> tuple[str, str]:
    """Read ``proc``'s stdout and stderr until stdout holds ``text``; returns (stdout, stderr) so far."""
    seen = {proc.stdout.fileno(): "", proc.stderr.fileno(): ""}
    end = time.monotonic() + timeout_s
    while text not in seen[proc.stdout.fileno()]:
        left = end - time.monotonic()
        assert left > 0 and proc.poll() is None, f"no {text!r} from the command; it printed:\n{seen}"
        for fd in select.select(list(seen), [], [], left)[0]:
            seen[fd] += os.read(fd, 65536).decode()
    return seen[proc.stdout.fileno()], seen[proc.stderr.fileno()]


def test_sigint_during_sample_exits_130_with_one_line_and_no_file(tmp_path):
    """SIGINT as the least-squares start begins (later stages take minutes on a loaded machine)."""
    from bayesfoot.data import load_default_cohort, save_measurements

    small = load_default_cohort().isel(subject=[0, 1]).sel(posture=["backward"])  # SYNTHETIC
    data = save_measurements(small, tmp_path / "synthetic_small.nc")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    cmd = [sys.executable, "-u", "-m", "bayesfoot", "sample", "--data", str(data), "--out", str(out_dir / "run.nc"),
           "--chains", "1", "--warmup", "20", "--draws", "20", "--no-progress"]
    # no persistent compilation cache: XLA logs a line to stderr for every program it loads from one
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["BAYESFOOT_NO_COMPILE_CACHE"] = "1"
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, preexec_fn=_default_sigint)
    try:
        _, err = _wait_for(proc, "least-squares start", timeout_s=120)
        proc.send_signal(signal.SIGINT)
        err += proc.communicate(timeout=120)[1].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_INTERRUPTED
    assert err.strip() == "bayesfoot: interrupted"
    assert list(out_dir.iterdir()) == []


#: a command whose clean stop hangs (as the interpreter's exit waits for a running XLA computation); the
#: KeyboardInterrupt handling is main()'s
_HANGING_STOP = """
import time
from pathlib import Path
from bayesfoot.cli import EXIT_INTERRUPTED, FORCED_EXIT_CLEANUPS, _report_interrupt, watch_interrupts
part = Path(r"{part}")
part.write_text("half a run file")
FORCED_EXIT_CLEANUPS.append(part.unlink)
watch_interrupts(1.0)
try:
    print("working", flush=True)
    time.sleep(60)
except KeyboardInterrupt:
    _report_interrupt()
    time.sleep(60)  # the stop hangs: the watchdog must end the process
print("not reached", flush=True)
"""


def test_a_hanging_stop_is_ended_within_the_grace(tmp_path):
    part = tmp_path / ".run.nc.partial.tmp"
    proc = subprocess.Popen([sys.executable, "-u", "-c", _HANGING_STOP.format(part=part)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_default_sigint)
    try:
        _, err = _wait_for(proc, "working", timeout_s=60)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, rest = proc.communicate(timeout=30)
        seconds = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_INTERRUPTED and 1.0 <= seconds < 20
    assert (err + rest.decode()).strip() == "bayesfoot: interrupted" and b"not reached" not in out
    assert not part.exists()  # the cleanup ran
