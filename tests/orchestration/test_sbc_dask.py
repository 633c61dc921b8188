"""SBC orchestration on a Dask LocalCluster: lost workers, checkpoints and resume, the CLI (toy fits)."""

import importlib
import json
import os
import signal
import threading
import time

import pytest

from bayesfoot.errors import BayesfootError
from bayesfoot.orchestration.sbc import checkpoint_path, load_checkpoints, local_cluster, run_sbc
from bayesfoot.orchestration.sbc_config import SbcConfig
from bayesfoot.orchestration.sbc_simulate import run_replication

distributed = pytest.importorskip("dask.distributed")
pytestmark = pytest.mark.timeout(600)  # stall guard, with room for a loaded machine


@pytest.fixture(scope="module")
def client():
    cluster = local_cluster(2, allowed_failures=3)
    with distributed.Client(cluster) as c:
        c.run(importlib.import_module, "bayesfoot.orchestration.sbc_simulate")  # workers warm: JAX imported
        yield c
    cluster.close()


def test_workers_are_pinned_to_one_thread(client):
    env = client.run(lambda: (os.environ.get("XLA_FLAGS", ""), os.environ.get("OMP_NUM_THREADS")))
    assert len(env) == 2
    for flags, omp in env.values():
        assert "intra_op_parallelism_threads=1" in flags and omp == "1"
    assert all(w["nthreads"] == 1 for w in client.scheduler_info(n_workers=-1)["workers"].values())


def _executing(dask_worker):
    return [ts.key for ts in dask_worker.state.executing]


@pytest.mark.integration
def test_killed_worker_replication_is_redone_and_nothing_lost(client, tmp_path):
    cfg = SbcConfig(fit="toy", seed=5, toy_delay_s=1.5)
    killed = {}

    def kill_one_busy_worker():
        deadline = time.time() + 60
        while time.time() < deadline and not killed:
            busy = {a: k for a, k in client.run(_executing).items() if k}
            if busy:
                addr, keys = next(iter(busy.items()))
                time.sleep(0.5)  # mid-replication
                pid = client.run(os.getpid, workers=[addr])[addr]
                killed.update(pid=pid, index=int(str(keys[0]).rsplit("-", 1)[1]))
                os.kill(pid, signal.SIGKILL)
            time.sleep(0.1)

    killer = threading.Thread(target=kill_one_busy_worker, daemon=True)
    killer.start()
    results = run_sbc(cfg, 4, tmp_path, client=client, log=lambda m: None)
    killer.join(5)
    assert killed, "no worker was killed"
    assert sorted(results) == list(range(4))
    assert sorted(load_checkpoints(tmp_path, cfg)) == list(range(4))
    redone = results[killed["index"]]
    assert redone["status"] == "ok" and redone["worker_pid"] != killed["pid"]
    for i, res in results.items():  # identical to a replication computed afresh here: nothing lost or mixed
        assert res["ranks"] == run_replication(cfg.to_json(), i)["ranks"]
        assert json.loads(checkpoint_path(tmp_path, i).read_text())["ranks"] == res["ranks"]


def test_resume_skips_finished_replications(client, tmp_path):
    cfg = SbcConfig(fit="toy", seed=9)
    run_sbc(cfg, 4, tmp_path, client=client, log=lambda m: None)
    before = {i: checkpoint_path(tmp_path, i).stat().st_mtime_ns for i in range(4)}
    messages = []
    results = run_sbc(cfg, 6, tmp_path, client=client, log=messages.append)
    assert "4 already checkpointed" in messages[0] and "2 to run" in messages[0]
    assert sum(m.startswith("[sbc]") for m in messages) == 2
    assert {i: checkpoint_path(tmp_path, i).stat().st_mtime_ns for i in range(4)} == before
    assert sorted(results) == list(range(6))
    # all finished: no cluster needed at all
    assert sorted(run_sbc(cfg, 6, tmp_path, client=None, log=lambda m: None)) == list(range(6))


def test_checkpoints_of_another_configuration_are_refused(client, tmp_path):
    run_sbc(SbcConfig(fit="toy", seed=1), 2, tmp_path, client=client, log=lambda m: None)
    with pytest.raises(BayesfootError, match="another configuration"):
        run_sbc(SbcConfig(fit="toy", seed=2), 2, tmp_path, client=client, log=lambda m: None)


def test_cli_on_an_existing_scheduler(client, tmp_path, capsys):
    from bayesfoot.cli import main

    out = tmp_path / "sbc"
    rc = main(["sbc", "--fit", "toy", "--replications", "12", "--scheduler", client.scheduler.address,
               "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "SYNTHETIC" in text and "12/12 done" in text
    summary = json.loads((out / "sbc_summary.json").read_text())
    assert summary["synthetic"] == 1 and summary["replications"] == 12 and "mu" in summary["parameters"]
    assert (out / "sbc_rank_histograms.png").stat().st_size > 0
    assert (out / "sbc_ecdf_differences.png").stat().st_size > 0


def test_bad_arguments_give_one_line_errors(tmp_path):
    with pytest.raises(BayesfootError, match="--replications"):
        run_sbc(SbcConfig(fit="toy"), 0, tmp_path)
    with pytest.raises(BayesfootError, match="n_rank_draws"):
        SbcConfig(n_rank_draws=0)
    with pytest.raises(BayesfootError, match="cannot rank among"):
        SbcConfig(draws=10, n_rank_draws=49)
