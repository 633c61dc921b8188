"""The command line's persistent compilation cache (bayesfoot._compile_cache) and its quiet XLA log."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from bayesfoot import _compile_cache as cc


def test_user_cache_dir_follows_xdg(tmp_path):
    assert cc.user_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "bayesfoot" / "jax"
    home = Path.home() / ".cache" / "bayesfoot" / "jax"
    assert cc.user_cache_dir({}) == home
    assert cc.user_cache_dir({"XDG_CACHE_HOME": "relative/dir"}) == home  # XDG: a relative path is ignored


@pytest.mark.parametrize("flag, value, off", [(False, None, False), (True, None, True), (False, "1", True),
                                              (False, "yes", True), (False, "0", False), (False, "", False)])
def test_cache_opt_out(flag, value, off):
    env = {} if value is None else {cc.NO_CACHE_VAR: value}
    assert cc.cache_disabled(flag, env) is off


@pytest.fixture
def restore_jax_cache_config():
    """The test process's own cache settings (tests/conftest.py), put back after the test."""
    names = ["jax_compilation_cache_dir", *cc.CACHE_SETTINGS]
    saved = {n: getattr(jax.config, n) for n in names}
    yield
    for n, v in saved.items():
        jax.config.update(n, v)


def test_enable_uses_the_user_cache_and_exports_it(tmp_path, monkeypatch, restore_jax_cache_config):
    monkeypatch.delenv(cc.CACHE_DIR_VAR, raising=False)
    monkeypatch.delenv(cc.NO_CACHE_VAR, raising=False)
    for var, _ in cc.CACHE_SETTINGS.values():
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    path = cc.enable_compile_cache()
    assert path == tmp_path / "bayesfoot" / "jax" and path.is_dir()
    assert os.environ[cc.CACHE_DIR_VAR] == str(path) and jax.config.jax_compilation_cache_dir == str(path)
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 0.0  # short CPU programs are cached too
    assert os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] == "0.0"  # for the processes it starts


def test_enable_keeps_an_explicit_cache_dir_and_can_be_switched_off(tmp_path, monkeypatch, restore_jax_cache_config):
    monkeypatch.setenv(cc.CACHE_DIR_VAR, str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cc.enable_compile_cache() == tmp_path / "mine"
    before = jax.config.jax_compilation_cache_dir
    monkeypatch.setenv(cc.NO_CACHE_VAR, "1")
    assert cc.enable_compile_cache() is None and cc.enable_compile_cache(disabled=True) is None
    assert jax.config.jax_compilation_cache_dir == before and not (tmp_path / "xdg").exists()


def test_is_command_line():
    assert cc.is_command_line(["/usr/bin/bayesfoot", "sample"], ["python", "/usr/bin/bayesfoot", "sample"])
    assert cc.is_command_line(["-m"], ["python", "-m", "bayesfoot", "sample"])
    assert not cc.is_command_line(["-c"], ["python", "-c", "import bayesfoot"])
    assert not cc.is_command_line(["/x/pytest"], ["python", "-m", "pytest"])


def _model_response(command: list[str], **env) -> subprocess.CompletedProcess:
    """``bayesfoot model response`` (it compiles) with XLA told to dump to a folder it cannot make: XLA then
    logs C++ errors (``dump.cc``) at every compilation, as its slow-compile alarm does after a long one."""
    base = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "TF_CPP"))}  # no cache: XLA compiles
    base["XLA_FLAGS"] = "--xla_dump_to=/proc/no-such-dir/dump"
    return subprocess.run([*command, "model", "response", "--step", "50"], env=base | env, capture_output=True,
                          text=True, timeout=120)


SCRIPT = Path(sys.executable).with_name("bayesfoot")


@pytest.mark.integration
@pytest.mark.skipif(not SCRIPT.is_file(), reason="no bayesfoot console script beside this Python")
def test_command_line_keeps_xla_errors_off_the_console():
    for command in ([str(SCRIPT)], [sys.executable, "-m", "bayesfoot"]):
        quiet = _model_response(command)
        assert quiet.returncode == 0 and "dump.cc" not in quiet.stderr and "Could not create" not in quiet.stderr
    loud = _model_response([str(SCRIPT)], TF_CPP_MIN_LOG_LEVEL="0")  # a level the user sets is kept
    assert loud.returncode == 0 and "Could not create directory" in loud.stderr
    bad = subprocess.run([str(SCRIPT), "model", "response", "--fmin", "200", "--fmax", "10"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 1 and "bayesfoot: error: need 0 < --fmin < --fmax" in bad.stderr  # Python errors shown
