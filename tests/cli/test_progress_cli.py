"""``bayesfoot sample`` as the user sees it: a bar per chain on a terminal, ``stage:`` lines elsewhere."""

from __future__ import annotations

import os
import re
import select
import subprocess
import sys
import time

import pytest
from shared_runs import cli_output, make_dataset

pytestmark = [pytest.mark.integration, pytest.mark.timeout(400)]

#: the tiny run in the terminal: 2 chains x (20 + 20), no least-squares start (the stages after it are the same)
PTY_ARGS = ["--posture", "backward", "--chains", "2", "--warmup", "20", "--draws", "20"]
PTY_CONFIG = '[sampler]\nmax_tree_depth = 4\npredictive_draws = 4\ninit = "prior"\n'


def run_in_terminal(cmd: list[str], timeout_s: float) -> tuple[int, str]:
    """(exit code, everything written to the terminal) of ``cmd`` run with a pseudo-terminal as its standard
    input, output and error. The terminal reports a size of 0 x 0, as an unsized pseudo-terminal does."""
    master, slave = os.openpty()
    proc = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    chunks, end = [], time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:
            ready, _, _ = select.select([master], [], [], 1.0)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:  # the command has closed the terminal
                    break
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
        rc = proc.wait(timeout=max(1.0, end - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    return rc, b"".join(chunks).decode("utf-8", "replace")


def bar_counts(text: str, chain: int, phase: str, total: int) -> set[int]:
    """The iteration counts chain ``chain``'s bar showed in ``phase``."""
    return {int(n) for n in re.findall(rf"chain {chain} {phase} +\d+%\|[^|\r\n]*\| (\d+)/{total}", text)}


def test_terminal_shows_a_bar_per_chain_that_advances_in_both_phases(tmp_path):
    from bayesfoot.data import save_measurements

    data = save_measurements(make_dataset()[0], tmp_path / "synthetic.nc")  # SYNTHETIC
    out = tmp_path / "run.nc"
    (tmp_path / "tiny.toml").write_text(PTY_CONFIG)
    rc, text = run_in_terminal([sys.executable, "-m", "bayesfoot", "sample", "--data", str(data), *PTY_ARGS,
                                "--config", str(tmp_path / "tiny.toml"), "--out", str(out)], timeout_s=360)
    assert rc in (0, 3), text[-3000:]  # 3: a run this short fails its convergence checks
    assert out.exists()
    for chain in (1, 2):
        warm, draws = bar_counts(text, chain, "warm-up", 40), bar_counts(text, chain, "sampling", 40)
        assert len(warm) >= 4 and max(warm) < 20, (chain, warm, text[-3000:])
        assert len(draws) >= 4 and min(draws) >= 20 and 40 in draws, (chain, draws)
    assert re.search(r"step [0-9.e-]+, \d+ divergent", text)
    stages = re.findall(r"^stage: (\w[\w-]*)", text, re.M)
    assert stages[:2] == ["choosing", "compiling"] and stages[-2:] == ["predictive", "writing"], stages
    assert "stage: warm-up" not in text  # in a terminal the bars say the phase


def test_output_to_a_pipe_has_stage_lines_and_no_carriage_returns(cli_run_file):
    """The shared command-line run (tests/shared_runs.py), whose
    output went to a file: each stage said on its own line, the chains' progress at every tenth of each phase."""
    rc, text = cli_output(cli_run_file)
    assert "\r" not in text
    stages = re.findall(r"^stage: (\w[\w-]*)", text, re.M)
    assert stages[:2] == ["choosing", "least-squares"] and stages[-2:] == ["predictive", "writing"], stages
    assert "compiling" in stages
    warm = re.findall(r"^stage: warm-up (\d+)/15 \(chains 1-2\), step size \S+, \d+ divergent", text, re.M)
    draws = re.findall(r"^stage: sampling (\d+)/10 \(chains 1-2\), step size \S+, \d+ divergent", text, re.M)
    assert len(set(warm)) >= 5 and "15" in warm, warm
    assert len(set(draws)) >= 5 and "10" in draws, draws
    assert 0 < len(warm) + len(draws) <= 22  # a few lines per phase, not one per iteration
