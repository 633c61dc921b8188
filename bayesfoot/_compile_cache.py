"""JAX's persistent compilation cache for command-line runs, and XLA's C++ log kept off their console.

- :func:`enable_compile_cache` (called by the commands that compile: ``sample``, ``batch``, ``sbc``,
  ``insole``; never at import) points JAX at ``$XDG_CACHE_HOME/bayesfoot/jax`` (``~/.cache/bayesfoot/jax``
  without it) and caches every program, however short its compile time: a run's start-up is hundreds of
  programs that each compile in well under JAX's default 1 s threshold. The settings also go into the
  environment, so the processes a command starts (embedded Dask workers) share the cache.
  A ``JAX_COMPILATION_CACHE_DIR`` already set is kept. Off with
  ``BAYESFOOT_NO_COMPILE_CACHE=1``.
- :func:`quiet_xla_log_on_command_line` (called by ``bayesfoot/__init__.py`` before JAX loads, which is when
  XLA reads its log level) sets ``TF_CPP_MIN_LOG_LEVEL=3`` for the ``bayesfoot`` command only, unless already
  set: XLA's C++ ``LOG(ERROR)`` lines, such as the "Very slow compile?" alarm of a long compile, then stay off
  the console. Python errors, XLA's among them, are exceptions and are not affected.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

NO_CACHE_VAR = "BAYESFOOT_NO_COMPILE_CACHE"
CACHE_DIR_VAR = "JAX_COMPILATION_CACHE_DIR"
#: JAX options (and their environment variables) that make it cache every program
CACHE_SETTINGS = {
    "jax_persistent_cache_min_compile_time_secs": ("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", 0.0),
    "jax_persistent_cache_min_entry_size_bytes": ("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", 0),
}
XLA_LOG_VAR = "TF_CPP_MIN_LOG_LEVEL"
#: 3: FATAL only (2 would still print ERROR, the level of XLA's slow-compile alarm)
QUIET_XLA_LOG_LEVEL = "3"


def user_cache_dir(environ: dict | None = None) -> Path:
    """``$XDG_CACHE_HOME/bayesfoot/jax``, or ``~/.cache/bayesfoot/jax`` where XDG_CACHE_HOME is unset or
    not absolute (the XDG base directory rule)."""
    env = os.environ if environ is None else environ
    base = env.get("XDG_CACHE_HOME", "")
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".cache"
    return root / "bayesfoot" / "jax"


def cache_disabled(flag: bool = False, environ: dict | None = None) -> bool:
    """True with ``BAYESFOOT_NO_COMPILE_CACHE`` set to 1/true/yes/on."""
    env = os.environ if environ is None else environ
    return flag or env.get(NO_CACHE_VAR, "").strip().lower() in ("1", "true", "yes", "on")


def enable_compile_cache(disabled: bool = False) -> Path | None:
    """Turn JAX's persistent compilation cache on for this process and its children; returns its folder.

    None when off (``disabled``, :data:`NO_CACHE_VAR`) or when the folder cannot be made (the run then
    compiles everything, as without a cache). Call before the first compilation.
    """
    if cache_disabled(disabled):
        return None
    path = Path(os.environ.get(CACHE_DIR_VAR) or user_cache_dir())
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        print(f"bayesfoot: note: no compilation cache ({path}: {err.strerror})", file=sys.stderr)
        return None
    import jax

    os.environ[CACHE_DIR_VAR] = str(path)
    jax.config.update("jax_compilation_cache_dir", str(path))
    for option, (var, value) in CACHE_SETTINGS.items():
        os.environ.setdefault(var, str(value))
        jax.config.update(option, type(value)(os.environ[var]))
    return path


def is_command_line(argv: list[str] | None = None, orig_argv: list[str] | None = None) -> bool:
    """Whether this process is the ``bayesfoot`` command (its console script, or ``python -m bayesfoot``)."""
    argv = sys.argv if argv is None else argv
    orig = getattr(sys, "orig_argv", []) if orig_argv is None else orig_argv
    script = Path(argv[0]).name if argv and argv[0] else ""
    if script in ("bayesfoot", "bayesfoot.exe"):
        return True
    return any(a == "-m" and b in ("bayesfoot", "bayesfoot.cli") for a, b in zip(orig, orig[1:]))


def quiet_xla_log_on_command_line() -> None:
    """``TF_CPP_MIN_LOG_LEVEL=3`` (unless set) when this is the ``bayesfoot`` command; must run before JAX loads."""
    if is_command_line():
        os.environ.setdefault(XLA_LOG_VAR, QUIET_XLA_LOG_LEVEL)
