"""bayesfoot._files.atomic_write: the file appears whole or not at all."""

from __future__ import annotations

import pytest

from bayesfoot._files import atomic_write
from bayesfoot.errors import BayesfootError


def test_write_renames_into_place(tmp_path):
    target = tmp_path / "run.nc"
    target.write_bytes(b"old")
    assert atomic_write(target, lambda tmp: tmp.write_bytes(b"new")) == target
    assert target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]


def test_interrupted_write_leaves_no_file(tmp_path):
    def write(tmp):
        tmp.write_bytes(b"half a run file")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(tmp_path / "run.nc", write)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "run.nc"
    target.write_bytes(b"old")

    def write(tmp):
        tmp.write_bytes(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(target, write)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]


def test_missing_directory_is_one_clear_error(tmp_path):
    with pytest.raises(BayesfootError, match="directory .*nowhere does not exist"):
        atomic_write(tmp_path / "nowhere" / "run.nc", lambda tmp: tmp.write_bytes(b"x"))
