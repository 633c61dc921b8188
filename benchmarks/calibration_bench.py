"""Calibration bench: fit SYNTHETIC cohorts of known truth with the default configuration and score the posterior.

Each job is one (variant, seed): simulate the cohort of ``bayesfoot.data.generators.FAMILY[variant]`` (shrunk by
``--n-subjects`` / ``--freq-step`` / ``--freq-am-step`` when given), fit it with
``bayesfoot.inference.calibrate`` and ``RunConfig(model=spec.model, posture=spec.posture, seed=seed,
**overrides)`` (the package's DEFAULT configuration apart from the overrides given here: ``--chains``,
``--warmup``, ``--draws``, ``--predictive-draws``, ``--max-tree-depth``), score the posterior against the truth
(:func:`score`) and write ``OUT/<variant>/seed<k>.json`` atomically. A job whose JSON exists, finished and
with the same job hash (cohort spec + seed + overrides + generator version) is skipped, so an interrupted
bench resumes where it stopped. Jobs run on Dask (``--workers N`` embedded single-threaded worker processes,
or ``--scheduler ADDRESS``); ``--workers 0`` runs them one after another in this process.

Scores per fit: the run's stored convergence diagnostics (max R-hat, min bulk ESS, divergences; "converged"
here means R-hat ≤ 1.01, bulk ESS ≥ 400 and no divergence); the share of parameters whose true population median
μ_j lies in the central 90 % interval of the posterior of μ_j (and the same against the realised cohort mean
θ̄_j, which a hierarchical posterior centres on); the share of (subject, parameter) pairs whose true θ_sj lies in
the 90 % interval of the posterior of θ_sj (all parameters, and the random-effect ones apart: a pooled
parameter's θ_s is its μ for every subject, so its subjects' coverage measures the pooling, not the
calibration); the median interval widths [log units]; the ranks of the true μ and τ among 99 thinned draws;
the wall time.

The summary (``OUT/summary.md``, also printed; ``--summary-only`` re-reads the JSONs) has one row per variant,
and for the "prior" variant (truth drawn from the fit's own prior: simulation-based calibration) with at least
10 replications the per-parameter rank-uniformity p-values (``bayesfoot.orchestration.sbc_stats``) and their
Bonferroni verdict. Everything here is SYNTHETIC.

Usage:
    python benchmarks/calibration_bench.py --variants well_specified gain_errors --seeds 0 1 2 3 4 \\
        --out bench_out/ [--workers N] [--chains 2 --warmup 300 --draws 300]
    python benchmarks/calibration_bench.py --out bench_out/ --summary-only
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import re
import shlex
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

# in-process fits (--workers 0) run the chains in parallel, one XLA CPU device per chain, as `bayesfoot sample`
# does; set before JAX starts (Dask workers get one device from their own environment, cluster.WORKER_ENV)
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()

from bayesfoot._jax import use_float64  # noqa: E402
from bayesfoot.data.generators import FAMILY, GENERATOR, CohortSpec, simulate  # noqa: E402
from bayesfoot.inference.components import ATTR as COMPONENT_ATTR  # noqa: E402
from bayesfoot.inference.sampling import ESS_MIN, RHAT_MAX  # noqa: E402
from bayesfoot.orchestration.sbc_stats import rank_of_truth, thin, uniformity_verdict  # noqa: E402

use_float64()  # the physics in float64 (bayesfoot._jax)

#: version of the scores a job's JSON holds (part of the job hash: a change redoes every job)
SCORE_VERSION = 1
#: the central interval scored
LEVEL = 0.9
#: thinned draws the truth is ranked among (rank 0..L)
N_RANK_DRAWS = 99
#: a variant's rank-uniformity verdict needs this many replications
MIN_REPLICATIONS = 10
ALPHA = 0.05
#: RunConfig options the command line may override (tiny runs), with their types
RUN_OVERRIDES = {"chains": int, "warmup": int, "draws": int, "predictive_draws": int, "max_tree_depth": int}
#: CohortSpec changes the command line may make (tiny runs)
SPEC_OVERRIDES = ("n_subjects", "freq_step", "freq_am_step")
FIT_LOG_LINES = 40


# --------------------------------------------------------------------------- jobs


def cohort_spec(variant: str, n_subjects: int | None = None, freq_step: float | None = None,
                freq_am_step: float | None = None) -> CohortSpec:
    """``FAMILY[variant]`` with the given changes (fewer subjects, coarser grids)."""
    if variant not in FAMILY:
        raise SystemExit(f"unknown variant {variant!r}; known: {', '.join(FAMILY)}")
    spec = FAMILY[variant]
    changes: dict = {}
    if n_subjects is not None:
        changes["n_subjects"] = int(n_subjects)
    if freq_step is not None:
        changes["freq_hz"] = (spec.freq_hz[0], spec.freq_hz[1], float(freq_step))
    if freq_am_step is not None:
        changes["freq_am_hz"] = (spec.freq_am_hz[0], spec.freq_am_hz[1], float(freq_am_step))
    return dataclasses.replace(spec, **changes)


def spec_from_dict(d: dict) -> CohortSpec:
    """Inverse of ``CohortSpec.to_dict`` (JSON lists back to tuples)."""
    return CohortSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def config_hash(spec: CohortSpec, overrides: dict) -> str:
    """sha256 of what defines a job's result apart from its seed: cohort spec, the fit's whole resolved RunConfig
    but its seed (so a change of a package default changes it), versions."""
    config = json.loads(run_config(spec, 0, overrides).to_json())
    config.pop("seed")
    doc = {"spec": spec.to_dict(), "overrides": dict(sorted(overrides.items())), "run_config": config,
           "generator": GENERATOR, "score_version": SCORE_VERSION}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def job_hash(spec: CohortSpec, seed: int, overrides: dict) -> str:
    """sha256 of everything that defines a job's result: its :func:`config_hash` and its seed."""
    return hashlib.sha256(f"{config_hash(spec, overrides)}:{int(seed)}".encode()).hexdigest()


def job_path(out: Path, variant: str, seed: int) -> Path:
    return Path(out) / variant / f"seed{int(seed)}.json"


def make_job(variant: str, seed: int, spec: CohortSpec, overrides: dict, out: Path, command: str = "") -> dict:
    """A job as a JSON-ready dict (what a Dask task receives)."""
    return {"variant": variant, "seed": int(seed), "spec": spec.to_dict(), "overrides": dict(overrides),
            "path": str(job_path(Path(out).absolute(), variant, seed)), "job_hash": job_hash(spec, seed, overrides),
            "config_hash": config_hash(spec, overrides), "command": command}


def is_done(job: dict) -> bool:
    """Whether the job's JSON exists, finished ("ok") and from the same job hash."""
    path = Path(job["path"])
    if not path.is_file():
        return False
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return doc.get("status") == "ok" and doc.get("job_hash") == job["job_hash"]


def write_json(path: Path, doc: dict) -> Path:
    """Write ``doc`` to ``path`` atomically (a temporary file beside it, then os.replace)."""
    from bayesfoot._files import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(doc, indent=1, allow_nan=False, default=_json_default)
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return _finite(float(obj))
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def _finite(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def run_config(spec: CohortSpec, seed: int, overrides: dict):
    """The fit's configuration: the package's default for the spec's model and posture, the seed, the overrides."""
    from bayesfoot.inference.config import RunConfig

    return RunConfig(model=spec.model, posture=spec.posture, seed=int(seed), **overrides)


def run_job(job: dict) -> dict:
    """One job (a Dask task, or called in-process): simulate, fit, score, write its JSON; returns that document.

    A failure (any exception) is returned and written with status "failed" and the message (a failed job is
    redone on the next run), not raised.
    """
    t0 = time.perf_counter()
    spec = spec_from_dict(job["spec"])
    doc = {"variant": job["variant"], "seed": job["seed"], "job_hash": job["job_hash"],
           "config_hash": job["config_hash"], "spec": job["spec"],
           "overrides": job["overrides"], "command": job.get("command", ""), "synthetic": 1,
           "worker_pid": os.getpid()}
    fit_log: list[str] = []
    try:
        from bayesfoot import __version__
        from bayesfoot.inference.calibration import calibrate

        ds, truth = simulate(spec, job["seed"])
        cfg = run_config(spec, job["seed"], job["overrides"])
        t_fit = time.perf_counter()
        idata = calibrate(ds, cfg, source=ds.attrs["title"], progress=False, log=fit_log.append)
        fit_s = time.perf_counter() - t_fit
        doc |= {"status": "ok", "error": None, "bayesfoot_version": __version__,
                "run_config": json.loads(idata.posterior.attrs["run_config"]),  # with the components chosen
                "component_choice": json.loads(idata.posterior.attrs.get(COMPONENT_ATTR, "null")),
                "scores": score(idata, truth), "truth": truth, "fit_seconds": round(fit_s, 2)}
    except Exception as err:  # noqa: BLE001 - a failed job is recorded, and the others go on
        doc |= {"status": "failed", "error": f"{type(err).__name__}: {err}".splitlines()[0][:500],
                "traceback": traceback.format_exc()[-4000:]}
    finally:
        if "jax" in sys.modules:  # each fit compiles a new model: free it (as bayesfoot batch and sbc do)
            sys.modules["jax"].clear_caches()
    doc |= {"fit_log": fit_log[-FIT_LOG_LINES:], "wall_seconds": round(time.perf_counter() - t0, 2),
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    write_json(Path(job["path"]), doc)
    return doc


# --------------------------------------------------------------------------- scoring


def _interval(draws: np.ndarray, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """Central ``level`` interval over the first axis (draws)."""
    q = (1 - level) / 2
    lo, hi = np.quantile(draws, [q, 1 - q], axis=0)
    return lo, hi


def _inside(lo: np.ndarray, hi: np.ndarray, x: np.ndarray) -> np.ndarray:
    return (lo <= x) & (x <= hi)


def _flat(da, dims: Sequence[str]) -> np.ndarray:
    """(chain·draw, *dims) array of a posterior variable."""
    v = da.transpose("chain", "draw", *dims).values
    return v.reshape((-1,) + v.shape[2:])


def score(idata, truth: dict, level: float = LEVEL, n_rank_draws: int = N_RANK_DRAWS) -> dict:
    """Scores of one fit against its truth (pure: reads ``idata``, writes nothing). See the module docstring.

    ``idata``: posterior ``mu`` (chain, draw, parameter), ``theta`` (chain, draw, subject, parameter) and
    optionally ``tau``; its convergence diagnostics as :func:`bayesfoot.inference.verdict.stored_diagnostics`
    reads them (None where it has none); ``constant_data.random_effect`` (1 for the parameters with a subject
    random effect; without it, those whose posterior τ varies). ``truth``: as
    :func:`bayesfoot.data.generators.simulate` returns it (``param_names``, ``subjects``, ``mu``, ``tau``,
    ``theta``, ``cohort_mean``). Parameters and subjects are matched by name where the posterior has coordinates.
    """
    from bayesfoot.inference.verdict import diagnostics_dict, stored_diagnostics

    post = idata.posterior
    names = list(truth["param_names"])
    params = [str(p) for p in post["parameter"].values] if "parameter" in post.coords else names
    pi = [names.index(p) for p in params]
    mu_true = np.asarray(truth["mu"], dtype=float)[pi]
    tau_true = np.asarray(truth["tau"], dtype=float)[pi]
    mean_true = np.asarray(truth["cohort_mean"], dtype=float)[pi]
    theta_true = np.asarray(truth["theta"], dtype=float)[:, pi]
    if "subject" in post.coords and "subjects" in truth:
        subjects = [str(s) for s in post["subject"].values]
        theta_true = theta_true[[list(truth["subjects"]).index(s) for s in subjects]]

    diag = stored_diagnostics(idata, missing_ok=True)
    diagnostics = None if diag is None else diagnostics_dict(diag)
    converged = None if diag is None else bool(
        diag.max_rhat <= RHAT_MAX and diag.min_ess_bulk >= ESS_MIN and diag.divergences == 0)

    mu = _flat(post["mu"], ["parameter"])
    mu_lo, mu_hi = _interval(mu, level)
    mu_in = _inside(mu_lo, mu_hi, mu_true)
    mean_in = _inside(mu_lo, mu_hi, mean_true)
    theta = _flat(post["theta"], ["subject", "parameter"])
    th_lo, th_hi = _interval(theta, level)
    th_in = _inside(th_lo, th_hi, theta_true)  # (S, P)

    tau = _flat(post["tau"], ["parameter"]) if "tau" in post else None
    if "constant_data" in idata.groups() and "random_effect" in idata.constant_data:
        varying = idata.constant_data["random_effect"].values.astype(bool)
    elif tau is not None:
        varying = tau.std(axis=0) > 0
    else:
        varying = np.ones(len(params), dtype=bool)

    n_keep = min(n_rank_draws, mu.shape[0])
    ranks_mu = rank_of_truth(thin(mu, n_keep), mu_true)
    ranks_tau = None if tau is None else rank_of_truth(thin(tau, n_keep), tau_true)

    def share(x: np.ndarray) -> float | None:
        return float(np.mean(x)) if x.size else None

    return {
        "level": level,
        "diagnostics": diagnostics,
        "converged": converged,
        "passed": None if diag is None else bool(diag.ok),
        "parameters": params,
        "random_effect": varying.astype(int).tolist(),
        "n_subjects": int(theta_true.shape[0]),
        "population_coverage": share(mu_in),
        "population_inside": mu_in.astype(int).tolist(),
        "cohort_mean_coverage": share(mean_in),
        "cohort_mean_inside": mean_in.astype(int).tolist(),
        "subject_coverage": share(th_in),
        "subject_coverage_random_effects": share(th_in[:, varying]),
        "subject_coverage_per_parameter": th_in.mean(axis=0).tolist(),
        "mu_width_median": float(np.median(mu_hi - mu_lo)),
        "theta_width_median": float(np.median(th_hi - th_lo)),
        "mu_width": (mu_hi - mu_lo).tolist(),
        "theta_width_per_parameter": np.median(th_hi - th_lo, axis=0).tolist(),
        "mu_interval": [mu_lo.tolist(), mu_hi.tolist()],
        "mu_median": np.median(mu, axis=0).tolist(),
        "n_rank_draws": int(n_keep),
        "ranks": {
            "mu": {p: int(r) for p, r in zip(params, ranks_mu)},
            # pooled parameters have τ ≡ 0 in the fit: their rank says nothing about calibration
            "tau": {p: (int(r) if v else None) for p, r, v in zip(params, ranks_tau, varying)}
            if ranks_tau is not None else {},
        } | noise_ranks(post, truth, n_keep),
    }


#: observation-model scales a prior-drawn truth holds (bayesfoot.data.generators.simulate_prior), ranked like μ
NOISE_SITES = ("sigma_t", "gain_sd", "gain_slope_sd", "sigma_am")


def noise_ranks(post, truth: dict, n_keep: int) -> dict:
    """Ranks of the true noise and gain-discrepancy scales among ``n_keep`` thinned draws, where the truth has
    them: {site: {area: rank}} per area, {site: {"": rank}} for the apparent mass's σ."""
    out = {}
    for site in NOISE_SITES:
        if site not in truth or site not in post:
            continue
        dims = [d for d in post[site].dims if d not in ("chain", "draw")]
        draws = _flat(post[site], dims).reshape(-1, int(np.prod([post[site].sizes[d] for d in dims])))
        ranks = rank_of_truth(thin(draws, n_keep), np.atleast_1d(np.asarray(truth[site], dtype=float)))
        labels = [str(a) for a in post[dims[0]].values] if dims else [""]
        out[site] = {label: int(r) for label, r in zip(labels, ranks)}
    return out


# --------------------------------------------------------------------------- orchestration


def progress_line(n_done: int, n_total: int, doc: dict) -> str:
    """``[bench] 3/10 done: gain_errors seed 2: converged, R-hat 1.004, population 90% 94%, subjects 90% 88%,
    412 s`` (or FAILED with the message)."""
    head = f"[bench] {n_done}/{n_total} done: {doc['variant']} seed {doc['seed']}: "
    if doc.get("status") != "ok":
        return head + f"FAILED ({doc.get('error')}), {doc.get('wall_seconds', 0):.0f} s"
    s = doc.get("scores") or {}
    rhat = (s.get("diagnostics") or {}).get("max_rhat")
    verdict = {True: "converged", False: "NOT converged", None: "no diagnostics"}[s.get("converged")]
    return (head + f"{verdict}, R-hat {'n/a' if rhat is None else f'{rhat:.3f}'}, "
            f"population 90% {_pct(s.get('population_coverage'))}, subjects 90% {_pct(s.get('subject_coverage'))}, "
            f"{doc.get('wall_seconds') or 0:.0f} s")


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def _register_by_value(fn: Callable) -> None:
    """Let Dask workers unpickle ``fn`` whose module they may not import (this script, a test module)."""
    name = getattr(fn, "__module__", "__main__")
    if name == "__main__" or name.startswith("bayesfoot") or name not in sys.modules:
        return
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[name])
    if name != __name__ and __name__ in sys.modules and __name__ != "__main__":
        cloudpickle.register_pickle_by_value(sys.modules[__name__])


def run_bench(jobs: Sequence[dict], *, workers: int = 1, scheduler: str | None = None, client=None,
              job_fn: Callable[[dict], dict] = run_job, log: Callable[[str], None] = print) -> list[dict]:
    """Run the jobs not done yet (:func:`is_done`); in-process one after another with ``workers`` 0, else on Dask.

    Returns the documents of the jobs run now (skipped ones are not re-read). Prints one line per finished job.
    """
    todo = [j for j in jobs if not is_done(j)]
    log(f"bench: {len(jobs)} jobs, {len(jobs) - len(todo)} already done, {len(todo)} to run")
    results: list[dict] = []
    n_done = len(jobs) - len(todo)
    if not todo:
        return results
    if workers == 0 and scheduler is None and client is None:
        for job in todo:
            doc = job_fn(job)
            results.append(doc)
            n_done += 1
            log(progress_line(n_done, len(jobs), doc))
        return results
    if workers < 0:
        raise SystemExit(f"--workers must be >= 0, got {workers}")
    from dask.distributed import as_completed

    from bayesfoot.orchestration.cluster import dask_client, describe_client

    _register_by_value(job_fn)
    with dask_client(max(workers, 1), scheduler, client) as dask:
        log(f"Dask: {describe_client(dask)}")
        futures, job_of = [], {}
        for job in todo:
            fut = dask.submit(job_fn, job, key=f"bench-{job['variant']}-seed{job['seed']}-{job['job_hash'][:10]}",
                              pure=False, retries=1)
            futures.append(fut)
            job_of[fut.key] = job
        try:
            for fut in as_completed(futures):
                job = job_of[fut.key]
                try:
                    doc = fut.result()
                except Exception as err:  # noqa: BLE001 - e.g. KilledWorker: record it, the others go on
                    doc = {"variant": job["variant"], "seed": job["seed"], "job_hash": job["job_hash"],
                           "status": "failed", "error": f"{type(err).__name__}: {err}".splitlines()[0][:500],
                           "wall_seconds": 0.0}
                    write_json(Path(job["path"]), doc)
                results.append(doc)
                n_done += 1
                log(progress_line(n_done, len(jobs), doc))
        finally:
            for fut in futures:
                fut.cancel()
    return results


# --------------------------------------------------------------------------- summary


def read_results(out: Path, variants: Sequence[str] | None = None, seeds: Sequence[int] | None = None
                 ) -> dict[str, list[dict]]:
    """The job documents under ``out``, per variant (in FAMILY order, then others by name), by seed."""
    out = Path(out)
    found: dict[str, list[dict]] = {}
    for path in sorted(out.glob("*/seed*.json")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        variant = doc.get("variant", path.parent.name)
        if variants is not None and variant not in variants:
            continue
        if seeds is not None and int(doc.get("seed", -1)) not in seeds:
            continue
        found.setdefault(variant, []).append(doc)
    order = [v for v in FAMILY if v in found] + sorted(v for v in found if v not in FAMILY)
    return {v: sorted(found[v], key=lambda d: int(d.get("seed", 0))) for v in order}


def _fmt(x, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, spec)


def _pooled_share(docs: list[dict], inside_key: str) -> float | None:
    vals = [v for d in docs for v in d["scores"][inside_key]]
    return float(np.mean(vals)) if vals else None


def _subject_share(docs: list[dict]) -> float | None:
    """(subject, parameter) pairs inside over all pairs of the seeds (each seed weighted by its pairs)."""
    num = sum(d["scores"]["subject_coverage"] * d["scores"]["n_subjects"] * len(d["scores"]["parameters"])
              for d in docs if d["scores"]["subject_coverage"] is not None)
    den = sum(d["scores"]["n_subjects"] * len(d["scores"]["parameters"]) for d in docs)
    return num / den if den else None


def variant_row(variant: str, docs: list[dict]) -> dict:
    """The summary row of one variant (aggregates over its seeds; coverages pooled over (seed, parameter))."""
    ok = [d for d in docs if d.get("status") == "ok"]
    diags = [d["scores"]["diagnostics"] for d in ok if d["scores"]["diagnostics"]]
    rhats = [x["max_rhat"] for x in diags if x.get("max_rhat") is not None]
    esss = [x["min_ess_bulk"] for x in diags if x.get("min_ess_bulk") is not None]
    conv = [d["scores"]["converged"] for d in ok if d["scores"]["converged"] is not None]
    return {
        "variant": variant,
        "done": len(ok),
        "failed": len(docs) - len(ok),
        "converged": f"{sum(conv)}/{len(ok)}",
        "max_rhat": max(rhats) if rhats else None,
        "min_ess": min(esss) if esss else None,
        "divergences": sum(int(x.get("divergences") or 0) for x in diags) if diags else None,
        "population": _pooled_share(ok, "population_inside"),
        "cohort_mean": _pooled_share(ok, "cohort_mean_inside"),
        "subjects": _subject_share(ok),
        "mu_width": float(np.median([d["scores"]["mu_width_median"] for d in ok])) if ok else None,
        "theta_width": float(np.median([d["scores"]["theta_width_median"] for d in ok])) if ok else None,
        "wall_s": float(np.median([d["wall_seconds"] for d in ok])) if ok else None,
        "configs": len({config_key(d) for d in ok}),
    }


def config_key(doc: dict) -> str:
    """What a job's result depends on apart from its seed: its :func:`config_hash` (for a JSON written before
    that was recorded, its cohort spec and overrides)."""
    return doc.get("config_hash") or json.dumps({"spec": doc.get("spec"), "overrides": doc.get("overrides")},
                                                sort_keys=True)


TABLE_HEADER = ("| variant | seeds done | failed | converged | max R-hat | min ESS | divergences | population 90% "
                "(%) | vs cohort mean (%) | subjects' 90% (%) | median width μ | median width θ | median wall (s) |")


def table_line(row: dict) -> str:
    def pct(x):
        return _fmt(None if x is None else 100 * x, ".0f")

    return (f"| {row['variant']} | {row['done']} | {row['failed']} | {row['converged']} | "
            f"{_fmt(row['max_rhat'], '.3f')} | {_fmt(row['min_ess'], '.0f')} | {_fmt(row['divergences'], 'd')} | "
            f"{pct(row['population'])} | "
            f"{pct(row['cohort_mean'])} | {pct(row['subjects'])} | {_fmt(row['mu_width'], '.3f')} | "
            f"{_fmt(row['theta_width'], '.3f')} | {_fmt(row['wall_s'], '.0f')} |")


def rank_uniformity(docs: list[dict], alpha: float = ALPHA) -> dict | None:
    """Per-parameter rank-uniformity tests of μ and τ over the replications (None below MIN_REPLICATIONS).

    Uses the replications ranked among the most common number of draws L; a τ is tested over the replications
    that gave it a random effect. Bonferroni: uniformity is rejected when any p-value (ECDF test) is below
    α / (number of tests).
    """
    ok = [d for d in docs if d.get("status") == "ok"]
    if len(ok) < MIN_REPLICATIONS:
        return None
    lengths = [d["scores"]["n_rank_draws"] for d in ok]
    n_draws = max(set(lengths), key=lengths.count)
    ok = [d for d in ok if d["scores"]["n_rank_draws"] == n_draws]
    if len(ok) < MIN_REPLICATIONS:
        return None
    tests = []
    kinds = ("mu", "tau") + tuple(k for k in NOISE_SITES if k in ok[0]["scores"]["ranks"])
    for kind in kinds:
        params = list(ok[0]["scores"]["ranks"][kind])
        for p in params:
            ranks = [d["scores"]["ranks"][kind].get(p) for d in ok]
            ranks = [r for r in ranks if r is not None]
            v = uniformity_verdict(np.asarray(ranks, dtype=int), n_draws, alpha)
            if v.uniform is None:
                continue
            tests.append({"kind": kind, "parameter": p, "n": v.n, "chi2_p": v.chi2_p, "ecdf_p": v.ecdf_p})
    if not tests:
        return None
    threshold = alpha / len(tests)
    worst = min(tests, key=lambda t: t["ecdf_p"])
    return {"n_draws": n_draws, "n_replications": len(ok), "tests": tests, "threshold": threshold,
            "uniform": worst["ecdf_p"] >= threshold, "worst": worst}


def per_parameter_table(results: dict[str, list[dict]]) -> list[str]:
    """Markdown lines: per variant and parameter, the seeds whose μ interval holds the true μ, as k/n."""
    ok = {v: [d for d in docs if d.get("status") == "ok"] for v, docs in results.items()}
    ok = {v: docs for v, docs in ok.items() if docs}
    if not ok:
        return []
    params = list(next(iter(ok.values()))[0]["scores"]["parameters"])
    lines = ["", "## Population 90 % coverage per parameter (seeds inside / seeds)", "",
             "| variant | " + " | ".join(params) + " |", "|---|" + "---|" * len(params)]
    for v, docs in ok.items():
        cells = []
        for p in params:
            inside = [d["scores"]["population_inside"][d["scores"]["parameters"].index(p)]
                      for d in docs if p in d["scores"]["parameters"]]
            cells.append(f"{sum(inside)}/{len(inside)}")
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return lines


#: one fit's row of the per-fit table (:func:`per_fit_table`)
FIT_HEADER = ("| fit | after the first draws | draws per chain | at the end: R-hat / min bulk ESS (slowest) / "
              "divergences / depth max | converged | population 90% | subjects' 90% | median width μ / θ | wall (s) |")
_EXTENSION = re.compile(r"after (\d+) draws per chain R-hat ([\d.]+), bulk ESS (\d+) \(([^)]+)\): going on to (\d+)")


def site_label(site: str, parameters: Sequence[str]) -> str:
    """``mu[2]`` / ``tau[k_c]`` as μ[k_c] / τ[k_c] (an index names ``parameters``' entry); other sites as given."""
    m = re.fullmatch(r"(mu|tau)\[(\w+)\]", site)
    if m is None:
        return site
    name = parameters[int(m.group(2))] if m.group(2).isdigit() and int(m.group(2)) < len(parameters) else m.group(2)
    return f"{'μ' if m.group(1) == 'mu' else 'τ'}[{name}]"


def fit_row(doc: dict) -> str:
    """One finished job as a row: the checks after the first draws (from the fit's log of its draws' extensions),
    the draws per chain it ended at, the final checks, the coverages and widths, and the wall time."""
    s, g = doc["scores"], doc["scores"]["diagnostics"]
    names = s.get("parameters", [])
    ext = [m for m in map(_EXTENSION.search, doc.get("fit_log", [])) if m]
    first = (f"R-hat {ext[0].group(2)}, ESS {ext[0].group(3)} ({site_label(ext[0].group(4), names)})"
             if ext else "passes")
    draws = ext[-1].group(5) if ext else doc.get("run_config", {}).get("draws", "?")
    inside = s["population_inside"]
    checks = ("no diagnostics stored" if g is None else
              f"{g['max_rhat']:.3f} / {g['min_ess_bulk']:.0f} ({site_label(g['worst'], names)}) / "
              f"{g['divergences']} / {100 * g['tree_depth_saturation']:.1f} %")
    return (f"| {doc['variant']}/{doc['seed']} | {first} | {draws} | {checks} | "
            f"{'**yes**' if s['converged'] else 'no'} | {sum(inside)}/{len(inside)} | "
            f"{100 * s['subject_coverage']:.0f} % | {s['mu_width_median']:.3f} / {s['theta_width_median']:.3f} | "
            f"{doc.get('wall_seconds', float('nan')):.0f} |")


def per_fit_table(results: dict[str, list[dict]]) -> list[str]:
    """The per-fit table of the finished jobs, by variant and seed."""
    docs = [d for v in results.values() for d in sorted(v, key=lambda d: d["seed"]) if d.get("status") == "ok"]
    if not docs:
        return []
    rule = "|" + "---|" * (FIT_HEADER.count(" | ") + 1)
    return ["", "## Per fit", "", FIT_HEADER, rule] + list(map(fit_row, docs))


def summary_markdown(results: dict[str, list[dict]], command: str) -> str:
    """The bench's Markdown summary (the command line first)."""
    lines = ["# Calibration bench (SYNTHETIC cohorts)", "", f"Command: `{command}`", ""]
    commands = sorted({d.get("command", "") for docs in results.values() for d in docs} - {""})
    if commands:
        lines += ["Jobs made by:", ""] + [f"- `{c}`" for c in commands] + [""]
    lines += ["Fits: `bayesfoot.inference.calibrate` with the default `RunConfig` apart from the overrides "
              "recorded in each job's JSON. Converged: R-hat ≤ 1.01, bulk ESS ≥ 400, no divergences. Coverages "
              "pool the (seed, parameter) pairs (subjects': (seed, subject, parameter)); widths are of central 90 % "
              "intervals in log units, the median over parameters (subjects and parameters for θ), then over seeds.",
              "", TABLE_HEADER, "|" + "---|" * TABLE_HEADER.count(" | ") + "---|"]
    rows = [variant_row(v, docs) for v, docs in results.items()]
    lines += [table_line(r) for r in rows]
    mixed = [r["variant"] for r in rows if r["configs"] > 1]
    if mixed:
        lines += ["", f"Note: rows of {', '.join(mixed)} mix jobs of different configurations."]
    lines += per_fit_table(results)
    lines += per_parameter_table(results)
    failed = [d for docs in results.values() for d in docs if d.get("status") != "ok"]
    if failed:
        lines += ["", "## Failed jobs", ""] + [f"- {d.get('variant')} seed {d.get('seed')}: {d.get('error')}"
                                               for d in failed]
    for variant, docs in results.items():
        truth = ((docs[0].get("spec") or {}).get("truth")) if docs else None
        if truth != "prior" and variant != "prior":
            continue
        ru = rank_uniformity(docs)
        n_ok = sum(d.get("status") == "ok" for d in docs)
        lines += ["", f"## Rank uniformity: {variant}", ""]
        if ru is None:
            lines.append(f"{n_ok} replication(s): at least {MIN_REPLICATIONS} are needed for a verdict.")
            continue
        lines += [f"{ru['n_replications']} replications, ranks among {ru['n_draws']} thinned draws; ECDF test "
                  f"(Säilynoja et al. 2022) and chi-square p-values; τ only where the fit gave a random effect.", "",
                  "| quantity | n | ECDF p | chi-square p |", "|---|---|---|---|"]
        lines += [f"| {t['kind']}[{t['parameter']}] | {t['n']} | {t['ecdf_p']:.3f} | {t['chi2_p']:.3f} |"
                  for t in ru["tests"]]
        w = ru["worst"]
        lines += ["", f"Bonferroni over {len(ru['tests'])} tests (α = {ALPHA} → {ru['threshold']:.2g}): "
                  + ("ranks consistent with uniform" if ru["uniform"] else "NOT uniform")
                  + f"; smallest p {w['ecdf_p']:.3g} ({w['kind']}[{w['parameter']}])."]
    return "\n".join(lines) + "\n"


def write_summary(out: Path, command: str, variants: Sequence[str] | None = None,
                  seeds: Sequence[int] | None = None) -> str:
    """Read the JSONs, write ``OUT/summary.md`` atomically and return its text."""
    from bayesfoot._files import atomic_write

    text = summary_markdown(read_results(out, variants, seeds), command)
    Path(out).mkdir(parents=True, exist_ok=True)
    atomic_write(Path(out) / "summary.md", lambda tmp: Path(tmp).write_text(text))
    return text


# --------------------------------------------------------------------------- command line


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="variants: " + ", ".join(FAMILY))
    ap.add_argument("--variants", nargs="+", metavar="NAME", help="variants of FAMILY (default: all but 'prior'; "
                    "with --summary-only: every variant found in OUT)")
    ap.add_argument("--seeds", nargs="+", type=int, metavar="K", help="seeds (default 0; with --summary-only: all)")
    ap.add_argument("--out", required=True, type=Path, help="output folder: OUT/<variant>/seed<k>.json, OUT/summary.md")
    ap.add_argument("--workers", type=int, default=1, help="Dask worker processes (default 1); 0: run in this process")
    ap.add_argument("--scheduler", help="address of a running Dask scheduler (instead of embedded workers)")
    ap.add_argument("--summary-only", action="store_true", help="re-read the JSONs and write the summary only")
    g = ap.add_argument_group("RunConfig overrides (default: the package's defaults)")
    for name in RUN_OVERRIDES:
        g.add_argument(f"--{name.replace('_', '-')}", type=RUN_OVERRIDES[name], dest=name)
    s = ap.add_argument_group("cohort changes (tiny runs)")
    s.add_argument("--n-subjects", type=int, help="subjects per cohort (default: the variant's)")
    s.add_argument("--freq-step", type=float, help="transmissibility grid step [Hz] (default: the variant's, 1 Hz)")
    s.add_argument("--freq-am-step", type=float, help="apparent-mass grid step [Hz] (default: the variant's)")
    return ap.parse_args(argv)


def command_line(argv: Sequence[str] | None) -> str:
    """The command line as typed (``python benchmarks/calibration_bench.py ...``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    script = Path(__file__)
    try:
        script = script.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        pass
    return shlex.join(["python", str(script), *args])


def main(argv: Sequence[str] | None = None, job_fn: Callable[[dict], dict] = run_job) -> int:
    from bayesfoot.errors import BayesfootError

    try:
        return _main(argv, job_fn)
    except BayesfootError as err:  # a bad option: one line, no traceback
        print(f"calibration_bench: error: {err}", file=sys.stderr)
        return 2


def _main(argv: Sequence[str] | None, job_fn: Callable[[dict], dict]) -> int:
    args = parse_args(argv)
    command = command_line(argv)
    if args.summary_only:
        print(write_summary(args.out, command, args.variants, args.seeds), end="")
        return 0
    variants = args.variants or [v for v in FAMILY if v != "prior"]
    seeds = args.seeds if args.seeds is not None else [0]
    overrides = {k: getattr(args, k) for k in RUN_OVERRIDES if getattr(args, k) is not None}
    jobs = []
    for variant in variants:
        spec = cohort_spec(variant, args.n_subjects, args.freq_step, args.freq_am_step)
        run_config(spec, 0, overrides)  # refuse bad overrides before anything runs
        jobs += [make_job(variant, seed, spec, overrides, args.out, command) for seed in seeds]
    if args.workers == 0 and args.scheduler is None:
        from bayesfoot.inference.sampling import configure_host_devices

        # as `bayesfoot sample`: one XLA CPU device per chain (before JAX starts), so the chains run in parallel
        configure_host_devices(overrides.get("chains", run_config(FAMILY[variants[0]], 0, {}).chains))
    run_bench(jobs, workers=args.workers, scheduler=args.scheduler, job_fn=job_fn)
    print(write_summary(args.out, command, variants, seeds), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
