"""``bayesfoot sample``: hierarchical Bayesian calibration with NUTS; ``bayesfoot fit``: the LSQ baseline."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from bayesfoot.cli import FORCED_EXIT_CLEANUPS
from bayesfoot.cli.defaults import DEFAULT_MODEL, MODELS, POSTURES

#: exit code of a run that failed its convergence checks (README.md, "Exit codes")
EXIT_UNCONVERGED = 3


def _add_data_args(p: argparse.ArgumentParser, postures: tuple[str, ...] = POSTURES, help_all: str = "") -> None:
    p.add_argument("--data", metavar="FILE", help="measurement NetCDF (default: the bundled SYNTHETIC cohort)")
    p.add_argument("--posture", default="backward", choices=postures, help="posture to fit" + help_all)
    p.add_argument("--band", nargs=2, type=float, default=(10.0, 100.0), metavar=("LOW", "HIGH"),
                   help="transmissibility band [Hz]")
    add_model_args(p)


def add_model_args(p: argparse.ArgumentParser) -> None:
    """--model, --prior-n, --no-apparent-mass (``sample``, ``fit``, ``batch``)."""
    p.add_argument("--model", default=DEFAULT_MODEL, metavar="NAME",
                   help=f"registered model: {' or '.join(sorted(MODELS, reverse=True))}")
    p.add_argument("--prior-n", type=float, default=10.0, metavar="N",
                   help="bound factor n: the prior's central 95%% interval is [V0/n, n*V0]")
    p.add_argument("--no-apparent-mass", action="store_true",
                   help="fit the transmissibility only (default: the apparent mass too)")


def add_sampler_args(p: argparse.ArgumentParser) -> None:
    """Likelihood, random-effect and NUTS options of a posterior run (``sample`` and ``batch``).

    Each help is one line; docs/guide.md ("Sampler options in detail") explains them.
    """
    p.add_argument("--posture-effect-scale", type=float, default=0.5, metavar="SD",
                   help="--posture all: prior sd of a posture's log-change vs neutral [log units]")
    p.add_argument("--posture-deviation", action=argparse.BooleanOptionalAction, default=None,
                   help="--posture all: each subject's values deviate per posture from its shared effect "
                        "(default: on for --posture all)")
    p.add_argument("--chains", type=int, default=4, metavar="N", help="NUTS chains, run in parallel")
    p.add_argument("--warmup", type=int, default=500, metavar="N", help="warm-up (adaptation) steps per chain")
    p.add_argument("--draws", type=int, default=1000, metavar="N", help="draws per chain after the warm-up")
    p.add_argument("--seed", type=int, default=0, help="random seed of the chains' starts and NUTS")
    p.add_argument("--frequency-stride", type=int, default=None, metavar="N",
                   help="fit every N-th transmissibility frequency of the band (default: 2)")
    p.add_argument("--no-frf-correction", action="store_true",
                   help="compare the data with the model's FRF, not with its H1 estimate "
                        "(default: the H1 estimate where the data give its kernel moments)")
    p.add_argument("--likelihood", choices=("normal", "student"), default="normal",
                   help="residual distribution (student: Student-t, 4 d.o.f., robust to outliers)")
    p.add_argument("--target-accept", type=float, default=None, metavar="P",
                   help="NUTS target acceptance probability (default: 0.9; 0.85 for --posture all)")
    p.add_argument("--max-tree-depth", type=int, default=8, metavar="D",
                   help="NUTS maximum tree depth: at most 2^D leapfrog steps per draw")
    p.add_argument("--mass-regularization", dest="regularize_mass", action=argparse.BooleanOptionalAction,
                   default=None,
                   help="shrink the warm-up's mass-matrix estimate towards 1e-3 I "
                        "(default: off for dense subject blocks in float64 with --warmup >= 300, else on)")
    p.add_argument("--pool", nargs="+", default=(), metavar="PARAM",
                   help="parameters with one value for every subject, e.g. k_c c_f (default: every parameter varies)")
    p.add_argument("--discrepancy", choices=("none", "gain"), default=None,
                   help="residual model: gain = gain/phase error and drift per subject and area "
                        "(default: gain; none with --likelihood student)")
    p.add_argument("--exclude-areas", nargs="+", default=(), metavar="AREA",
                   help="areas left out of the likelihood but still predicted, e.g. toes (default: none)")
    p.add_argument("--toe-resonance", action=argparse.BooleanOptionalAction, default=None,
                   help="multiply the toes' response by a soft-tissue resonance (default: chosen for the data by BIC)")
    p.add_argument("--toe-resonance-per-subject", action=argparse.BooleanOptionalAction, default=None,
                   help="each subject its own toe resonance f_r and damping (default: on with the toe resonance)")
    p.add_argument("--am-discrepancy", action=argparse.BooleanOptionalAction, default=None,
                   help="smooth factor 1 + delta(f) on the model's apparent mass (default: chosen for the data by BIC)")
    p.add_argument("--shear", action=argparse.BooleanOptionalAction, default=None,
                   help="sample subjects in coordinates sheared along the pooled parameters (default: on with --pool)")
    p.add_argument("--dense-mass", nargs="?", const="all", choices=("all", "subjects", "diagonal"), default=None,
                   help="dense mass blocks: all (subjects and population; the flag alone), subjects, or diagonal "
                        "(default: subjects)")
    p.add_argument("--init", choices=("lsq", "prior"), default="lsq",
                   help="start chains from per-subject least squares or from the prior centre")
    p.add_argument("--predictive-draws", type=int, default=200, metavar="N",
                   help="thinned posterior draws kept for the predictive curves")


def run_config_from_args(args: argparse.Namespace, posture: str, band_hz: tuple[float, float]):
    """The RunConfig of the options added by :func:`add_model_args` and :func:`add_sampler_args`."""
    from bayesfoot.inference import RunConfig

    return RunConfig(
        model=args.model, posture=posture, band_hz=tuple(band_hz), frequency_stride=args.frequency_stride,
        frf_correction=not args.no_frf_correction,
        prior_n=args.prior_n,
        likelihood=args.likelihood, use_apparent_mass=not args.no_apparent_mass,
        chains=args.chains, warmup=args.warmup, draws=args.draws, seed=args.seed,
        target_accept=args.target_accept, max_tree_depth=args.max_tree_depth,
        predictive_draws=args.predictive_draws, init=args.init,
        pooled=tuple(args.pool),
        discrepancy=args.discrepancy, posture_effect_scale=args.posture_effect_scale,
        posture_deviation=args.posture_deviation,
        exclude_areas=tuple(args.exclude_areas),
        toe_resonance=args.toe_resonance, toe_resonance_per_subject=args.toe_resonance_per_subject,
        dense_mass=None if args.dense_mass is None else args.dense_mass != "diagonal",
        dense_population=None if args.dense_mass is None else args.dense_mass == "all",
        regularize_mass=args.regularize_mass,
        am_discrepancy=args.am_discrepancy,
        shear=args.shear,
    )


def register(subparsers) -> None:
    p = subparsers.add_parser("sample", help="hierarchical Bayesian calibration (NUTS)")
    _add_data_args(p, POSTURES + ("all",), "; all: one joint model of every posture, with posture effects")
    p.add_argument("--out", metavar="FILE", help="run file to write (default: run_<posture>.nc)")
    add_sampler_args(p)
    p.add_argument("--no-progress", action="store_true",
                   help="no chain progress, only the stages (default: a bar per chain on a terminal, else a line "
                        "per tenth of warm-up and sampling)")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="compile every program afresh, no persistent cache (default: cached in "
                        "${XDG_CACHE_HOME:-~/.cache}/bayesfoot/jax; also BAYESFOOT_NO_COMPILE_CACHE=1)")
    p.set_defaults(func=run_sample, watch_interrupts=True)

    f = subparsers.add_parser("fit", help="the thesis's bounded least-squares fit (baseline)")
    _add_data_args(f)
    f.add_argument("--residual-weighting", choices=("equal", "noise"), default="equal",
                   help="every residual alike (the thesis), or each area and the apparent mass by its estimated noise")
    f.set_defaults(func=run_fit)


def _load(args):
    from bayesfoot.data import default_cohort_path, load_measurements
    from bayesfoot.inference.run import file_sha256

    path = args.data or default_cohort_path()
    ds = load_measurements(path)
    return ds, str(path), file_sha256(path)


def remove_partial_writes(out: Path) -> None:
    """Delete this process's half-written temporary files of ``out`` (``bayesfoot.data.io.atomic_write`` names)."""
    for tmp in out.resolve().parent.glob(f".{out.name}.{os.getpid()}.*.tmp"):
        tmp.unlink(missing_ok=True)


def run_sample(args: argparse.Namespace) -> int:
    from bayesfoot._compile_cache import enable_compile_cache
    from bayesfoot.inference.sampling import configure_host_devices

    configure_host_devices(args.chains)  # must precede any JAX computation
    enable_compile_cache(args.no_compile_cache)
    from bayesfoot.inference import calibrate, write_run
    from bayesfoot.inference.progress import say, stage
    from bayesfoot.inference.summary import format_summary
    from bayesfoot.inference.verdict import stored_diagnostics

    cfg = run_config_from_args(args, args.posture, args.band)
    out = Path(args.out or f"run_{args.posture}.nc")
    if not out.resolve().parent.is_dir():
        from bayesfoot.errors import BayesfootError

        raise BayesfootError(f"--out {out}: directory {out.resolve().parent} does not exist")
    FORCED_EXIT_CLEANUPS.append(lambda: remove_partial_writes(out))
    ds, source, sha = _load(args)
    idata = calibrate(ds, cfg, source=source, data_sha256=sha, progress=not args.no_progress)
    diag = stored_diagnostics(idata)
    stage(say, f"writing {out}")
    write_run(idata, out)
    print(format_summary(idata, diag))
    print(f"wrote {out}")
    if not diag.ok:
        print(f"bayesfoot: convergence checks failed: {'; '.join(diag.failures)} (exit {EXIT_UNCONVERGED})",
              file=sys.stderr)
        return EXIT_UNCONVERGED
    return 0


def run_fit(args: argparse.Namespace) -> int:
    import numpy as np

    from bayesfoot.data.schema import is_synthetic
    from bayesfoot.inference.lsq import fit_lsq
    from bayesfoot.inference.observations import observations_from_dataset
    from bayesfoot.inference.run import LSQ_NOISE_PASSES
    from bayesfoot.models import get_model

    ds, source, _ = _load(args)
    m = get_model(args.model)
    obs = observations_from_dataset(ds, args.posture, tuple(args.band), m.outputs, source=source)
    if is_synthetic(ds):
        print("*** SYNTHETIC DATA ***")
    res = fit_lsq(obs, args.model, args.posture, bound_factor=args.prior_n,
                  use_apparent_mass=not args.no_apparent_mass,
                  noise_passes=LSQ_NOISE_PASSES if args.residual_weighting == "noise" else 0,
                  progress=lambda i, n, s: print(f"\rsubject {i}/{n} ({s})", end="", file=sys.stderr))
    print(file=sys.stderr)
    subj = np.array([f.theta for f in res.subjects])
    print(f"bounded least squares, bounds [V0/{args.prior_n:g}, {args.prior_n:g}*V0], model {m.name}, "
          f"posture {args.posture}, band {args.band[0]:g}-{args.band[1]:g} Hz, "
          + ("every residual weighted alike (the thesis)" if args.residual_weighting == "equal" else
             "each area and the apparent mass weighted by its estimated noise"))
    print(f"{'param':6s} {'V0':>11s} {'average fit':>12s} {'subj. mean':>12s} {'subj. SD':>11s}")
    v0 = np.exp(m.default_log_params(args.posture))
    for j, name in enumerate(m.param_names):
        vals = np.exp(subj[:, j])
        avg = np.exp(res.average.theta[j])
        print(f"{name:6s} {v0[j]:11.4g} {avg:12.4g} {vals.mean():12.4g} {vals.std(ddof=1):11.4g}")
    eps_sub = np.array([f.epsilon for f in res.subjects]).mean(axis=0)
    print("thesis error epsilon per area (average fit | mean of subject fits):")
    for a, e1, e2 in zip(m.outputs, res.average.epsilon, eps_sub):
        print(f"  {a:9s} {e1:.4f} | {e2:.4f}")
    if np.isfinite(res.average.epsilon_am):
        am_sub = np.mean([f.epsilon_am for f in res.subjects])
        print(f"  {'app.mass':9s} {res.average.epsilon_am:.4f} | {am_sub:.4f}")
    print(f"parameters on a bound in the average fit: {', '.join(res.average.at_bound) or 'none'}")
    return 0
