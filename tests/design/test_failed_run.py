"""``bayesfoot insole design`` / ``identify`` refuse a run that failed its convergence checks, unless
``--accept-failed-run``; then every output says so. SYNTHETIC hand-built run files (design_runs.py) with a
stored verdict."""

import json
import math

import pytest
from design_runs import make_idata, make_identify_case, write_idata

from bayesfoot.cli import main
from bayesfoot.design import load_run_posterior
from bayesfoot.design.output import title_tag
from bayesfoot.inference.sampling import Diagnostics
from bayesfoot.inference.verdict import stamp_diagnostics

FAST = ["--draws", "16", "--eval-draws", "64", "--tradeoff", "0", "--no-figures"]
FAILED = Diagnostics(max_rhat=1.08, min_ess_bulk=35.0, min_ess_tail=math.nan, divergences=26,
                     tree_depth_saturation=0.0, min_ebfmi=0.9, worst="mu[k_a]",
                     failures=("R-hat 1.080 > 1.01 (mu[k_a])", "26 divergent transitions"))
PASSED = FAILED._replace(max_rhat=1.003, divergences=0, min_ess_bulk=800.0, failures=())


def _stamped(idata, diag, path):
    stamp_diagnostics(idata, diag)
    return write_idata(idata, path)


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory):
    return _stamped(make_idata(), FAILED, tmp_path_factory.mktemp("failed") / "run_backward.nc")


def test_design_refuses_a_failed_run_in_one_line(failed_run, tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["insole", "design", str(failed_run), "--out", str(out), *FAST]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert (f"{failed_run} failed its convergence checks: R-hat 1.080 > 1.01 (mu[k_a]); 26 divergent transitions; "
            "use --accept-failed-run") in err
    assert not out.exists()


def test_design_with_the_override_records_the_failure(failed_run, tmp_path, capsys):
    out = tmp_path / "design"
    assert main(["insole", "design", str(failed_run), "--out", str(out), "--accept-failed-run", *FAST]) == 0
    text = capsys.readouterr().out
    assert "FAILED its convergence checks: R-hat 1.080 > 1.01" in text and "--accept-failed-run" in text
    rec = json.loads((out / "design.json").read_text())
    conv = rec["convergence"]
    assert conv["checked"] and conv["ok"] is False and conv["accepted_failed_run"] is True
    assert conv["failures"] == list(FAILED.failures) and conv["diagnostics"]["divergences"] == 26
    assert "FAILED its convergence checks" in rec["note"] and "SYNTHETIC" in rec["note"]
    run = load_run_posterior(failed_run, accept_failed_run=True)
    assert "FAILED its convergence checks" in title_tag(run)  # the figures' titles begin with it


def test_design_of_a_passing_run_says_nothing_more(tmp_path, capsys):
    run = _stamped(make_idata(), PASSED, tmp_path / "ok.nc")
    assert main(["insole", "design", str(run), "--out", str(tmp_path / "d"), *FAST]) == 0
    assert "convergence" not in capsys.readouterr().out
    rec = json.loads((tmp_path / "d" / "design.json").read_text())
    assert rec["convergence"]["ok"] is True and rec["convergence"]["accepted_failed_run"] is False
    assert "FAILED" not in rec["note"] and title_tag(load_run_posterior(run)) == "SYNTHETIC run file; "


def test_identify_refuses_a_failed_barefoot_run(tmp_path, capsys):
    from bayesfoot.data import save_measurements

    idata, ds, _, _ = make_identify_case()
    run = _stamped(idata, FAILED, tmp_path / "bare.nc")
    data = save_measurements(ds, tmp_path / "shod.nc")
    assert main(["insole", "identify", str(data), "--barefoot", str(run), "--out", str(tmp_path / "p.nc")]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "bare.nc failed its convergence checks: R-hat 1.080" in err
    assert "--accept-failed-run" in err and not (tmp_path / "p.nc").exists()
    accepted = load_run_posterior(run, accept_failed_run=True)
    assert accepted.failed_checks and "FAILED" in accepted.convergence_note  # what identify stores and prints
