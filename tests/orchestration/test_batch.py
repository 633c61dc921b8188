"""Batches of fits on a Dask LocalCluster: outputs, manifest, equality with a direct fit, resume, failures,
validation (tiny, unconverged fits of SYNTHETIC data: they check the plumbing, not the posterior)."""

import json
import shutil

import numpy as np
import pytest
from shared_runs import sample_config

from bayesfoot.data import save_measurements
from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig, calibrate
from bayesfoot.inference.run_file import read_run
from bayesfoot.orchestration.batch import (
    MANIFEST_NAME,
    FitJob,
    plan_batch,
    run_batch,
    run_fit_task,
)

distributed = pytest.importorskip("dask.distributed")
pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]  # stall guard, with room for a loaded machine

#: the plumbing needs a fit, not the default model: without the shear, the toes' factor and the apparent-mass
#: discrepancy each worker compiles a smaller program
BASE = RunConfig(chains=1, warmup=20, draws=20, predictive_draws=10, max_tree_depth=5, init="prior", seed=3,
                 shear=False, toe_resonance=False, am_discrepancy=False)
BAND = [(10.0, 100.0)]


def _write(factory, path, seed):
    ds, _ = factory(n_subjects=2, postures=["neutral", "backward"], seed=seed)
    save_measurements(ds.isel(frequency=slice(None, None, 2)), path)  # 10, 20, ..., 120 Hz
    return path


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory, dataset_factory):
    d = tmp_path_factory.mktemp("batch_data")
    _write(dataset_factory, d / "two.nc", 0)
    _write(dataset_factory, d / "other.nc", 1)
    return d


@pytest.fixture(scope="module")
def finished(tmp_path_factory, data_dir, dataset_factory):
    """4 fits on 2 worker processes; other.nc is rewritten after planning, so its 2 fits fail on the worker."""
    from bayesfoot.orchestration.cluster import local_cluster

    work = tmp_path_factory.mktemp("batch_run")
    other = shutil.copy(data_dir / "other.nc", work / "other.nc")
    plan = plan_batch([data_dir / "two.nc", other], ["neutral", "backward"], BAND, BASE, work / "out")
    _write(dataset_factory, work / "other.nc", 2)  # validated, then changed: a failure only the worker sees
    messages = []

    def direct_fit(job: FitJob):  # defined here so Dask pickles it by value
        from bayesfoot.data import load_measurements

        idata = calibrate(load_measurements(job.data), job.run_config(plan.base), progress=False, log=lambda s: None)
        return idata.posterior["mu"].values, idata.posterior["theta"].values

    cluster = local_cluster(2)
    with distributed.Client(cluster) as client:
        entries = run_batch(plan, client=client, log=messages.append)
        direct = client.submit(direct_fit, plan.jobs[0], pure=False).result()  # on a worker, as the fits ran
    cluster.close()
    manifest = json.loads((plan.out / MANIFEST_NAME).read_text())
    return plan, entries, messages, manifest, direct


def test_outputs_and_manifest(finished):
    plan, entries, messages, manifest, _ = finished
    ok = {e["fit"]: e for e in manifest["fits"] if e["status"] == "ok"}
    assert sorted(ok) == ["two_backward_10-100Hz.nc", "two_neutral_10-100Hz.nc"]
    for job in plan.jobs[:2]:
        idata = read_run(plan.out / job.name)
        post = idata.posterior
        assert post.attrs["posture"] == job.posture and json.loads(post.attrs["band_hz"]) == [10.0, 100.0]
        assert post.attrs["synthetic"] == 1 and "max_rhat" in post.attrs["diagnostics"]
        assert json.loads(post.attrs["run_config"]) == json.loads(job.run_config(plan.base).to_json())
        assert post["mu"].shape == (1, 20, 16)
        entry = ok[job.name]
        assert entry["output"] == str(plan.out / job.name) and entry["data_sha256"] == job.data_sha256
        assert entry["diagnostics"]["divergences"] >= 0 and entry["diagnostics"]["min_ess_bulk"] > 0
        assert entry["diagnostics"]["ok"] is False  # 20 draws cannot pass the ESS check
        assert entry["seconds"] > 0 and isinstance(entry["worker_pid"], int)
    assert manifest["n_fits"] == 4 and manifest["n_ok"] == 2 and manifest["n_failed"] == 2
    assert manifest["synthetic"] == 1 and manifest["settings"]["draws"] == 20
    assert "posture" not in manifest["settings"]
    assert entries == manifest["fits"]
    assert messages[0] == f"batch: 4 fits, 0 already done in {plan.out}, 4 to run"
    assert messages[1].startswith("Dask: 2 workers at tcp://")
    done_lines = [m for m in messages if m.startswith("[batch]")]
    assert [m.split(" done:")[0] for m in done_lines] == [f"[batch] {i}/4" for i in range(1, 5)]


def test_failed_fits_are_recorded_and_the_others_done(finished):
    plan, _, messages, manifest, _ = finished
    failed = [e for e in manifest["fits"] if e["status"] == "failed"]
    assert sorted(e["fit"] for e in failed) == ["other_backward_10-100Hz.nc", "other_neutral_10-100Hz.nc"]
    for e in failed:
        assert "changed since the batch was planned" in e["error"] and e["diagnostics"] is None
        assert not (plan.out / e["fit"]).exists()
    assert sum("FAILED (BayesfootError" in m for m in messages) == 2
    assert sorted(p.name for p in plan.out.iterdir()) == sorted(
        [MANIFEST_NAME, "two_backward_10-100Hz.nc", "two_neutral_10-100Hz.nc"])  # no temporary file left


def test_batch_fit_equals_a_direct_calibrate(finished):
    """The batch path (job, its run configuration, the task on a worker, the file) must not change the fit:
    the same seed gives the same draws as ``calibrate`` called directly on a worker of the same settings."""
    plan, *_, (mu, theta) = finished
    batch = read_run(plan.out / plan.jobs[0].name)
    np.testing.assert_allclose(batch.posterior["mu"].values, mu, rtol=1e-9, atol=0)
    np.testing.assert_allclose(batch.posterior["theta"].values, theta, rtol=1e-9)


def test_resume_skips_finished_fits(finished, data_dir):
    plan, *_ = finished
    again = plan_batch([data_dir / "two.nc"], ["neutral", "backward"], BAND, BASE, plan.out)
    assert again.done == {"two_neutral_10-100Hz.nc", "two_backward_10-100Hz.nc"} and again.todo == ()
    before = {p.name: p.stat().st_mtime_ns for p in plan.out.glob("*.nc")}
    messages = []
    entries = run_batch(again, client=None, log=messages.append)  # nothing to run: no cluster is started
    assert messages == [f"batch: 2 fits, 2 already done in {plan.out}, 0 to run"]
    assert {p.name: p.stat().st_mtime_ns for p in plan.out.glob("*.nc")} == before
    assert all(e["status"] == "ok" and e["resumed"] and e["diagnostics"]["min_ess_bulk"] > 0 for e in entries)
    assert json.loads((plan.out / MANIFEST_NAME).read_text())["fits"] == entries
    # the same settings chosen explicitly rather than left to their defaults: still the same fit
    explicit = RunConfig(**(json.loads(plan.base.to_json()) | {"defaulted": ()}))
    assert explicit.defaulted == () and plan.base.defaulted
    assert plan_batch([data_dir / "two.nc"], ["neutral", "backward"], BAND, explicit, plan.out).todo == ()


def test_another_configuration_is_refused_unless_overwrite(finished, data_dir):
    plan, *_ = finished
    changed = RunConfig(**(json.loads(BASE.to_json()) | {"band_hz": (10.0, 100.0), "draws": 21}))
    with pytest.raises(BayesfootError, match=r"two_neutral_10-100Hz.nc: exists from another configuration.*"
                                             r"--overwrite"):
        plan_batch([data_dir / "two.nc"], ["neutral"], BAND, changed, plan.out)
    redo = plan_batch([data_dir / "two.nc"], ["neutral"], BAND, changed, plan.out, overwrite=True)
    assert [j.name for j in redo.todo] == ["two_neutral_10-100Hz.nc"]


def test_task_failure_is_returned_not_raised(data_dir, tmp_path):
    job = FitJob(str(tmp_path / "gone.nc"), "0" * 64, "backward", (10.0, 100.0))
    res = run_fit_task(job.to_json(), job.run_config(BASE).to_json(), str(tmp_path / job.name))
    assert res["status"] == "failed" and "data file not found" in res["error"] and res["fit"] == job.name
    assert list(tmp_path.iterdir()) == []


def test_config_and_job_json_round_trip():
    cfg = RunConfig(exclude_areas=("toes",), band_hz=(12.5, 80.0), posture="all")
    assert RunConfig.from_json(cfg.to_json()) == cfg
    job = FitJob("/x/y.nc", "ab", "forward", (12.5, 80.0), True)
    assert FitJob.from_json(job.to_json()) == job and job.name == "y_forward_12.5-80Hz.nc"


@pytest.mark.parametrize(
    "files, postures, bands, message",
    [
        (["missing.nc"], ["neutral"], BAND, "missing.nc: file not found"),
        (["two.nc"], ["forward"], BAND, "two.nc: no data for posture 'forward'"),
        (["two.nc"], ["neutral"], [(10.0, 100.0), (5.0, 100.0)], "two.nc: band 5-100 Hz lies outside"),
        (["two.nc"], ["neutral"], [(10.0, 200.0)], "two.nc: band 10-200 Hz lies outside"),
        (["two.nc", "two.nc"], ["neutral"], BAND, "duplicate job: .*two.nc, posture neutral"),
        (["two.nc"], ["neutral", "neutral"], BAND, "duplicate job"),
        (["two.nc", "copy.nc"], ["neutral"], BAND, "copy.nc has the same content as"),
        (["two.nc", "sub/two.nc"], ["neutral"], BAND, "would both write two_neutral_10-100Hz.nc"),
        (["two.nc"], ["sideways"], BAND, "unknown posture 'sideways'"),
        (["bad.nc"], ["neutral"], BAND, "bad.nc: cannot be read as NetCDF"),
    ],
)
def test_validation_errors_write_nothing(data_dir, dataset_factory, tmp_path, files, postures, bands, message):
    shutil.copy(data_dir / "two.nc", tmp_path / "two.nc")
    shutil.copy(data_dir / "two.nc", tmp_path / "copy.nc")
    (tmp_path / "sub").mkdir()
    _write(dataset_factory, tmp_path / "sub" / "two.nc", 7)
    (tmp_path / "bad.nc").write_bytes(b"not a netcdf file")
    out = tmp_path / "out"
    with pytest.raises(BayesfootError, match=message) as err:
        plan_batch([tmp_path / f for f in files], postures, bands, BASE, out)
    assert "\n" not in str(err.value)
    assert not out.exists()


def test_joint_posture_needs_two_postures(dataset_factory, tmp_path):
    ds, _ = dataset_factory(n_subjects=2, posture="backward")
    save_measurements(ds, tmp_path / "one.nc")
    with pytest.raises(BayesfootError, match="one.nc: --posture all needs at least two postures"):
        plan_batch([tmp_path / "one.nc"], ["all"], BAND, BASE, tmp_path / "out")
    plan = plan_batch([tmp_path / "one.nc"], ["backward"], BAND, BASE, tmp_path / "out")
    assert [j.name for j in plan.todo] == ["one_backward_10-100Hz.nc"] and not (tmp_path / "out").exists()


def test_batch_jobs_resolve_their_posture_defaults(data_dir, tmp_path):
    """A job's options left unset are resolved for its own posture (the base's for one posture)."""
    assert "target_accept" in BASE.defaulted  # one posture's default
    plan = plan_batch([data_dir / "two.nc"], ["neutral"], BAND, BASE, tmp_path / "out")
    job = plan.jobs[0].run_config(plan.base)
    assert job.target_accept == 0.9 and not (tmp_path / "out").exists()


@pytest.mark.parametrize("postures", [["neutral", "all"], ["all"]])
def test_posture_deviation_applies_to_the_joint_fits(data_dir, tmp_path, postures):
    """``bayesfoot batch`` with ``posture_deviation = true`` is accepted with a joint fit in the batch, and
    reaches that fit only; without one it is refused as for ``bayesfoot sample``."""
    on = "[model]\nposture_deviation = true"
    base = sample_config("--posture", *postures, toml=on, command="batch")
    plan = plan_batch([data_dir / "two.nc"], postures, BAND, base, tmp_path / "out")
    got = {j.posture: j.run_config(plan.base).posture_deviation for j in plan.jobs}
    assert got == {p: p == "all" for p in postures}
    with pytest.raises(BayesfootError, match="posture_deviation is available for posture all"):
        sample_config("--posture", "neutral", toml=on, command="batch")
