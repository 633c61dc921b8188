"""Batches of fits on Dask (``bayesfoot batch``): data files × postures × bands, one shared configuration.

One fit = one Dask task (:func:`run_fit_task`): the worker loads the data file,
runs :func:`bayesfoot.inference.calibrate` (which stores the convergence
diagnostics in the run's attributes, :mod:`bayesfoot.inference.verdict`) and
writes ``OUT/<data-stem>_<posture>_<lo>-<hi>Hz.nc`` atomically. The client keeps
``OUT/batch.json`` (atomic, rewritten as each fit
finishes): per fit the data file and its sha256, posture, band, status, error,
diagnostics, seconds, worker pid and output path.

- Validation (:func:`plan_batch`) happens before anything is written or
  submitted: every file loads as measurement data, has each posture and covers
  each band; duplicate jobs and clashing output names are refused.
- Resume: a fit whose output exists with the same ``run_config`` and
  ``data_sha256`` attributes is not redone; one from another configuration is an
  error unless ``overwrite``.
- Failures: a fit that raises is recorded as failed (with the message) and the
  others go on. A lost worker's fit is rescheduled by the scheduler
  (``allowed-failures``); exceptions outside the fit are retried (``retries``),
  as in SBC (:mod:`bayesfoot.orchestration.cluster`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import xarray as xr

from bayesfoot import __version__
from bayesfoot._files import atomic_write
from bayesfoot.errors import BayesfootError
from bayesfoot.inference.config import RunConfig
from bayesfoot.orchestration.cluster import dask_client, describe_client

#: postures a batch accepts; "all" is the joint model of every posture in a file
BATCH_POSTURES = ("neutral", "forward", "backward", "all")
MANIFEST_NAME = "batch.json"


@dataclass(frozen=True)
class FitJob:
    """One fit of a batch: a data file (resolved path and its sha256), a posture and a band [Hz]."""

    data: str
    data_sha256: str
    posture: str
    band_hz: tuple[float, float]
    synthetic: bool = False

    @property
    def name(self) -> str:
        """Output file name, ``<data-stem>_<posture>_<lo>-<hi>Hz.nc``."""
        lo, hi = self.band_hz
        return f"{Path(self.data).stem}_{self.posture}_{lo:g}-{hi:g}Hz.nc"

    def run_config(self, base: RunConfig) -> RunConfig:
        """The shared settings with this job's posture and band, unset options resolved for that posture."""
        return base.for_job(self.posture, self.band_hz)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> FitJob:
        d = json.loads(text)
        return cls(**(d | {"band_hz": tuple(d["band_hz"])}))


@dataclass(frozen=True)
class BatchPlan:
    """A validated batch: every job, the shared configuration, the output folder, what is already done."""

    jobs: tuple[FitJob, ...]
    base: RunConfig
    out: Path
    done: frozenset[str]  # names of jobs whose output exists with the same configuration and data

    def config(self, job: FitJob) -> RunConfig:
        return job.run_config(self.base)

    @property
    def todo(self) -> tuple[FitJob, ...]:
        return tuple(j for j in self.jobs if j.name not in self.done)


# --------------------------------------------------------------------------- validation


def check_job_data(ds: xr.Dataset, source: str, posture: str, band_hz: tuple[float, float], model: str) -> None:
    """Raise a one-line BayesfootError unless ``ds`` can be fitted for this posture and band."""
    from bayesfoot.inference.joint import joint_postures
    from bayesfoot.inference.observations import observations_from_dataset
    from bayesfoot.models import get_model

    present = [str(p) for p in ds["posture"].values]
    if posture == "all":
        postures = joint_postures(ds, source)
    elif posture not in present:
        raise BayesfootError(f"{source}: no data for posture {posture!r} (the file has {', '.join(present)})")
    else:
        postures = (posture,)
    f = ds["frequency"].values
    lo, hi = band_hz
    if lo < f[0] - 1e-9 or hi > f[-1] + 1e-9:
        raise BayesfootError(f"{source}: band {lo:g}-{hi:g} Hz lies outside the file's frequencies "
                             f"{f[0]:g}-{f[-1]:g} Hz")
    outputs = get_model(model).outputs
    subjects = [observations_from_dataset(ds, p, band_hz, outputs, source=source).subjects for p in postures]
    for p, s in zip(postures[1:], subjects[1:]):
        if s != subjects[0]:
            raise BayesfootError(f"{source}: posture {p} has other subjects than {postures[0]} (--posture all)")


def existing_run_matches(path: Path, cfg: RunConfig, data_sha256: str) -> bool:
    """Whether the run file at ``path`` was made with ``cfg`` from data of this sha256."""
    try:
        with xr.open_dataset(path, group="posterior") as post:
            attrs = dict(post.attrs)
    except Exception as err:  # noqa: BLE001 - any reader failure means a bad file
        msg = f"{type(err).__name__}: {err}".splitlines()[0][:200]
        raise BayesfootError(f"{path}: exists but cannot be read as a run file ({msg}); "
                             "remove it, use --overwrite or another --out") from None
    def settings(text: str):  # which options were left to their defaults does not change the fit
        d = json.loads(text)
        return {k: v for k, v in d.items() if k != "defaulted"} if isinstance(d, dict) else d

    try:
        same_cfg = settings(attrs.get("run_config", "null")) == settings(cfg.to_json())
    except json.JSONDecodeError:
        same_cfg = False
    return same_cfg and attrs.get("data_sha256") == data_sha256


def _check_unique(jobs: list[FitJob]) -> None:
    seen: dict[str, FitJob] = {}
    for job in jobs:
        other = seen.get(job.name)
        if other is not None:
            if other.data == job.data:
                raise BayesfootError(f"duplicate job: {job.data}, posture {job.posture}, band "
                                     f"{job.band_hz[0]:g}-{job.band_hz[1]:g} Hz given twice")
            raise BayesfootError(f"{other.data} and {job.data} would both write {job.name}: output names are "
                                 "<data-stem>_<posture>_<lo>-<hi>Hz.nc, rename one of the files")
        seen[job.name] = job


def plan_batch(
    data_files: Sequence[str | os.PathLike], postures: Sequence[str], bands: Sequence[tuple[float, float]],
    base: RunConfig, out: str | os.PathLike, overwrite: bool = False,
) -> BatchPlan:
    """Validate the batch (files, postures, bands, names, existing outputs); writes nothing."""
    from bayesfoot.data import is_synthetic, load_measurements
    from bayesfoot.inference.run_file import file_sha256

    if not data_files or not postures or not bands:
        raise BayesfootError("a batch needs at least one data file, one posture and one band")
    for p in postures:
        if p not in BATCH_POSTURES:
            raise BayesfootError(f"unknown posture {p!r}: choose from {', '.join(BATCH_POSTURES)}")
    bands = [(float(lo), float(hi)) for lo, hi in bands]
    for lo, hi in bands:
        if not 0 < lo < hi:
            raise BayesfootError(f"--band {lo:g} {hi:g}: must satisfy 0 < LOW < HIGH [Hz]")
    out = Path(out).absolute()  # workers (maybe with another working directory) write there
    if out.exists() and not out.is_dir():
        raise BayesfootError(f"--out {out}: exists and is not a directory")
    if not out.resolve().parent.is_dir():
        raise BayesfootError(f"--out {out}: parent directory {out.resolve().parent} does not exist")
    jobs: list[FitJob] = []
    by_sha: dict[str, str] = {}
    for path in data_files:
        path = Path(path)
        ds = load_measurements(path)  # one-line error naming the file and the fault
        sha = file_sha256(path)
        if sha in by_sha and by_sha[sha] != str(path.resolve()):
            raise BayesfootError(f"duplicate job: {path} has the same content as {by_sha[sha]}")
        by_sha[sha] = str(path.resolve())
        for posture in postures:
            for band in bands:
                check_job_data(ds, str(path), posture, band, base.model)
                jobs.append(FitJob(str(path.resolve()), sha, posture, band, is_synthetic(ds)))
    _check_unique(jobs)
    done = set()
    for job in jobs:
        target = out / job.name
        if not target.exists():
            continue
        if existing_run_matches(target, job.run_config(base), job.data_sha256):
            done.add(job.name)
        elif not overwrite:
            raise BayesfootError(f"{target}: exists from another configuration or data file; "
                                 "use --overwrite to refit it, or another --out")
    return BatchPlan(tuple(jobs), base, out, frozenset(done))


# --------------------------------------------------------------------------- one fit (a Dask task)


def _quiet(_msg: str) -> None:
    pass


def fit_job(job: FitJob, cfg: RunConfig, output: str | os.PathLike) -> dict:
    """Load, calibrate and write one run file (as ``bayesfoot sample``); returns its stored diagnostics."""
    from bayesfoot.data import load_measurements
    from bayesfoot.inference.calibration import calibrate
    from bayesfoot.inference.run_file import file_sha256, write_run
    from bayesfoot.inference.verdict import diagnostics_dict, stored_diagnostics

    if not Path(job.data).is_file():
        raise BayesfootError(f"{job.data}: data file not found (removed since the batch was planned?)")
    if file_sha256(job.data) != job.data_sha256:
        raise BayesfootError(f"{job.data}: file changed since the batch was planned (sha256 differs)")
    ds = load_measurements(job.data)
    idata = calibrate(ds, cfg, source=job.data, data_sha256=job.data_sha256, progress=False, log=_quiet)
    write_run(idata, output)
    return diagnostics_dict(stored_diagnostics(idata, job.name))


def run_fit_task(job_json: str, cfg_json: str, output: str) -> dict:
    """The Dask task: one fit; a failure is returned (status "failed", message), not raised."""
    t0 = time.perf_counter()
    job = FitJob.from_json(job_json)
    try:
        out = {"status": "ok", "error": None, "diagnostics": fit_job(job, RunConfig.from_json(cfg_json), output)}
    except Exception as err:  # noqa: BLE001 - a failed fit is recorded in the manifest, not lost
        out = {"status": "failed", "error": f"{type(err).__name__}: {err}".splitlines()[0][:500],
               "diagnostics": None}
    finally:
        import sys

        if "jax" in sys.modules:  # each fit compiles a new model: free it, as SBC does
            sys.modules["jax"].clear_caches()
    return out | {"fit": job.name, "worker_pid": os.getpid(), "seconds": round(time.perf_counter() - t0, 2)}


# --------------------------------------------------------------------------- manifest


def manifest_entry(job: FitJob, plan: BatchPlan) -> dict:
    """The manifest row of a job before it has run."""
    return {"fit": job.name, "data": job.data, "data_sha256": job.data_sha256, "posture": job.posture,
            "band_hz": list(job.band_hz), "synthetic": int(job.synthetic), "output": str(plan.out / job.name),
            "status": "pending", "error": None, "diagnostics": None, "seconds": None, "worker_pid": None,
            "resumed": False}


def resumed_entry(job: FitJob, plan: BatchPlan) -> dict:
    """Row of a fit done earlier: the diagnostics its run file stores (recomputed for an older file)."""
    from bayesfoot.inference.run_file import read_run
    from bayesfoot.inference.verdict import diagnostics_dict, stored_diagnostics

    idata = read_run(plan.out / job.name)
    diag = stored_diagnostics(idata, job.name)
    seconds = idata.posterior.attrs.get("total_seconds")
    return manifest_entry(job, plan) | {"status": "ok", "diagnostics": diagnostics_dict(diag), "resumed": True,
                                        "seconds": None if seconds is None else float(seconds)}


def write_manifest(plan: BatchPlan, entries: list[dict]) -> Path:
    """``OUT/batch.json``, atomically."""
    settings = json.loads(plan.base.to_json())
    for key in ("posture", "band_hz"):  # per fit
        settings.pop(key)
    doc = {"bayesfoot_version": __version__, "synthetic": int(any(j.synthetic for j in plan.jobs)),
           "settings": settings, "n_fits": len(entries),
           "n_ok": sum(e["status"] == "ok" for e in entries),
           "n_failed": sum(e["status"] == "failed" for e in entries),
           "updated_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "fits": entries}
    text = json.dumps(doc, indent=1, sort_keys=False)
    return atomic_write(plan.out / MANIFEST_NAME, lambda tmp: Path(tmp).write_text(text))


def progress_line(n_done: int, n_total: int, entry: dict) -> str:
    """``[batch] 3/6 done: NAME ok, R-hat 1.008, 412 s`` (or FAILED with the message)."""
    if entry["status"] == "ok":
        rhat = (entry["diagnostics"] or {}).get("max_rhat")
        what = "ok, R-hat " + ("n/a" if rhat is None else f"{rhat:.3f}")
    else:
        what = f"FAILED ({entry['error']})"
    secs = "?" if entry["seconds"] is None else f"{entry['seconds']:.0f}"
    return f"[batch] {n_done}/{n_total} done: {entry['fit']} {what}, {secs} s (worker pid {entry['worker_pid']})"


# --------------------------------------------------------------------------- orchestration


def run_batch(
    plan: BatchPlan, *, workers: int = 1, scheduler: str | None = None, client=None, retries: int = 2,
    log: Callable[[str], None] = print,
) -> list[dict]:
    """Run the fits of ``plan`` not done yet on Dask; returns the manifest rows (also in ``OUT/batch.json``).

    ``client``: an existing ``dask.distributed.Client`` (tests); else ``scheduler``
    (an address) or an embedded LocalCluster of ``workers`` processes.
    """
    if workers < 1:
        raise BayesfootError(f"--workers must be at least 1, got {workers}")
    plan.out.mkdir(parents=True, exist_ok=True)
    entries = {j.name: (resumed_entry(j, plan) if j.name in plan.done else manifest_entry(j, plan))
               for j in plan.jobs}
    write_manifest(plan, list(entries.values()))
    todo = plan.todo
    log(f"batch: {len(plan.jobs)} fits, {len(plan.done)} already done in {plan.out}, {len(todo)} to run")
    if not todo:
        return list(entries.values())
    from dask.distributed import as_completed

    n_done = len(plan.done)
    with dask_client(workers, scheduler, client, allowed_failures=retries + 1) as client:
        log(f"Dask: {describe_client(client)}")
        futures, job_of = [], {}
        for job in todo:
            cfg_json = plan.config(job).to_json()
            tag = hashlib.sha256((cfg_json + job.to_json()).encode()).hexdigest()[:10]
            fut = client.submit(run_fit_task, job.to_json(), cfg_json, str(plan.out / job.name),
                                key=f"batch-{job.name}-{tag}", retries=retries, pure=False)
            futures.append(fut)
            job_of[fut.key] = job.name
        try:
            for fut in as_completed(futures):
                name = job_of[fut.key]
                try:
                    res = fut.result()
                except Exception as err:  # noqa: BLE001 - e.g. KilledWorker after allowed-failures: record it
                    res = {"status": "failed", "error": f"{type(err).__name__}: {err}".splitlines()[0][:500]}
                entries[name].update(res)
                n_done += 1
                write_manifest(plan, list(entries.values()))
                log(progress_line(n_done, len(plan.jobs), entries[name]))
        finally:
            for fut in futures:
                fut.cancel()
    return list(entries.values())
