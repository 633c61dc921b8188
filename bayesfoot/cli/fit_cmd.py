"""``bayesfoot fit``: the thesis's bounded least-squares fit, the baseline of ``bayesfoot sample``."""

from __future__ import annotations

import argparse
import sys

from bayesfoot.cli.defaults import DEFAULT_MODEL
from bayesfoot.cli.sample_cmd import add_data_args, load_data


def register(subparsers) -> None:
    f = subparsers.add_parser("fit", help="the thesis's bounded least-squares fit (baseline)")
    add_data_args(f)
    f.add_argument("--prior-n", type=float, default=10.0, metavar="N",
                   help="bounds [V0/n, n*V0]")
    f.add_argument("--no-apparent-mass", action="store_true", help="fit the transmissibility only")
    f.add_argument("--residual-weighting", choices=("equal", "noise"), default="equal", metavar="W",
                   help="equal (the thesis) or noise")
    f.set_defaults(func=run_fit)


def run_fit(args: argparse.Namespace) -> int:
    import numpy as np

    from bayesfoot.data.schema import is_synthetic
    from bayesfoot.inference.lsq import fit_lsq
    from bayesfoot.inference.observations import observations_from_dataset
    from bayesfoot.inference.start import LSQ_NOISE_PASSES
    from bayesfoot.models import get_model

    ds, source, _ = load_data(args)
    model = args.model or DEFAULT_MODEL
    band = tuple(args.band or (10.0, 100.0))
    m = get_model(model)
    obs = observations_from_dataset(ds, args.posture, band, m.outputs, source=source)
    if is_synthetic(ds):
        print("*** SYNTHETIC DATA ***")
    res = fit_lsq(obs, model, args.posture, bound_factor=args.prior_n,
                  use_apparent_mass=not args.no_apparent_mass,
                  noise_passes=LSQ_NOISE_PASSES if args.residual_weighting == "noise" else 0,
                  progress=lambda i, n, s: print(f"\rsubject {i}/{n} ({s})", end="", file=sys.stderr))
    print(file=sys.stderr)
    subj = np.array([f.theta for f in res.subjects])
    print(f"bounded least squares, bounds [V0/{args.prior_n:g}, {args.prior_n:g}*V0], model {m.name}, "
          f"posture {args.posture}, band {band[0]:g}-{band[1]:g} Hz, "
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
