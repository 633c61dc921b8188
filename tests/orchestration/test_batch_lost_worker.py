"""A batch fit whose worker is killed mid-fit is redone on a fresh worker and nothing is lost (tiny fit)."""

import json
import os
import signal
import threading
import time

import pytest

from bayesfoot.data import save_measurements
from bayesfoot.inference import RunConfig
from bayesfoot.inference.run_file import read_run
from bayesfoot.orchestration.batch import MANIFEST_NAME, plan_batch, run_batch

distributed = pytest.importorskip("dask.distributed")
pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]  # stall guard, with room for a loaded machine


def _executing(dask_worker):
    return [ts.key for ts in dask_worker.state.executing]


def test_killed_worker_fit_is_redone(dataset_factory, tmp_path):
    from bayesfoot.orchestration.cluster import local_cluster

    ds, _ = dataset_factory(n_subjects=2, posture="backward")
    save_measurements(ds.isel(frequency=slice(None, None, 2)), tmp_path / "one.nc")
    cfg = RunConfig(chains=1, warmup=20, draws=20, predictive_draws=10, max_tree_depth=5, init="prior",
                    shear=False, toe_resonance=False, am_discrepancy=False)  # a smaller program to compile
    plan = plan_batch([tmp_path / "one.nc"], ["backward"], [(10.0, 100.0)], cfg, tmp_path / "out")
    killed = {}
    cluster = local_cluster(1, allowed_failures=3)
    with distributed.Client(cluster) as client:

        def kill_the_busy_worker():
            deadline = time.time() + 120
            while time.time() < deadline and not killed:
                busy = {a: k for a, k in client.run(_executing).items() if k}
                if busy:
                    addr = next(iter(busy))
                    time.sleep(3.0)  # mid-fit: compiling or sampling
                    pid = client.run(os.getpid, workers=[addr])[addr]
                    killed["pid"] = pid
                    os.kill(pid, signal.SIGKILL)
                time.sleep(0.2)

        killer = threading.Thread(target=kill_the_busy_worker, daemon=True)
        killer.start()
        entries = run_batch(plan, client=client, log=lambda m: None)
        killer.join(5)
    cluster.close()
    assert killed, "no worker was killed"
    (entry,) = entries
    assert entry["status"] == "ok" and entry["worker_pid"] != killed["pid"]
    assert read_run(plan.out / entry["fit"]).posterior["mu"].shape == (1, 20, 16)
    assert json.loads((plan.out / MANIFEST_NAME).read_text())["fits"] == entries
