"""``bayesfoot compare`` shows each run's convergence verdict from its stored diagnostics."""

import json

import arviz as az
import pytest

from bayesfoot.cli import main
from bayesfoot.reports.compare import COMPARE_HTML, failed_runs

pytestmark = [pytest.mark.timeout(900), pytest.mark.filterwarnings("ignore:Estimated shape parameter of Pareto")]


def test_compare_shows_each_runs_verdict(run_file, second_run_file, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", str(run_file), str(second_run_file), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    # the tiny runs (25 draws) fail the ESS check; the verdict is the one stored in each file
    for name, path in (("tiny_run", run_file), ("tiny_run_chain1", second_run_file)):
        stored = json.loads(az.from_netcdf(path).posterior.attrs["diagnostics"])
        assert any("bulk ESS" in f for f in stored["failures"])
        assert f"WARNING {name} FAILED its convergence checks: {'; '.join(stored['failures'])}" in text
    assert "convergence" in text.splitlines()[0] and "FAILED" in text.splitlines()[1]
    html = (out / COMPARE_HTML).read_text()
    assert "its elpd is that of an unconverged posterior" in html and "FAILED its convergence checks" in html


def test_failed_runs_picks_failures_and_unknowns():
    verdicts = {"a": "passed its convergence checks", "b": "FAILED its convergence checks: x",
                "c": "has no convergence diagnostics (not checked)"}
    assert failed_runs(verdicts) == ["b", "c"]
