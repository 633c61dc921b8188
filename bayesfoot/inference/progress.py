"""What a run is doing, said as it goes: a line per stage, and the NUTS chains' progress.

The sampler (:mod:`bayesfoot.inference.chunked`) runs each chain in chunks of :func:`report_interval`
iterations, driven from the host, and after each chunk reports every divergent transition in it and then
the chain's iterations done: (chain, iterations done, step size, divergent?). Nothing is called back from
inside a compiled program (a program with a host callback never enters JAX's persistent compilation cache).
Every chain reports its own number, whether the chains run in parallel or in turn on one device.

NumPyro's own bars for parallel chains (``numpyro.util.progress_bar_factory``) are tqdm bars that are blank
lines where the terminal reports a size of 0 x 0 (:func:`terminal_size`), show no phase, step size or
divergences, write carriage-return bars into files, and are switched off wherever ``CI`` is set.

:class:`ChainMonitor` shows the reports either as one tqdm bar per chain (``"bars"``, for a terminal:
iterations done/total, phase, step size, divergences, time left) or as plain ``stage:`` lines at every
tenth of each phase (``"lines"``, for files and pipes: no carriage returns).
"""

from __future__ import annotations

import shutil
import sys
import threading
import time
import warnings
from collections.abc import Callable
from typing import Literal, TextIO

#: name of the chain axis of parallel chains (``jax.pmap(..., axis_name=CHAIN_AXIS)``)
CHAIN_AXIS = "chain"
#: chunks, so reports, per chain and run, about (besides divergences and the phase ends): every 2 % of its iterations
REPORTS_PER_RUN = 50
#: the terminal size bars use where the terminal reports none (0 columns, 0 rows)
FALLBACK_COLUMNS, FALLBACK_ROWS = 100, 24

#: a chain's bar: phase, share and count of its iterations, time taken and left, step size and divergences
BAR = "{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]"

Mode = Literal["bars", "lines", "off"]
#: ``report(chain, iterations done, step size, divergent)``
Report = Callable[[int, int, float, bool], None]


def say(message: str) -> None:
    """Print one line to standard output now (flushed: a file or pipe gets it as it happens)."""
    print(message, flush=True)


def stage(log: Callable[[str], None], what: str) -> None:
    """Say the stage the run enters: ``stage: <what>``."""
    log(f"stage: {what}")


def progress_mode(progress: bool, stream: TextIO | None = None) -> Mode:
    """``"off"`` without progress, else ``"bars"`` where ``stream`` (default standard error) is a terminal,
    else ``"lines"``."""
    if not progress:
        return "off"
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return "bars" if isatty is not None and isatty() else "lines"


def report_interval(total: int) -> int:
    """Iterations between two reports of a chain of ``total`` iterations (:data:`REPORTS_PER_RUN` per run)."""
    return max(1, -(-total // REPORTS_PER_RUN))


def format_seconds(seconds: float) -> str:
    """``1h02m``, ``3m05s`` or ``12s``."""
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


def terminal_size() -> tuple[int, int]:
    """(columns, rows) of the terminal; where it reports 0 (a pseudo-terminal given no size), 100 x 24.

    tqdm takes a reported size as is: 0 columns draw an empty bar, and a bar at a position at or below the
    reported rows is hidden, so every bar of a terminal reporting 0 x 0 is a blank line.
    """
    size = shutil.get_terminal_size((FALLBACK_COLUMNS, FALLBACK_ROWS))
    return size.columns or FALLBACK_COLUMNS, size.lines or FALLBACK_ROWS


class _Chain:
    """One chain's last report."""

    def __init__(self) -> None:
        self.done = 0
        self.step_size = float("nan")
        self.divergent = {"warm-up": 0, "sampling": 0}
        self.bar = None
        self.t0: float | None = None  # when it first reported


class ChainMonitor:
    """Shows the chains' reports (:data:`Report`): tqdm bars on ``stream`` or ``stage:`` lines through ``log``.

    Thread-safe: reports may arrive from any thread.
    """

    def __init__(self, chains: int, warmup: int, draws: int, mode: Mode, log: Callable[[str], None] = say,
                 stream: TextIO | None = None) -> None:
        self.chains, self.warmup, self.draws, self.mode = chains, warmup, draws, mode
        self.total = warmup + draws
        self.log = log
        self.stream = sys.stderr if stream is None else stream
        self._state = [_Chain() for _ in range(chains)]
        self._lock = threading.Lock()
        self._said: set[tuple] = set()
        self._failed = False

    def extend(self, draws: int) -> None:
        """The chains go on to ``draws`` draws each (sampling.more_draws)."""
        with self._lock:
            self.draws, self.total = draws, self.warmup + draws
            for st in self._state:
                if st.bar is not None:
                    st.bar.total = self.total
            self._said = {k for k in self._said if k[0] != "sampling"}

    def phase(self, done: int) -> str:
        """``"warm-up"`` or ``"sampling"`` after ``done`` iterations."""
        return "warm-up" if done < self.warmup else "sampling"

    def __call__(self, chain: int, i: int, step_size: float, diverging: bool) -> None:
        """Take one report; a failure to show it is warned about once and never stops the sampler."""
        if self.mode == "off" or self._failed:
            return
        try:
            with self._lock:
                self._take(chain, i, step_size, diverging)
        except Exception as err:  # noqa: BLE001 - the display must not end a long run
            self._failed = True
            warnings.warn(f"progress display stopped: {type(err).__name__}: {err}", stacklevel=2)

    def _take(self, chain: int, i: int, step_size: float, diverging: bool) -> None:
        chain = min(chain, self.chains - 1)
        st = self._state[chain]
        if st.t0 is None:
            st.t0 = time.perf_counter()
        if diverging:
            st.divergent[self.phase(i - 1)] += 1
        st.done, st.step_size = i, step_size
        if self.mode == "bars":
            self._draw_bar(chain, st)
        else:
            self._say_line()

    def _draw_bar(self, chain: int, st: _Chain) -> None:
        from tqdm import tqdm

        phase = self.phase(st.done)
        if st.bar is None:
            columns, rows = terminal_size()
            st.bar = tqdm(total=self.total, position=chain, file=self.stream, mininterval=0.0, leave=True,
                          ncols=columns, nrows=max(rows, self.chains + 1), dynamic_ncols=False, bar_format=BAR,
                          desc=f"chain {chain + 1} {phase}")
        st.bar.set_description_str(f"chain {chain + 1} {phase}", refresh=False)
        st.bar.set_postfix_str(f"step {st.step_size:.3g}, {st.divergent[phase]} divergent", refresh=False)
        if st.done > st.bar.n:
            st.bar.update(st.done - st.bar.n)
        else:
            st.bar.refresh()

    def _say_line(self) -> None:
        started = [s for s in self._state if s.done > 0]
        label = f"chains 1-{self.chains}" if self.chains > 1 else "chain 1"
        if len(started) < self.chains:
            started = started + [_Chain()]  # a chain yet to report has done nothing
        done = min(s.done for s in started)
        phase = self.phase(done)
        n, size = (done, self.warmup) if phase == "warm-up" else (done - self.warmup, self.draws)
        tenth = 10 * n // max(size, 1)
        key = (phase, tenth)
        if key in self._said:
            return
        if phase == "sampling" and self.warmup and ("warm-up", 10) not in self._said:
            self._said.add(("warm-up", 10))
            self._line("warm-up", self.warmup, self.warmup, label, started, done)
        self._said.add(key)
        self._line(phase, n, size, label, started, done)

    def _line(self, phase: str, n: int, size: int, label: str, started: list[_Chain], done: int) -> None:
        steps = [s.step_size for s in started if s.done > 0]
        step = (f"step size {min(steps):.3g}" if min(steps) == max(steps)
                else f"step size {min(steps):.3g}-{max(steps):.3g}") if steps else "step size -"
        div = sum(s.divergent[phase] for s in self._state)
        elapsed = time.perf_counter() - min((s.t0 for s in started if s.t0 is not None), default=time.perf_counter())
        left = (f", about {format_seconds(elapsed * (self.total - done) / done)} left" if 0 < done < self.total
                else "")
        self.log(f"stage: {phase} {n}/{size} ({label}), {step}, {div} divergent{left}")

    def close(self) -> None:
        """Finish the bars (they stay on the screen)."""
        with self._lock:
            for st in self._state:
                if st.bar is not None:
                    st.bar.close()
                    st.bar = None
