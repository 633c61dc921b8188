"""Simulation-based calibration (SBC) of the hierarchical fit, run on Dask distributed.

Talts et al. (2018, arXiv:1804.06788): draw parameters from the prior, simulate
data from the model, fit, and record the rank of each true population parameter
among L thinned posterior draws; a calibrated sampler + model gives uniform ranks.
One replication = one Dask task (:func:`bayesfoot.orchestration.sbc_simulate.run_replication`).

- Cluster: an embedded ``LocalCluster`` (worker processes, one thread each, so one
  JAX process per worker; XLA/BLAS/OpenMP threads pinned to 1 through the worker
  environment) or an existing scheduler by address (``bayesfoot.orchestration.cluster``).
- Checkpoints: each finished replication is written atomically to
  ``OUT/replications/rep_XXXX.json`` by the client as it arrives; a restarted run
  skips the ones present (same configuration hash, else an error). Replications
  on a worker that dies are rescheduled by the scheduler (``allowed-failures``);
  exceptions raised outside the fit are retried (``retries``).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bayesfoot._files import atomic_write
from bayesfoot.errors import BayesfootError
from bayesfoot.orchestration.cluster import WORKER_ENV, dask_client, describe_client, local_cluster  # noqa: F401 (re-export)
from bayesfoot.orchestration.sbc_config import SbcConfig
from bayesfoot.orchestration.sbc_simulate import run_replication
from bayesfoot.orchestration.sbc_stats import uniformity_verdict

# --------------------------------------------------------------------------- checkpoints


def checkpoint_path(out: Path, index: int) -> Path:
    return Path(out) / "replications" / f"rep_{index:04d}.json"


def write_checkpoint(out: Path, result: dict) -> Path:
    """Write one replication's result atomically."""
    text = json.dumps(result, sort_keys=True)
    return atomic_write(checkpoint_path(out, result["index"]), lambda tmp: Path(tmp).write_text(text))


def load_checkpoints(out: Path, cfg: SbcConfig) -> dict[int, dict]:
    """Finished replications under ``out``; a checkpoint of another configuration is an error."""
    found: dict[int, dict] = {}
    for path in sorted((Path(out) / "replications").glob("rep_*.json")):
        try:
            res = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise BayesfootError(f"{path}: unreadable checkpoint ({err}); remove it to redo that replication") from err
        if res.get("config_sha256") != cfg.sha256():
            raise BayesfootError(f"{path}: checkpoint from a different SBC configuration; use another --out")
        found[int(res["index"])] = res
    return found


def _write_config(out: Path, cfg: SbcConfig) -> None:
    path = Path(out) / "sbc_config.json"
    if path.exists() and json.loads(path.read_text()) != json.loads(cfg.to_json()):
        raise BayesfootError(f"{path}: {out} holds an SBC run with another configuration; use another --out")
    atomic_write(path, lambda tmp: Path(tmp).write_text(cfg.to_json()))


# --------------------------------------------------------------------------- orchestration


def run_sbc(
    cfg: SbcConfig, replications: int, out: str | os.PathLike, *, workers: int = 1, scheduler: str | None = None,
    client=None, retries: int = 2, log: Callable[[str], None] = print,
) -> dict[int, dict]:
    """Run (or resume) ``replications`` replications; returns all finished results by index.

    ``client``: an existing ``dask.distributed.Client`` (tests); else ``scheduler``
    (an address) or an embedded LocalCluster of ``workers`` processes.
    """
    if replications < 1:
        raise BayesfootError(f"--replications must be at least 1, got {replications}")
    if workers < 1:
        raise BayesfootError(f"--workers must be at least 1, got {workers}")
    out = Path(out)
    (out / "replications").mkdir(parents=True, exist_ok=True)
    _write_config(out, cfg)
    done = {i: r for i, r in load_checkpoints(out, cfg).items() if i < replications}
    todo = [i for i in range(replications) if i not in done]
    log(f"SBC: {replications} replications, {len(done)} already checkpointed in {out / 'replications'}, "
        f"{len(todo)} to run")
    if not todo:
        return done
    from dask.distributed import as_completed


    with dask_client(workers, scheduler, client, allowed_failures=retries + 1) as client:
        log(f"Dask: {describe_client(client)}")
        cfg_json = cfg.to_json()
        tag = cfg.sha256()[:10]
        t0 = time.perf_counter()
        futures = [client.submit(run_replication, cfg_json, i, key=f"sbc-{tag}-{i:04d}", retries=retries,
                                 pure=False) for i in todo]
        try:
            for n_done, fut in enumerate(as_completed(futures), start=1):
                res = fut.result()
                write_checkpoint(out, res)
                done[res["index"]] = res
                rate = n_done / (time.perf_counter() - t0) * 3600
                msg = res["status"] if res["status"] == "ok" else f"FAILED ({res['error']})"
                log(f"[sbc] {len(done)}/{replications} done: replication {res['index']} {msg}, "
                    f"{res['seconds']:.0f} s (worker pid {res['worker_pid']}); {rate:.1f} replications/hour")
        finally:
            for fut in futures:
                fut.cancel()
    return done


# --------------------------------------------------------------------------- summary


def rank_table(results: dict[int, dict]) -> dict[str, np.ndarray]:
    """Ranks per parameter over the successful replications (in index order; absent ranks skipped)."""
    table: dict[str, list[int]] = {}
    for i in sorted(results):
        for name, r in results[i].get("ranks", {}).items():
            if r is not None:
                table.setdefault(name, []).append(int(r))
    order = {"mu": 0, "tau": 1}  # μ, then τ, then the noise scales (stable within each)
    names = sorted(table, key=lambda k: order.get(k.split("[")[0], 2))
    return {k: np.asarray(table[k], dtype=int) for k in names}


def summarise(cfg: SbcConfig, results: dict[int, dict], alpha: float = 0.05) -> dict:
    """Per-parameter verdicts and run-level counts (JSON-ready)."""
    ranks = rank_table(results)
    verdicts = {k: uniformity_verdict(v, cfg.n_rank_draws, alpha).as_dict() for k, v in ranks.items()}
    ok = [r for r in results.values() if r["status"] == "ok"]
    diags = [r["diagnostics"] for r in ok if r.get("diagnostics")]
    n_tests = sum(v["uniform"] is not None for v in verdicts.values())
    return {
        "synthetic": 1,
        "replications": len(results),
        "failed": len(results) - len(ok),
        "failures": {str(r["index"]): r["error"] for r in results.values() if r["status"] != "ok"},
        "n_rank_draws": cfg.n_rank_draws,
        "alpha": alpha,
        "parameters": verdicts,
        "rejected": [k for k, v in verdicts.items() if v["uniform"] is False],
        "rejected_bonferroni": [k for k, v in verdicts.items() if v["ecdf_p"] < alpha / max(n_tests, 1)],
        "too_few_ranks": [k for k, v in verdicts.items() if v["uniform"] is None],
        "expected_false_rejections": round(alpha * n_tests, 2),
        "replication_seconds_median": float(np.median([r["seconds"] for r in ok])) if ok else float("nan"),
        "divergent_replications": sum(d["divergences"] > 0 for d in diags),
        "median_min_ess_mu": float(np.median([d["min_ess_mu"] for d in diags])) if diags else float("nan"),
        "config": json.loads(cfg.to_json()),
    }


def write_summary(out: Path, summary: dict) -> Path:
    text = json.dumps(summary, indent=1, sort_keys=True, default=float)
    return atomic_write(Path(out) / "sbc_summary.json", lambda tmp: Path(tmp).write_text(text))
