"""``bayesfoot model ...``: inspect the physics models."""

from __future__ import annotations

import argparse

from bayesfoot.cli.defaults import COHORT_MASS_KG, DEFAULT_MODEL, MODELS, POSTURES


def register(subparsers) -> None:
    p = subparsers.add_parser("model", help="inspect the lumped foot-ankle models")
    sub = p.add_subparsers(dest="model_command", metavar="SUBCOMMAND", required=True)

    r = sub.add_parser("response", help="transmissibilities and apparent mass for the default parameters")
    r.add_argument("--model", default=DEFAULT_MODEL, metavar="NAME",
                   help=f"registered model: {' or '.join(sorted(MODELS, reverse=True))}")
    r.add_argument("--posture", default="neutral", choices=POSTURES, help="posture of the default parameters")
    r.add_argument("--body-mass", type=float, default=COHORT_MASS_KG, metavar="KG",
                   help=f"body mass M [kg] (default: {COHORT_MASS_KG:g}, the thesis cohort's mean)")
    r.add_argument("--fmin", type=float, default=10.0, help="lowest frequency [Hz]")
    r.add_argument("--fmax", type=float, default=160.0, help="highest frequency [Hz]")
    r.add_argument("--step", type=float, default=10.0, help="frequency step of the printed table [Hz]")
    r.add_argument("--plot", metavar="PNG",
                   help="also write a figure of |T|, phase and apparent mass here (default: none)")
    r.set_defaults(func=run_response)

    ls = sub.add_parser("list", help="registered models and their parameters")
    ls.set_defaults(func=run_list)


def run_list(args: argparse.Namespace) -> int:
    import numpy as np

    from bayesfoot.models import get_model, list_models

    for name in list_models():
        m = get_model(name)
        print(f"{name}: {m.spec.description}")
        k, c = m.default_params("neutral")
        for p, v in zip(m.parameters, np.concatenate([k, c])):
            print(f"  {p.name:5s} {p.alias:22s} {v:12.5g} {p.units:10s} {p.label}")
    return 0


def run_response(args: argparse.Namespace) -> int:
    import numpy as np

    from bayesfoot.errors import BayesfootError
    from bayesfoot.models import get_model, response

    if not (0 < args.fmin < args.fmax) or args.step <= 0:
        raise BayesfootError(f"need 0 < --fmin < --fmax and --step > 0, got {args.fmin}, {args.fmax}, {args.step}")
    m = get_model(args.model)
    theta = m.default_log_params(args.posture)
    freqs = np.arange(args.fmin, args.fmax + args.step / 2, args.step)
    t, am = response(m, theta, posture=args.posture, body_mass=args.body_mass, freqs=freqs)
    print(f"{m.name}, posture {args.posture}, body mass {args.body_mass:g} kg, default parameters "
          f"(thesis Table 17); |T| plate -> point, apparent mass normalised by M/2")
    header = "  f [Hz] " + "".join(f"{o:>10s}" for o in m.outputs) + "   |m|/(M/2)"
    print(header)
    for i, f in enumerate(freqs):
        print(f"{f:8.1f} " + "".join(f"{v:10.3f}" for v in np.abs(t[i])) + f"{abs(am[i]):12.4f}")
    if args.plot:
        from bayesfoot.reports.model_figure import plot_response

        fine = np.linspace(args.fmin, args.fmax, 400)
        t_fine, am_fine = response(m, theta, posture=args.posture, body_mass=args.body_mass, freqs=fine)
        plot_response(fine, t_fine, am_fine, m.outputs, title=f"{m.name}, {args.posture}", path=args.plot)
        print(f"wrote {args.plot}")
    return 0
