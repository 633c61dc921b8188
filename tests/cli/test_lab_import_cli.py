"""`bayesfoot data import FILE ... --map MAP.toml` on SYNTHETIC TDMS and UFF58 files."""

import sys
from pathlib import Path

import numpy as np
import pytest

from bayesfoot.cli import main
from bayesfoot.data import load_measurements, save_measurements, transmissibility

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
from data_factories import GRID, known_frf, make_dataset  # noqa: E402
from lab_factories import sdof, tdms_map, uff_map, uff_sets, write_tdms, write_uff  # noqa: E402


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_tdms_import_prints_the_mapping_and_writes_the_file(capsys, tmp_path):
    a = write_tdms(tmp_path / "syn_P01_neutral.tdms")
    b = write_tdms(tmp_path / "syn_P02_neutral.tdms")
    cmap = tdms_map(tmp_path, {a.name: ("P01", "neutral"), b.name: ("P02", "neutral")})
    out_nc = tmp_path / "lab.nc"
    rc, out, err = run(capsys, "data", "import", a, b, "--map", cmap, "--out", out_nc)
    assert rc == 0, err
    lines = out.splitlines()
    assert [x.split(":")[0] for x in lines[:4]] == ["P01 neutral M4", "P01 neutral H1", "P02 neutral M4",
                                                    "P02 neutral H1"]
    assert lines[-1].startswith(f"wrote {out_nc}: SYNTHETIC") and "TDMS, 2 subjects" in lines[-1]
    ds = load_measurements(out_nc)
    h = transmissibility(ds).sel(location="H1").values
    assert np.abs(h / known_frf(GRID) - 1).max() < 0.02
    rc, out, _ = run(capsys, "data", "info", out_nc)
    assert rc == 0 and "SYNTHETIC" in out


def test_uff_import(capsys, tmp_path):
    u = write_uff(tmp_path / "syn_P01_forward.uff", uff_sets())
    out_nc = tmp_path / "lab.nc"
    rc, out, err = run(capsys, "data", "import", u, "-m", uff_map(tmp_path, {u.name: ("P01", "forward")}),
                       "-o", out_nc)
    assert rc == 0, err
    assert "P01 forward apparent mass:" in out and "UFF58, 1 subjects" in out and "apparent mass" in out
    ds = load_measurements(out_nc)
    f = ds.frequency.values
    assert np.abs(transmissibility(ds).sel(location="H1").values[0, 0] / sdof(f) - 1).max() < 0.02


def test_refusal_is_one_line_and_writes_nothing(capsys, tmp_path):
    a = write_tdms(tmp_path / "syn.tdms", extra=("Trigger",))
    cmap = tdms_map(tmp_path, {a.name: ("P01", "neutral")})
    out_nc = tmp_path / "lab.nc"
    rc, out, err = run(capsys, "data", "import", a, "--map", cmap, "--out", out_nc)
    assert rc == 1 and out == "" and err.count("\n") == 1
    assert err.startswith(f"bayesfoot: error: {a}: channel 'Sweep/Trigger': not in the channel map")
    assert not out_nc.exists() and list(tmp_path.glob(".lab.nc*")) == []
    existing = save_measurements(make_dataset(), out_nc)
    before = existing.read_bytes()
    rc, _, _ = run(capsys, "data", "import", a, "--map", cmap, "--out", out_nc)
    assert rc == 1 and out_nc.read_bytes() == before


@pytest.mark.parametrize(("argv", "fault"), [
    (("FILE",), "needs --map"),
    (("FILE", "--map", "m.toml", "-t", "t.csv"), "no CSV tables"),
    (("-t", "t.csv"), "give FILE ... --map"),
    (("--map", "m.toml", "-t", "t.csv", "-s", "s.csv"), "give FILE ... --map"),
])
def test_import_arguments_are_checked(capsys, tmp_path, argv, fault):
    a = write_tdms(tmp_path / "a.tdms")
    argv = [str(a) if x == "FILE" else x for x in argv]
    rc, _, err = run(capsys, "data", "import", *argv, "-o", tmp_path / "lab.nc")
    assert rc == 1 and fault in err and err.count("\n") == 1
