"""Dask distributed plumbing shared by SBC (``bayesfoot sbc``) and batches of fits (``bayesfoot batch``).

- :data:`WORKER_ENV`: the environment of embedded workers (one thread for XLA,
  OpenMP and BLAS; one XLA CPU device), so W workers on a C-core machine run W
  single-threaded JAX processes instead of W × C competing threads.
- :func:`local_cluster`: an embedded ``LocalCluster`` of worker processes.
- :func:`dask_client`: the client of a run: one given by the caller (tests), an
  existing scheduler by address, or an embedded cluster that is closed afterwards.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from bayesfoot.errors import BayesfootError

#: Environment of embedded workers: one thread for XLA, OpenMP and BLAS, one XLA device.
WORKER_ENV = {
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1 "
                 "--xla_force_host_platform_device_count=1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "JAX_PLATFORMS": "cpu",
}


def local_cluster(workers: int, allowed_failures: int = 3):
    """An embedded LocalCluster: ``workers`` processes, 1 thread each, pinned threads, no dashboard.

    ``allowed_failures``: how many workers may die while running one task before
    the scheduler gives up on it (a lost worker's task is otherwise rescheduled).
    """
    import dask
    from dask.distributed import LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, env=dict(WORKER_ENV),
                            dashboard_address=":0", memory_limit=0, silence_logs=40)


@contextlib.contextmanager
def dask_client(
    workers: int = 1, scheduler: str | None = None, client=None, allowed_failures: int = 3
) -> Iterator:
    """Yield a ``dask.distributed.Client``; embedded clusters and own clients are closed on exit.

    ``client``: use this one as it is (not closed); else connect to ``scheduler``
    (an address, ``--scheduler``); else start :func:`local_cluster` of ``workers``.
    """
    if client is not None:
        yield client
        return
    from dask.distributed import Client

    own_cluster = None
    if scheduler:
        try:
            own_client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError) as err:
            raise BayesfootError(f"--scheduler {scheduler}: cannot connect ({err})") from err
    else:
        own_cluster = local_cluster(workers, allowed_failures=allowed_failures)
        own_client = Client(own_cluster)
    try:
        yield own_client
    finally:
        own_client.close()
        if own_cluster is not None:
            own_cluster.close()


def describe_client(client) -> str:
    """``"N workers at ADDRESS"`` for progress messages."""
    return f"{len(client.scheduler_info(n_workers=-1)['workers'])} workers at {client.scheduler.address}"
