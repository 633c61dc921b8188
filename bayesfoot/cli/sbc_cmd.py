"""``bayesfoot sbc``: simulation-based calibration of the sampler + model on Dask (SYNTHETIC data)."""

from __future__ import annotations

import argparse
import sys

from bayesfoot.cli.defaults import DEFAULT_MODEL, MODELS, POSTURES


def register(subparsers) -> None:
    p = subparsers.add_parser("sbc", help="simulation-based calibration on Dask (synthetic replications)")
    p.add_argument("--replications", type=int, required=True, metavar="N", help="number of replications (required)")
    p.add_argument("--workers", type=int, default=1, metavar="N", help="embedded LocalCluster worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="use an existing Dask scheduler instead, tcp://host:port (default: an embedded cluster)")
    p.add_argument("--out", default="sbc_out", metavar="DIR",
                   help="output folder: replications/ checkpoints, summary, figures")
    p.add_argument("--model", default=DEFAULT_MODEL, metavar="NAME",
                   help=f"registered model: {' or '.join(sorted(MODELS, reverse=True))}")
    p.add_argument("--posture", default="backward", choices=POSTURES, help="posture of the simulated data")
    p.add_argument("--subjects", type=int, default=3, metavar="N", help="simulated subjects per replication")
    p.add_argument("--warmup", type=int, default=150, metavar="N", help="NUTS warm-up steps per replication")
    p.add_argument("--draws", type=int, default=200, metavar="N", help="NUTS draws per replication")
    p.add_argument("--rank-draws", type=int, default=49, metavar="L", help="thinned draws the truth is ranked among")
    p.add_argument("--max-tree-depth", type=int, default=8, metavar="D",
                   help="NUTS maximum tree depth: at most 2^D leapfrog steps per draw")
    p.add_argument("--dense-mass", action="store_true", help="dense mass blocks per subject, as sample's default")
    p.add_argument("--prior-n", type=float, default=2.0, metavar="N",
                   help="prior bound factor n, both to draw the truth and to fit (sample's default is 10)")
    p.add_argument("--tau-scale", type=float, default=0.2, metavar="S",
                   help="HalfNormal scale of tau [log units], generator and fit")
    p.add_argument("--sigma-scale", type=float, default=0.05, metavar="S",
                   help="HalfNormal scale of the noise sds, generator and fit")
    p.add_argument("--seed", type=int, default=0, help="random seed of the replications")
    p.add_argument("--alpha", type=float, default=0.05, help="test level of the uniformity verdicts")
    p.add_argument("--fit", choices=("model", "toy"), default="model",
                   help="model: the hierarchical fit; toy: a conjugate normal model (checks the machinery)")
    p.add_argument("--retries", type=int, default=2, metavar="N",
                   help="retries of a replication whose worker or task failed")
    p.set_defaults(func=run_sbc_cmd)


def run_sbc_cmd(args: argparse.Namespace) -> int:
    from pathlib import Path

    from bayesfoot._compile_cache import enable_compile_cache

    enable_compile_cache()  # before the first compilation; workers started here inherit it

    from bayesfoot.orchestration.sbc import rank_table, run_sbc, summarise, write_summary
    from bayesfoot.orchestration.sbc_config import SbcConfig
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
