"""``bayesfoot insole design`` / ``identify`` end to end on SYNTHETIC hand-built run files."""

import json

import pytest

from bayesfoot.cli import main

FAST = ["--draws", "16", "--eval-draws", "64"]


def test_design_cli_writes_outputs_and_prints_reduction(run_file, tmp_path, capsys):
    out = tmp_path / "design"
    rc = main(["insole", "design", str(run_file), "--target", "toes", "--band", "30", "40",
               "--frequency-weighting", "Wh", "--tradeoff", "1", "--out", str(out), *FAST])
    text = capsys.readouterr().out
    assert rc == 0
    assert "SYNTHETIC" in text and "P(helps)" in text and "toes" in text
    assert sorted(p.name for p in out.iterdir()) == ["bands.png", "design.json", "reduction.csv", "tradeoff.csv",
                                                     "tradeoff.png"]  # no temporary files left
    rec = json.loads((out / "design.json").read_text())
    assert rec["weighting"] == "Wh" and rec["constraints"]["max_compression_mm"] == 3.0


@pytest.mark.parametrize("args, message", [
    (["--band", "5", "40"], "outside the model's calibrated range 10-100 Hz"),
    (["--thickness", "0", "10"], "thickness must be positive"),
    (["--modulus", "-1", "2"], "--modulus must be positive and finite [MPa], got -1 2"),
    (["--modulus", "5", "2"], "--modulus must satisfy MIN <= MAX [MPa], got 5 > 2"),
    (["--model", "fas7"], "expected 'fas7'"),
])
def test_design_cli_bad_inputs_one_line(run_file, tmp_path, capsys, args, message):
    out = tmp_path / "never"
    assert main(["insole", "design", str(run_file), "--out", str(out), *FAST, *args]) == 1
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not out.exists()  # nothing partial written


def test_design_cli_run_from_another_model_and_all_postures(run_factory, tmp_path, capsys):
    assert main(["insole", "design", str(run_factory(attr_model="fas7")), *FAST]) == 1
    assert "from another model" in capsys.readouterr().err
    assert main(["insole", "design", str(run_factory(all_postures=True)), *FAST]) == 1
    assert "choose one with --posture" in capsys.readouterr().err


def test_identify_cli_rejects_mismatched_subjects(tmp_path, capsys):
    from design_runs import make_identify_case, write_idata

    from bayesfoot.data import save_measurements

    idata, ds, _, _ = make_identify_case()
    run = write_idata(idata, tmp_path / "bare.nc")
    data = tmp_path / "shod.nc"
    save_measurements(ds.assign_coords(subject=["X1", "X2", "X3"]), data)
    rc = main(["insole", "identify", str(data), "--barefoot", str(run), "--foot", "subject",
               "--out", str(tmp_path / "post.nc")])
    assert rc == 1
    assert "not in the barefoot run file" in capsys.readouterr().err
    assert not (tmp_path / "post.nc").exists()
