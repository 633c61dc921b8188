"""``bayesfoot sample``: hierarchical Bayesian calibration with NUTS; ``bayesfoot fit``: the LSQ baseline."""

from __future__ import annotations

import argparse
import sys

from bayesfoot.inference.config import INFORMED_THRESHOLD, PRECISIONS
from bayesfoot.models import POSTURES


def _add_data_args(p: argparse.ArgumentParser, postures: tuple[str, ...] = POSTURES, help_all: str = "") -> None:
    p.add_argument("--data", metavar="FILE", help="measurement NetCDF (default: the bundled SYNTHETIC cohort)")
    p.add_argument("--posture", default="backward", choices=postures,
                   help="posture to fit (default: backward)" + (help_all if "all" in postures else ""))
    p.add_argument("--band", nargs=2, type=float, default=(10.0, 100.0), metavar=("LOW", "HIGH"),
                   help="transmissibility band [Hz] (default: 10 100, as in the thesis)")
    add_model_args(p)


def add_model_args(p: argparse.ArgumentParser) -> None:
    """--model, --prior-n, --no-apparent-mass (``sample``, ``fit``, ``batch``)."""
    p.add_argument("--model", default="fas8", help="registered model (default: fas8)")
    p.add_argument("--prior-n", type=float, default=10.0,
                   help="bound factor n: the prior's central 95%% interval is [V0/n, n*V0] (default: 10)")
    p.add_argument("--no-apparent-mass", action="store_true", help="fit the transmissibility only")


def add_sampler_args(p: argparse.ArgumentParser) -> None:
    """Likelihood, random-effect and NUTS options of a posterior run (``sample`` and ``batch``)."""
    p.add_argument("--posture-effect-scale", type=float, default=0.5,
                   help="--posture all: prior sd of a posture's log-change vs neutral (default: 0.5)")
    p.add_argument("--posture-deviation", action=argparse.BooleanOptionalAction, default=None,
                   help="--posture all: let each subject's values deviate per posture from its shared effect "
                        "(sd omega per parameter, learned); --no-posture-deviation makes every subject change "
                        "exactly as the population does (default: on for --posture all; BENCHMARKS.md section 2b)")
    p.add_argument("--chains", type=int, default=4)
    p.add_argument("--warmup", type=int, default=500)
    p.add_argument("--draws", type=int, default=None,
                   help="draws per chain after the warm-up (default 500; 1000 for --posture all, whose slowest "
                        "pooled parameter needs them for a bulk ESS of 400)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frequency-stride", type=int, default=None, metavar="N",
                   help="fit every N-th transmissibility frequency of the band (default 2: a Hann-window Welch "
                        "estimate's errors at neighbouring bins are correlated, 0.45 on the synthetic cohort). The "
                        "summary prints the residuals' correlation between neighbouring fitted frequencies")
    p.add_argument("--no-frf-correction", action="store_true",
                   help="compare the data with the model's FRF itself, not with what the H1 estimator measures of "
                        "it (the default where the data give the estimator's kernel moments: the synthetic "
                        "cohort, or frf_moment variables)")
    p.add_argument("--noise-scale", choices=("absolute", "relative"), default="absolute",
                   help="the transmissibility noise's sd per area: one value for the whole band (absolute, the "
                        "default) or a fraction of each datum's gain |T| (relative: an H1 estimate's error grows "
                        "with the response; on the synthetic cohort it follows |T| while |T| falls fourfold, yet "
                        "the posterior was the same within a few percent: BENCHMARKS.md section 2)")
    p.add_argument("--likelihood", choices=("normal", "student"), default="normal",
                   help="residual distribution (student: Student-t with 4 d.o.f., robust to outliers)")
    p.add_argument("--coherence-weighting", action="store_true", help="weight residuals by gamma^2/(1-gamma^2)")
    p.add_argument("--mass-covariate", action="store_true", help="add a body-mass effect on every log-parameter")
    p.add_argument("--target-accept", type=float, default=None,
                   help="NUTS target acceptance probability (default for one posture 0.7 in float32, 0.75 in "
                        "float64; 0.85 for --posture all)")
    p.add_argument("--max-tree-depth", type=int, default=8)
    p.add_argument("--mass-regularization", dest="regularize_mass", action=argparse.BooleanOptionalAction,
                   default=None,
                   help="shrink the warm-up's covariance estimate towards 1e-3 I, as NumPyro and Stan do. Default "
                        "off for one posture's default dense subject blocks in float64 with --warmup 300 or more, "
                        "else on. Without it, on the bundled synthetic cohort, the leapfrog step grew threefold and "
                        "the steps per draw halved, with the same posterior (with --dense-mass it needs --precision "
                        "float64; BENCHMARKS.md section 5)")
    p.add_argument("--random-effects", choices=("informed", "all"), default="informed",
                   help="subject random effects on the parameters the data inform (default) or on all")
    p.add_argument("--informed-threshold", type=float, default=INFORMED_THRESHOLD,
                   help="a parameter gets subject random effects when the median least-squares Laplace sd of a "
                        f"subject's log-value is below this (default: {INFORMED_THRESHOLD:g})")
    p.add_argument("--pool-threshold", type=float, default=None,
                   help="with --random-effects all: pool the parameters whose median least-squares Laplace sd is "
                        "at or above this (those no subject's data resolve; default: none pooled)")
    p.add_argument("--tau-scale-uninformed", type=float, default=None,
                   help="with --random-effects all: HalfNormal scale of tau for the parameters the data do not "
                        "inform (default: the same 0.5 as the others)")
    p.add_argument("--discrepancy", choices=("none", "gain", "ar1"), default="none",
                   help="gain: integrate out a complex gain/phase error and its drift per subject and area; "
                        "ar1: residuals correlated over frequency (lag-one correlation per area)")
    p.add_argument("--exclude-areas", nargs="+", default=(), metavar="AREA",
                   help="areas left out of the likelihood but still predicted (e.g. toes: their soft-tissue "
                        "resonance is not in fas8)")
    p.add_argument("--toe-resonance", action=argparse.BooleanOptionalAction, default=None,
                   help="multiply the toes' response by a soft-tissue resonance (population f_r and damping, "
                        "prior from the thesis's 93-147 Hz toe peaks). Default on, unless --exclude-areas toes or "
                        "--posture all --no-posture-deviation")
    p.add_argument("--toe-resonance-per-subject", action=argparse.BooleanOptionalAction, default=None,
                   help="give each subject its own toe f_r and damping (in each posture, for --posture all), "
                        "log-normal about the population's (default on with the toe resonance: with one factor for "
                        "the cohort the toes' misfit biased the pooled k_g; BENCHMARKS.md section 2)")
    p.add_argument("--am-discrepancy", action=argparse.BooleanOptionalAction, default=None,
                   help="multiply the model's apparent mass by a smooth complex factor 1 + delta(f) shared by the "
                        "subjects of a posture (cubic splines, prior sd 0.25), for a body model that cannot fit the "
                        "measured apparent mass. Default on, unless --no-apparent-mass, or --posture all with "
                        "--no-posture-deviation. --no-toe-resonance "
                        "--no-am-discrepancy is the thesis's likelihood")
    p.add_argument("--am-discrepancy-subject", action="store_true",
                   help="give each subject's apparent mass a smooth discrepancy of its own too (10 splines, "
                        "integrated out, its spread learned), where the data have each subject's apparent mass; "
                        "one posture, with --am-discrepancy. On the synthetic cohort the subjects' apparent masses "
                        "come from body parameters of their own and pull the body chain's (a, h) off their truth; "
                        "this experimental option removed part of that pull at 1.7 times the wall time, and on a "
                        "second cohort did not converge (BENCHMARKS.md section 2)")
    p.add_argument("--shear", action=argparse.BooleanOptionalAction, default=None,
                   help="sample the subjects' parameters in coordinates that follow their trade-off with the pooled "
                        "ones (with --random-effects all: with their own uninformed ones; slopes from the posterior "
                        "mode's Hessian; the same model; with --posture all each subject's values in every posture "
                        "follow every posture's pooled ones, in units scaled to their sd at the mode). Default on, for "
                        "--posture all with its posture deviations (not with --no-posture-deviation): without it a "
                        "pooled parameter can mix slowly or diverge, and the joint model with the toe factor hit the "
                        "maximum tree depth at every draw")
    p.add_argument("--dense-mass", nargs="?", const="all", choices=("all", "subjects", "diagonal"), default=None,
                   help="dense mass blocks per subject and (all, the value without one) over the population sites, "
                        "or (subjects) per subject only, the population sites diagonal, or (diagonal) none; started "
                        "from the least-squares information (default: subjects in float64, diagonal in float32)")
    p.add_argument("--precision", choices=PRECISIONS, default=None,
                   help="arithmetic of the NUTS run (default float64). float32 (with a diagonal mass matrix: dense "
                        "blocks diverge in it) samples in a process of its own, about twice as fast per "
                        "gradient; the start, the derived quantities, the log-likelihood and the predictive stay "
                        "float64, and the run fails its checks where float32 moved a draw's log-likelihood by over "
                        "1 nat (BENCHMARKS.md section 5)")
    p.add_argument("--init", choices=("lsq", "prior"), default="lsq",
                   help="start chains from per-subject least squares (default) or the prior centre")
    p.add_argument("--lsq-weighting", choices=("noise", "equal"), default=None,
                   help="weighting of the least-squares start: each area and the apparent mass by its estimated "
                        "noise, as the likelihood (default), or every residual alike, as the thesis")
    p.add_argument("--predictive-draws", type=int, default=200, help="thinned draws kept for predictions")


def run_config_from_args(args: argparse.Namespace, posture: str, band_hz: tuple[float, float]):
    """The RunConfig of the options added by :func:`add_model_args` and :func:`add_sampler_args`."""
    from bayesfoot.inference import RunConfig

    return RunConfig(
        model=args.model, posture=posture, band_hz=tuple(band_hz), frequency_stride=args.frequency_stride,
        frf_correction=not args.no_frf_correction,
        noise_scale=args.noise_scale,
        prior_n=args.prior_n,
        likelihood=args.likelihood, coherence_weighting=args.coherence_weighting,
        mass_covariate=args.mass_covariate, use_apparent_mass=not args.no_apparent_mass,
        chains=args.chains, warmup=args.warmup, draws=args.draws, seed=args.seed,
        target_accept=args.target_accept, max_tree_depth=args.max_tree_depth,
        predictive_draws=args.predictive_draws, init=args.init, lsq_weighting=args.lsq_weighting,
        random_effects=args.random_effects,
        informed_threshold=args.informed_threshold, pool_threshold=args.pool_threshold,
        discrepancy=args.discrepancy, posture_effect_scale=args.posture_effect_scale,
        posture_deviation=args.posture_deviation,
        tau_scale_uninformed=args.tau_scale_uninformed, exclude_areas=tuple(args.exclude_areas),
        toe_resonance=args.toe_resonance, toe_resonance_per_subject=args.toe_resonance_per_subject,
        dense_mass=None if args.dense_mass is None else args.dense_mass != "diagonal",
        dense_population=None if args.dense_mass is None else args.dense_mass == "all",
        regularize_mass=args.regularize_mass,
        am_discrepancy=args.am_discrepancy, am_discrepancy_subject=args.am_discrepancy_subject,
        shear=args.shear, precision=args.precision,
    )


def register(subparsers) -> None:
    p = subparsers.add_parser("sample", help="hierarchical Bayesian calibration (NUTS)")
    _add_data_args(p, POSTURES + ("all",), "; all: one joint model of every posture with posture effects on mu")
    p.add_argument("--out", metavar="FILE", help="run file to write (default: run_<posture>.nc)")
    add_sampler_args(p)
    p.add_argument("--strict", action="store_true", help="exit 3 when convergence checks fail")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_sample)

    f = subparsers.add_parser("fit", help="the thesis's bounded least-squares fit (baseline)")
    _add_data_args(f)
    f.add_argument("--weighting", choices=("equal", "noise"), default="equal",
                   help="every residual alike, as the thesis (default), or each area and the apparent mass by its "
                        "estimated noise, as the start of 'bayesfoot sample'")
    f.set_defaults(func=run_fit)


def _load(args):
    from bayesfoot.data import default_cohort_path, load_measurements
    from bayesfoot.inference.run import file_sha256

    path = args.data or default_cohort_path()
    ds = load_measurements(path)
    return ds, str(path), file_sha256(path)


def run_sample(args: argparse.Namespace) -> int:
    from bayesfoot.inference.sampling import configure_host_devices

    configure_host_devices(args.chains)  # must precede any JAX computation
    from pathlib import Path

    from bayesfoot.inference import calibrate, diagnose, write_run
    from bayesfoot.inference.summary import format_summary

    cfg = run_config_from_args(args, args.posture, args.band)
    out = Path(args.out or f"run_{args.posture}.nc")
    if not out.resolve().parent.is_dir():
        from bayesfoot.errors import BayesfootError

        raise BayesfootError(f"--out {out}: directory {out.resolve().parent} does not exist")
    ds, source, sha = _load(args)
    idata = calibrate(ds, cfg, source=source, data_sha256=sha, progress=not args.no_progress)
    diag = diagnose(idata, cfg)
    for group in idata.groups():
        idata[group].attrs["diagnostics"] = str(diag._asdict())
    write_run(idata, out)
    print(format_summary(idata, diag))
    print(f"wrote {out}")
    if args.strict and not diag.ok:
        print("bayesfoot: convergence checks failed (--strict)", file=sys.stderr)
        return 3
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
                  noise_passes=LSQ_NOISE_PASSES if args.weighting == "noise" else 0,
                  progress=lambda i, n, s: print(f"\rsubject {i}/{n} ({s})", end="", file=sys.stderr))
    print(file=sys.stderr)
    subj = np.array([f.theta for f in res.subjects])
    print(f"bounded least squares, bounds [V0/{args.prior_n:g}, {args.prior_n:g}*V0], model {m.name}, "
          f"posture {args.posture}, band {args.band[0]:g}-{args.band[1]:g} Hz, "
          + ("every residual weighted alike (the thesis)" if args.weighting == "equal" else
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
