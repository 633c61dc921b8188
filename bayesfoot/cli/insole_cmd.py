"""``bayesfoot insole design``: posterior-based insole design; ``bayesfoot insole identify``: insole k, c."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bayesfoot.cli.defaults import CONTACT_AREA_CM2, FREQUENCY_WEIGHTINGS, MATERIALS, POSTURES
from bayesfoot.errors import BayesfootError


def register(subparsers) -> None:
    p = subparsers.add_parser("insole", help="design an insole from a posterior, or identify one from data")
    sub = p.add_subparsers(dest="insole_command", metavar="SUBCOMMAND", required=True)

    d = sub.add_parser("design", help="minimise posterior expected vibration at a target area over a band")
    d.add_argument("run", metavar="RUN.nc", help="run file written by 'bayesfoot sample'")
    d.add_argument("--target", default="toes", metavar="AREA", help="area to protect")
    d.add_argument("--band", nargs=2, type=float, default=(30.0, 40.0), metavar=("LOW", "HIGH"),
                   help="design band [Hz], inside the run's calibrated band")
    d.add_argument("--frequency-weighting", default="none", choices=FREQUENCY_WEIGHTINGS,
                   help="frequency weighting of the band metric: ISO 5349-1 Wh or ISO 2631-1 Wk")
    d.add_argument("--posture", choices=POSTURES, help="posture (default: the run's; required for a --posture all run)")
    d.add_argument("--model", metavar="NAME", help="fail unless the run file is from this model (default: any)")
    d.add_argument("--material", default="pu", choices=MATERIALS,
                   help="material class; direct: stiffness k and damping c per region")
    d.add_argument("--modulus", nargs=2, type=float, metavar=("MIN", "MAX"),
                   help="storage modulus range E' [MPa], a custom material (default: the class range)")
    d.add_argument("--loss-factor", nargs=2, type=float, metavar=("MIN", "MAX"),
                   help="loss factor range eta [-], a custom material (default: the class range)")
    d.add_argument("--per-region-material", action="store_true",
                   help="let E' and eta differ per region (default: one material, a thickness per region)")
    d.add_argument("--thickness", nargs=2, type=float, default=(2.0, 12.0), metavar=("MIN", "MAX"),
                   help="thickness bounds [mm]")
    d.add_argument("--max-compression", type=float, default=3.0, metavar="MM",
                   help="static compression limit under each region's share of body weight [mm]")
    d.add_argument("--max-strain", type=float, default=0.3, help="static strain limit [-]")
    d.add_argument("--risk-alpha", type=float, metavar="ALPHA",
                   help="also require P(|T_target| > 1 somewhere in the band) <= ALPHA (default: no such limit)")
    d.add_argument("--area", nargs=3, type=float, metavar=("HEEL", "FOREFOOT", "TOES"),
                   help="contact areas [cm^2] (default: assumed "
                        f"{' '.join(f'{a:g}' for a in CONTACT_AREA_CM2)}; docs/insole.md)")
    d.add_argument("--draws", type=int, default=128, metavar="N", help="posterior new-subject draws for the optimiser")
    d.add_argument("--eval-draws", type=int, default=400, metavar="N",
                   help="independent posterior draws for the reported numbers")
    d.add_argument("--tradeoff", type=int, default=5, metavar="N",
                   help="thickness caps in the trade-off figure; 0: none")
    d.add_argument("--seed", type=int, default=0, help="random seed of the posterior draws and the optimiser")
    d.add_argument("--out", metavar="DIR", help="output folder (default: insole_<run name>)")
    d.add_argument("--no-figures", action="store_true", help="write no figures (default: write them)")
    _add_accept_flag(d, "design from it")
    d.set_defaults(func=run_design)

    i = sub.add_parser("identify", help="posterior of an insole's k, c per region from measurements with it")
    i.add_argument("data", metavar="DATA.nc", help="measurement file taken with the insole")
    i.add_argument("--barefoot", required=True, metavar="RUN.nc",
                   help="barefoot run file, the foot posterior (required)")
    i.add_argument("--posture", choices=POSTURES, help="posture (default: the run's; required for a --posture all run)")
    i.add_argument("--band", nargs=2, type=float, metavar=("LOW", "HIGH"), help="band [Hz] (default: the run's)")
    i.add_argument("--foot", default="auto", choices=("auto", "subject", "population"),
                   help="foot draws: the subject's own posterior or new subjects; auto: own when the subjects match")
    i.add_argument("--foot-draws", type=int, default=12, metavar="N", help="fixed foot posterior draws in the mixture")
    i.add_argument("--warmup", type=int, default=200, metavar="N", help="NUTS warm-up steps per foot draw")
    i.add_argument("--draws", type=int, default=200, metavar="N", help="NUTS draws per foot draw")
    i.add_argument("--seed", type=int, default=0, help="random seed of the foot draws and NUTS")
    i.add_argument("--out", metavar="FILE", help="posterior file (default: insole_<data name>.nc)")
    i.add_argument("--no-progress", action="store_true", help="no progress bar (default: shown)")
    _add_accept_flag(i, "identify from it")
    i.set_defaults(func=run_identify)


def _add_accept_flag(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--accept-failed-run", action="store_true",
                   help=f"{what} even if it failed its convergence checks (the stored diagnostics); every output "
                        "then says so (default: refuse such a run)")


def _convergence_banner(run) -> None:
    """Print what the outputs record of a run that failed its checks (accepted with --accept-failed-run)."""
    if run.failed_checks:
        print(f"!!! {run.convergence_note}; used because of --accept-failed-run: do not rely on the results")
    elif run.diagnostics is None:
        print(f"note: {run.convergence_note}")


def _fmt_pct(a) -> str:
    return (f"{a.area:9s} {a.barefoot_median:9.3f} {a.insole_median:9.3f} {a.reduction_median_pct:8.1f} "
            f"[{a.reduction_q05_pct:6.1f}, {a.reduction_q95_pct:6.1f}] {a.p_helps:8.2f}")


def modulus_range_pa(modulus_mpa: list[float] | None) -> tuple[float, float] | None:
    """--modulus MIN MAX [MPa] as a range in Pa; a BayesfootError in MPa when it is not a positive, ordered pair."""
    if modulus_mpa is None:
        return None
    lo, hi = modulus_mpa
    if not all(0 < v < float("inf") for v in (lo, hi)):
        raise BayesfootError(f"--modulus must be positive and finite [MPa], got {lo:g} {hi:g}")
    if lo > hi:
        raise BayesfootError(f"--modulus must satisfy MIN <= MAX [MPa], got {lo:g} > {hi:g}")
    return (1e6 * lo, 1e6 * hi)


def run_design(args: argparse.Namespace) -> int:
    import numpy as np

    from bayesfoot.design import DesignConfig, design_insole, thickness_tradeoff, write_design
    from bayesfoot.design.materials import CONTACT_AREA_M2

    area = tuple((np.asarray(args.area) * 1e-4).tolist()) if args.area else tuple(CONTACT_AREA_M2.tolist())
    cfg = DesignConfig(
        target=args.target, band_hz=tuple(args.band), weighting=args.frequency_weighting, material=args.material,
        per_region_material=args.per_region_material, thickness_mm=tuple(args.thickness),
        max_compression_mm=args.max_compression, max_strain=args.max_strain, risk_alpha=args.risk_alpha,
        n_draws=args.draws, n_eval=args.eval_draws, seed=args.seed, area_m2=area,
        modulus_range_pa=modulus_range_pa(args.modulus),
        loss_factor_range=tuple(args.loss_factor) if args.loss_factor else None,
    )
    log = lambda s: print(s, file=sys.stderr)  # noqa: E731
    from bayesfoot._compile_cache import enable_compile_cache

    enable_compile_cache()
    res = design_insole(args.run, cfg, posture=args.posture, expect_model=args.model, log=log,
                        accept_failed_run=args.accept_failed_run)
    _convergence_banner(res.run)
    rows = None
    if args.tradeoff > 0 and cfg.material != "direct":
        caps = np.linspace(cfg.thickness_mm[0], cfg.thickness_mm[1], args.tradeoff + 1)[1:]
        rows = thickness_tradeoff(res, caps, log=log)
    out = Path(args.out or f"insole_{Path(args.run).stem}")
    paths = write_design(res, out, rows, figures=not args.no_figures)
    if res.run.synthetic:
        print("*** SYNTHETIC: the run file was fitted to synthetic data ***")
    d = res.design
    print(f"insole design for {cfg.target}, {cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz, weighting {cfg.weighting}, "
          f"model {res.run.model}, posture {res.run.posture}, material {cfg.material}")
    print(f"{'region':9s} {'k [N/m]':>10s} {'c [Ns/m]':>9s} {'eta':>6s} {'E [MPa]':>8s} {'h [mm]':>7s} "
          f"{'compr. [mm]':>11s} {'strain':>7s}")
    for r in range(3):
        e = f"{d['storage_modulus_MPa'][r]:8.3f}" if "storage_modulus_MPa" in d else f"{'-':>8s}"
        h = f"{d['thickness_mm'][r]:7.2f}" if "thickness_mm" in d else f"{'-':>7s}"
        s = f"{res.strain[r]:7.3f}" if res.strain is not None else f"{'-':>7s}"
        print(f"{['heel', 'forefoot', 'toes'][r]:9s} {d['k_N_per_m'][r]:10.4g} {d['c_Ns_per_m'][r]:9.3g} "
              f"{d['eta'][r]:6.3f} {e} {h} {res.compression_mm[r]:11.3f} {s}")
    print(f"expected band r.m.s. |T_{cfg.target}| over new subjects: barefoot {res.objective_barefoot:.4f}, "
          f"insole {res.objective_insole:.4f} ({cfg.n_eval} independent posterior draws)")
    print(f"P(|T_{cfg.target}| > 1 somewhere in the band): barefoot {res.p_exceed_barefoot:.2f}, "
          f"insole {res.p_exceed_insole:.2f}")
    print(f"{'area':9s} {'barefoot':>9s} {'insole':>9s} {'red. %':>8s} {'90% interval':>16s} {'P(helps)':>8s}")
    for a in res.areas:
        print(_fmt_pct(a))
    for p in paths:
        print(f"wrote {p}")
    return 0


def run_identify(args: argparse.Namespace) -> int:

    from bayesfoot.data import load_measurements
    from bayesfoot.design.identify import IdentifyConfig, identify_insole, insole_summary
    from bayesfoot.design.population import load_run_posterior
    from bayesfoot.inference.run_file import write_run

    out = Path(args.out or f"insole_{Path(args.data).stem}.nc")
    if not out.resolve().parent.is_dir():
        raise BayesfootError(f"--out {out}: directory {out.resolve().parent} does not exist")
    run = load_run_posterior(args.barefoot, args.posture, accept_failed_run=args.accept_failed_run)
    from bayesfoot._compile_cache import enable_compile_cache

    enable_compile_cache()
    _convergence_banner(run)
    ds = load_measurements(args.data)
    cfg = IdentifyConfig(band_hz=tuple(args.band) if args.band else None, n_foot_draws=args.foot_draws,
                         foot=args.foot, warmup=args.warmup, draws=args.draws, seed=args.seed)
    idata = identify_insole(ds, run, cfg, source=args.data, progress=not args.no_progress,
                            log=lambda s: print(s, file=sys.stderr))
    write_run(idata, out)
    if idata.posterior.attrs["synthetic"]:
        print("*** SYNTHETIC: data or barefoot run file is synthetic ***")
    print(f"insole k, c per region (median and 90 % interval); foot posterior fixed from {args.barefoot} "
          f"({idata.posterior.attrs['foot_mode']} draws)")
    for r in insole_summary(idata):
        print(f"  {r['region']:9s} k {r['k_median']:10.4g} [{r['k_q05']:10.4g}, {r['k_q95']:10.4g}] N/m   "
              f"c {r['c_median']:9.4g} [{r['c_q05']:9.4g}, {r['c_q95']:9.4g}] N·s/m")
    share_k = idata.constant_data["foot_share_log_k"].values
    share_c = idata.constant_data["foot_share_log_c"].values
    print("share of posterior variance from the foot posterior (log k | log c): "
          + ", ".join(f"{r} {a:.2f} | {b:.2f}" for r, a, b in zip(("heel", "forefoot", "toes"), share_k, share_c)))
    div = int(idata.sample_stats["diverging"].values.sum())
    print(f"divergences: {div}")
    print(f"wrote {out}")
    return 0
