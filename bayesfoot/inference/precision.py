"""NUTS in float32 (``--precision float32``), in a process of its own.

JAX fixes its precision per process: switching x64 off after float64 code has been
traced fails (BENCHMARKS.md §5), and the least-squares start, the shear's mode search,
the predictive and the file are float64. So the sampler runs in a fresh, spawned
process with x64 off, on the same model rebuilt from host arrays (every array and
constant then float32, the complex solve complex64), from the same start and mass
matrix. Its draws come back, and the quantities derived from them (θ, τ, the
per-subject log-likelihood, the subjects' toe resonances) are recomputed here in
float64 from the float32 draws of the sampled sites, so the run file's θ and
log-likelihood are exact functions of its draws. Per draw, the difference between
the sampler's float32 log-likelihood and the float64 one is kept in sample_stats
(:data:`~bayesfoot.inference.sampling.LOGLIK_ERROR`), and the run's checks fail where it
exceeds :data:`~bayesfoot.inference.sampling.LOGLIK_ERROR_MAX`: there the sampler followed a density visibly not the
float64 one. The default for one posture since target acceptance 0.7: on the bundled
SYNTHETIC cohort the log-likelihood stayed within 0.091 nats and the posterior within
0.14 sd of float64's (BENCHMARKS.md §5). At target 0.8 one chain of four once never left
its start. The spawned process imports the caller's ``__main__`` again, so a script that
calibrates needs an ``if __name__ == "__main__"`` guard.
"""

from __future__ import annotations

import multiprocessing
import threading
import warnings
from concurrent.futures import ProcessPoolExecutor

import jax
import numpy as np
from numpyro.infer import Predictive

from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.progress import Report
from bayesfoot.inference.sampling import LOGLIK_ERROR, latent_sites


def host_arrays(tree):
    """The pytree with every JAX array as a numpy array (picklable, and rebuilt in the receiver's precision)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x) if isinstance(x, jax.Array) else x, tree)


def sample_in_float32(setup, cfg: RunConfig, progress: Report | None = None) -> tuple[dict, dict, float]:
    """(samples by chain, sampler statistics, sampling seconds) of NUTS run in float32; derived sites in float64.

    ``setup``: the run's :class:`~bayesfoot.inference.run.SamplerSetup` (one posture: it needs ``inputs``).
    ``progress``: called here with the chains' reports (:data:`~bayesfoot.inference.progress.Report`), which the
    sampler process sends through a queue.
    """
    if setup.inputs is None:
        raise ValueError("a float32 sampler needs the model's inputs (one posture)")
    payload = host_arrays((cfg, setup.prior, setup.inputs, setup.init, setup.inverse_mass))
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue() if progress is not None else None
    relay = threading.Thread(target=relay_reports, args=(queue, progress), daemon=True) if queue else None
    try:
        if relay is not None:
            relay.start()
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=set_report_queue,
                                 initargs=(queue,)) as pool:
            samples, stats, seconds, dtype = pool.submit(float32_child, payload).result()
    finally:  # the sampler process has exited: every report it sent is in the queue, before this end mark
        if relay is not None:
            queue.put(None)
            relay.join(timeout=30)
    if dtype != "float32":
        raise RuntimeError(f"the float32 sampler process drew {dtype} samples")
    exact = with_float64_derived(setup.model_fn, samples)
    stats[LOGLIK_ERROR] = np.abs(samples["log_lik_subject"].astype(np.float64).sum(-1)
                                 - exact["log_lik_subject"].sum(-1))
    return exact, stats, seconds


#: in the sampler process: where its chains' reports go (None: not reported)
_REPORT_QUEUE = None


def set_report_queue(queue) -> None:
    """The sampler process's initializer: keep the queue its reports go to."""
    global _REPORT_QUEUE
    _REPORT_QUEUE = queue


def relay_reports(queue, report: Report) -> None:
    """Pass each report from ``queue`` to ``report`` until the end mark (None)."""
    while (item := queue.get()) is not None:
        report(*item)


def float32_child(payload: tuple) -> tuple[dict, dict, float, str]:
    """In the spawned process: x64 off before anything is traced, the model rebuilt, NUTS run."""
    jax.config.update("jax_enable_x64", False)
    warnings.filterwarnings("ignore", message="Explicitly requested dtype")  # float64 host arrays become float32
    from bayesfoot.inference.hierarchical import make_numpyro_model
    from bayesfoot.inference.run import sample_model
    from bayesfoot.models import get_model

    cfg, prior, inputs, init, inverse_mass = payload
    model_fn = make_numpyro_model(get_model(cfg.model).response_function(cfg.posture), prior, inputs, cfg)
    queue = _REPORT_QUEUE
    report = None if queue is None else (lambda *item: queue.put(item))
    samples, stats, seconds = sample_model(model_fn, cfg, init, inverse_mass, report)
    return samples, stats, seconds, str(samples["mu"].dtype)


def with_float64_derived(model_fn, samples: dict) -> dict:
    """``samples`` (chain, draw, ...) in float64, with every deterministic site recomputed from the sampled ones.

    One draw at a time (``parallel=False``): a vectorised pass over 4000 draws would hold every draw's
    complex systems at once.
    """
    latent = {k: np.asarray(samples[k], dtype=np.float64) for k in latent_sites(model_fn)}
    derived = [k for k in samples if k not in latent]
    values = Predictive(model_fn, posterior_samples=latent, return_sites=derived, batch_ndims=2,
                        parallel=False)(jax.random.PRNGKey(0))
    return latent | {k: np.asarray(values[k], dtype=np.float64) for k in derived}
