"""`bayesfoot data simulate | info | import` and `bayesfoot frf` from the command line."""

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bayesfoot.cli import main
from bayesfoot.data import load_measurements, save_measurements, transmissibility
from bayesfoot.data.default_cohort import default_cohort_path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
from data_factories import (  # noqa: E402
    GRID,
    known_frf,
    make_dataset,
    write_csv,
    write_tables,
)


def run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_info_on_default_cohort_says_synthetic(capsys):
    rc, out, _ = run(capsys, "data", "info", str(default_cohort_path()))
    assert rc == 0
    assert out.splitlines()[0].startswith("*** SYNTHETIC DATA")
    assert "synthetic:   YES - SYNTHETIC" in out
    assert "subjects:    21" in out and "F=6, M=15" in out
    assert "10-160 Hz, 151 points, step 1 Hz" in out and "0.5-20 Hz, 79 points" in out
    assert "ankle     M4, L4" in out and "(no area) T1P2" in out


def test_info_on_bad_file_is_one_line_error(capsys, tmp_path):
    bad = tmp_path / "bad.nc"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n truncated")
    rc, out, err = run(capsys, "data", "info", str(bad))
    assert rc == 1 and out == ""
    assert err.count("\n") == 1 and err.startswith(f"bayesfoot: error: {bad}: cannot be read")


def test_simulate_writes_valid_file_and_truth(capsys, tmp_path):
    out_nc, truth = tmp_path / "c.nc", tmp_path / "t.json"
    rc, out, _ = run(capsys, "data", "simulate", "--seed", "5", "--subjects", "2",
                     "--out", str(out_nc), "--truth", str(truth))
    assert rc == 0 and "SYNTHETIC" in out
    ds = load_measurements(out_nc)
    assert ds.attrs["seed"] == 5 and ds.sizes["subject"] == 2 and ds.sizes["location"] == 24
    assert truth.is_file()


def test_simulate_rejects_bad_subject_count(capsys):
    with pytest.raises(SystemExit):
        main(["data", "simulate", "--subjects", "0"])


def test_import_then_info(capsys, tmp_path):
    ds = make_dataset(n_subjects=2, postures=("neutral",), markers=("H1", "M4"))
    p = write_tables(ds, tmp_path)
    out_nc = tmp_path / "lab.nc"
    rc, out, _ = run(capsys, "data", "import", "-t", str(p["t"]), "-s", str(p["s"]),
                     "-a", str(p["a"]), "-o", str(out_nc), "--title", "Lab X 2024")
    assert rc == 0 and "2 subjects" in out
    rc, out, _ = run(capsys, "data", "info", str(out_nc))
    assert rc == 0 and "no (measured data)" in out and "SYNTHETIC" not in out
    assert "Lab X 2024" in out


def test_import_error_exits_1_and_writes_nothing(capsys, tmp_path):
    ds = make_dataset(n_subjects=2, markers=("H1",), am=False)
    p = write_tables(ds, tmp_path, am=False)
    df = pd.read_csv(p["s"], dtype=str, keep_default_na=False)
    df.loc[0, "body_mass_kg"] = "0"
    df.to_csv(p["s"], index=False)
    out_nc = tmp_path / "lab.nc"
    rc, _, err = run(capsys, "data", "import", "-t", str(p["t"]), "-s", str(p["s"]),
                     "-o", str(out_nc))
    assert rc == 1 and "body_mass_kg" in err and "subjects.csv" in err
    assert not out_nc.exists()


def test_import_does_not_replace_existing_file_on_error(capsys, tmp_path):
    out_nc = save_measurements(make_dataset(), tmp_path / "lab.nc")
    before = out_nc.read_bytes()
    rc, _, err = run(capsys, "data", "import", "-t", str(tmp_path / "none.csv"), "-s",
                     str(tmp_path / "none.csv"), "-o", str(out_nc))
    assert rc == 1 and "file not found" in err
    assert out_nc.read_bytes() == before


def test_frf_single_file(capsys, tmp_path):
    rec = write_csv(tmp_path / "rec.csv", plate="plate_acceleration")
    out_nc = tmp_path / "frf.nc"
    rc, out, _ = run(capsys, "frf", str(rec), "--subject", "S1", "--posture", "neutral",
                     "--body-mass", "72", "--fmin", "12", "--fmax", "150", "--out", str(out_nc))
    assert rc == 0 and "hann window" in out and "75 % overlap" in out
    ds = load_measurements(out_nc)
    t = transmissibility(ds).sel(subject="S1", posture="neutral", location="H1")
    np.testing.assert_allclose(t, known_frf(GRID), rtol=0.02, atol=0.01)
    assert float(ds["body_mass_kg"][0]) == 72.0


def test_frf_manifest(capsys, tmp_path):
    write_csv(tmp_path / "a.csv")
    write_csv(tmp_path / "b.csv", fn=60.0)
    pd.DataFrame({"file": ["a.csv", "b.csv"], "subject": ["S1", "S1"],
                  "posture": ["neutral", "backward"]}).to_csv(tmp_path / "m.csv", index=False)
    pd.DataFrame({"subject": ["S1"], "body_mass_kg": [80.0]}).to_csv(tmp_path / "s.csv",
                                                                      index=False)
    out_nc = tmp_path / "frf.nc"
    rc, _, err = run(capsys, "frf", "--manifest", str(tmp_path / "m.csv"), "--subjects",
                     str(tmp_path / "s.csv"), "--fmin", "12", "--out", str(out_nc))
    assert rc == 0, err
    assert list(load_measurements(out_nc)["posture"].values) == ["neutral", "backward"]


def test_frf_errors(capsys, tmp_path):
    rec = write_csv(tmp_path / "rec.csv", extra={"X7": np.zeros(10240)})
    rc, _, err = run(capsys, "frf", str(rec), "--subject", "S1", "--posture", "neutral",
                     "--body-mass", "70", "--out", str(tmp_path / "o.nc"))
    assert rc == 1 and "'X7': unknown marker" in err
    rc, _, err = run(capsys, "frf", str(rec), "--out", str(tmp_path / "o.nc"))
    assert rc == 1 and "--subject" in err
    assert not (tmp_path / "o.nc").exists()
