"""``bayesfoot sbc``: simulation-based calibration of the sampler + model on Dask (SYNTHETIC data)."""

from __future__ import annotations

import argparse
import sys

from bayesfoot.models import POSTURES


def register(subparsers) -> None:
    p = subparsers.add_parser("sbc", help="simulation-based calibration on Dask (synthetic replications)")
    p.add_argument("--replications", type=int, required=True, help="number of replications N")
    p.add_argument("--workers", type=int, default=1, help="embedded LocalCluster worker processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="use an existing Dask scheduler instead (tcp://host:port)")
    p.add_argument("--out", default="sbc_out", metavar="DIR",
                   help="output folder: replications/ checkpoints, summary, figures (default: sbc_out)")
    p.add_argument("--model", default="fas8")
    p.add_argument("--posture", default="backward", choices=POSTURES)
    p.add_argument("--subjects", type=int, default=3, help="simulated subjects per replication (default 3)")
    p.add_argument("--warmup", type=int, default=150)
    p.add_argument("--draws", type=int, default=200)
    p.add_argument("--rank-draws", type=int, default=49, help="L: thinned draws the truth is ranked among")
    p.add_argument("--max-tree-depth", type=int, default=8)
    p.add_argument("--dense-mass", action="store_true", help="dense mass blocks per subject, as `sample --dense-mass`")
    p.add_argument("--prior-n", type=float, default=2.0,
                   help="prior bound factor used to draw the truth AND to fit (default 2; `sample` uses 10)")
    p.add_argument("--tau-scale", type=float, default=0.2, help="HalfNormal scale of tau, generator and fit")
    p.add_argument("--sigma-scale", type=float, default=0.05, help="HalfNormal scale of the noise sds")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--alpha", type=float, default=0.05, help="test level of the uniformity verdicts")
    p.add_argument("--fit", choices=("model", "toy"), default="model",
                   help="model: the hierarchical fit (default); toy: conjugate normal (checks the machinery)")
    p.add_argument("--retries", type=int, default=2, help="retries of a replication whose worker or task failed")
    p.set_defaults(func=run_sbc_cmd)


def run_sbc_cmd(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bayesfoot.inference.sbc import SbcConfig, rank_table, run_sbc, summarise, write_summary
    from bayesfoot.reports.sbc_figure import plot_ecdf_differences, plot_rank_histograms

    if not 0 < args.alpha < 1:
        from bayesfoot.errors import BayesfootError

        raise BayesfootError(f"--alpha must lie in (0, 1), got {args.alpha:g}")
    cfg = SbcConfig(
        model=args.model, posture=args.posture, n_subjects=args.subjects, prior_n=args.prior_n,
        tau_scale=args.tau_scale, sigma_scale=args.sigma_scale, warmup=args.warmup, draws=args.draws,
        max_tree_depth=args.max_tree_depth, dense_mass=args.dense_mass, n_rank_draws=args.rank_draws,
        seed=args.seed, fit=args.fit,
    )
    out = Path(args.out)
    print("*** SYNTHETIC DATA: every replication is simulated from the prior ***")
    try:
        results = run_sbc(cfg, args.replications, out, workers=args.workers, scheduler=args.scheduler,
                          retries=args.retries)
    except KeyboardInterrupt:
        print(f"interrupted: finished replications are checkpointed in {out / 'replications'}; "
              "run the same command again to resume", file=sys.stderr)
        return 130
    summary = summarise(cfg, results, args.alpha)
    write_summary(out, summary)
    verdicts = summary["parameters"]
    ranks = {k: v for k, v in rank_table(results).items() if verdicts[k]["uniform"] is not None}
    plot_rank_histograms(ranks, cfg.n_rank_draws, str(out / "sbc_rank_histograms.png"), alpha=args.alpha,
                         verdicts=verdicts)
    plot_ecdf_differences(ranks, cfg.n_rank_draws, str(out / "sbc_ecdf_differences.png"), alpha=args.alpha,
                          verdicts=verdicts)
    print(f"{summary['replications']} replications ({summary['failed']} failed), ranks among L = "
          f"{cfg.n_rank_draws} draws; verdict = ECDF simultaneous test at alpha = {args.alpha:g}")
    print(f"{'parameter':20s} {'n':>4s} {'chi2 p':>7s} {'ECDF p':>7s}  verdict")
    word = {True: "uniform", False: "NON-UNIFORM", None: "too few ranks"}
    for name, v in verdicts.items():
        print(f"{name:20s} {v['n']:4d} {v['chi2_p']:7.3f} {v['ecdf_p']:7.3f}  {word[v['uniform']]}")
    n_tests = len(verdicts) - len(summary["too_few_ranks"])
    print(f"rejected at alpha: {len(summary['rejected'])} of {n_tests} "
          f"(about {summary['expected_false_rejections']:g} expected by chance); "
          f"rejected after Bonferroni: {', '.join(summary['rejected_bonferroni']) or 'none'}")
    print(f"wrote {out / 'sbc_summary.json'}, {out / 'sbc_rank_histograms.png'}, {out / 'sbc_ecdf_differences.png'}")
    return 0
