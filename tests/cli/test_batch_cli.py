"""``bayesfoot batch`` end to end on a subset of the bundled SYNTHETIC cohort (tiny, unconverged fits)."""

import json

import pytest

from bayesfoot.cli import main
from bayesfoot.data import load_default_cohort, save_measurements

distributed = pytest.importorskip("dask.distributed")
pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]  # stall guard, with room for a loaded machine

#: tiny fits of a smaller model than the default (no shear, toes' factor or apparent-mass discrepancy): the
#: command line's part, and the configuration file's
TINY_ARGS = ["--chains", "1", "--warmup", "20", "--draws", "20"]
TINY_CONFIG = """[model]
toe_resonance = false
am_discrepancy = false
[sampler]
predictive_draws = 10
max_tree_depth = 5
init = "prior"
shear = false
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """TINY_ARGS and ``--config`` of a file holding TINY_CONFIG."""
    path = tmp_path_factory.mktemp("cli_batch_config") / "tiny.toml"
    path.write_text(TINY_CONFIG)
    return [*TINY_ARGS, "--config", str(path)]


@pytest.fixture(scope="module")
def cohort_file(tmp_path_factory):
    """Two subjects, neutral and backward, 10-100 Hz every 10 Hz, of the bundled synthetic cohort."""
    ds = load_default_cohort()
    f = ds["frequency"].values
    small = ds.isel(subject=[0, 1]).sel(posture=["neutral", "backward"], frequency=f[(f >= 10) & (f <= 100)][::10])
    return save_measurements(small, tmp_path_factory.mktemp("cli_batch") / "cohort2.nc")


def test_batch_end_to_end_and_resume(cohort_file, tmp_path, capsys, tiny):
    out = tmp_path / "runs"
    args = ["batch", "--data", str(cohort_file), "--posture", "backward", "--band", "10", "100", "--out", str(out),
            "--workers", "1", *tiny]
    assert main(args) == 3  # 20 draws fail the ESS check: exit 3
    captured = capsys.readouterr()
    text = captured.out
    assert "1 of 1 fits failed their convergence checks: cohort2_backward_10-100Hz.nc (exit 3)" in captured.err
    assert "SYNTHETIC DATA" in text and "batch: 1 fits, 0 already done" in text and "Dask: 1 workers" in text
    assert "[batch] 1/1 done: cohort2_backward_10-100Hz.nc ok, R-hat" in text
    header = next(line for line in text.splitlines() if line.startswith("fit "))
    assert header.split() == ["fit", "status", "R-hat", "min", "ESS", "div.", "seconds", "checks"]
    row = next(line for line in text.splitlines() if line.startswith("cohort2_backward_10-100Hz.nc "))
    assert row.split()[1] == "ok" and row.split()[-1] == "FAIL"  # 20 draws fail the ESS check, and say so
    manifest = json.loads((out / "batch.json").read_text())
    assert [(e["fit"], e["status"]) for e in manifest["fits"]] == [("cohort2_backward_10-100Hz.nc", "ok")]
    assert manifest["synthetic"] == 1
    assert (out / "cohort2_backward_10-100Hz.nc").is_file()
    assert main(args) == 3  # resumed, not refitted; the failed checks still count
    captured = capsys.readouterr()
    assert "1 already done" in captured.out and "[batch]" not in captured.out and "not refitted" in captured.out
    assert "failed their convergence checks: cohort2_backward_10-100Hz.nc" in captured.err
    assert main(args[:-len(tiny)] + ["--draws", "30"]) == 1  # another configuration, no --overwrite
    err = capsys.readouterr().err.strip()
    assert "cohort2_backward_10-100Hz.nc: exists from another configuration" in err and "\n" not in err


def test_failed_fit_exits_1_and_names_it(cohort_file, tmp_path, capsys, monkeypatch, tiny):
    """A fit that raises on the worker (in-process worker threads, so the monkeypatch reaches them)."""
    import bayesfoot.orchestration.batch as batch

    def crash(job, cfg, output):
        raise RuntimeError(f"simulated sampler crash in {job.posture}")

    monkeypatch.setattr(batch, "fit_job", crash)
    out = tmp_path / "runs"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc:
        rc = main(["batch", "--data", str(cohort_file), "--posture", "neutral", "backward", "--out", str(out),
                   "--scheduler", lc.scheduler_address, *tiny])
    captured = capsys.readouterr()
    assert rc == 1
    assert "FAILED (RuntimeError: simulated sampler crash in neutral)" in captured.out
    assert "2 of 2 fits failed: cohort2_neutral_10-100Hz.nc, cohort2_backward_10-100Hz.nc" in captured.err
    manifest = json.loads((out / "batch.json").read_text())
    assert manifest["n_failed"] == 2 and all(e["error"].startswith("RuntimeError") for e in manifest["fits"])
    assert sorted(p.name for p in out.iterdir()) == ["batch.json"]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--posture", "forward"], "cohort2.nc: no data for posture 'forward'"),
        (["--band", "10", "100", "--band", "10", "150"], "cohort2.nc: band 10-150 Hz lies outside"),
        (["--posture", "all", "--workers", "0"], "--workers must be at least 1"),
    ],
)
def test_bad_input_one_line_nothing_written(cohort_file, tmp_path, capsys, extra, message):
    out = tmp_path / "runs"
    assert main(["batch", "--data", str(cohort_file), "--out", str(out), *extra]) == 1
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not out.exists()


def test_batch_and_sample_share_the_sampler_options():
    from shared_runs import sample_config

    opts = ["--chains", "2", "--seed", "7", "--exclude-areas", "toes"]
    toml = '[model]\ndiscrepancy = "gain"\nprior_n = 3\nband_hz = [10, 90]'
    sample = sample_config("--posture", "all", *opts, toml=toml)
    batch = sample_config("--posture", "all", *opts, toml=toml, command="batch")
    assert batch == sample and sample.prior_n == 3.0 and sample.band_hz == (10.0, 90.0) and sample.seed == 7
    # the command line over the file
    assert sample_config("--band", "20", "80", "--seed", "1", toml=toml).band_hz == (20.0, 80.0)
