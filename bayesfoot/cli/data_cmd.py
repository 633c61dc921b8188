"""``bayesfoot data``: simulate the synthetic cohort, describe a file, import CSV tables."""

from __future__ import annotations

import argparse


def _simulate(args: argparse.Namespace) -> int:
    from bayesfoot.data import simulate_cohort, write_truth
    from bayesfoot.data.io import save_measurements
    from bayesfoot.data.synthetic import CohortConfig

    config = CohortConfig(seed=args.seed, n_subjects=args.subjects)
    ds = simulate_cohort(config=config)
    path = save_measurements(ds, args.out)
    print(f"wrote {path}: SYNTHETIC cohort, seed {args.seed}, {ds.sizes['subject']} subjects, "
          f"{ds.sizes['posture']} postures, {ds.sizes['location']} markers")
    if args.truth:
        write_truth(ds, args.truth)
        print(f"wrote {args.truth}: ground truth (JSON)")
    return 0


def _info(args: argparse.Namespace) -> int:
    from bayesfoot.data import describe, load_measurements

    print(describe(load_measurements(args.file), path=args.file))
    return 0


def _import(args: argparse.Namespace) -> int:
    from bayesfoot.data import import_csv, save_measurements

    ds = import_csv(args.transmissibility, args.subjects, args.apparent_mass, title=args.title,
                    source=args.source)
    path = save_measurements(ds, args.out)
    print(f"wrote {path}: {ds.sizes['subject']} subjects, {ds.sizes['posture']} postures, "
          f"{ds.sizes['location']} locations, {ds.sizes['frequency']} frequencies")
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from err
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``data`` command group."""
    from bayesfoot.data.synthetic import DEFAULT_SEED, N_SUBJECTS

    parser = subparsers.add_parser("data", help="measurement files: simulate, info, import",
                                   description="Measurement datasets (docs/data.md).")
    sub = parser.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    sim = sub.add_parser("simulate", help="write the SYNTHETIC reference cohort",
                         description="Simulate the synthetic reference cohort (docs/data.md); "
                         "the same seed gives a byte-identical file.")
    sim.add_argument("--seed", type=int, default=DEFAULT_SEED,
                     help=f"random seed (default {DEFAULT_SEED}, the shipped cohort)")
    sim.add_argument("--out", default="synthetic_cohort.nc",
                     help="output NetCDF file (default synthetic_cohort.nc)")
    sim.add_argument("--subjects", type=_positive_int, default=N_SUBJECTS,
                     help=f"number of subjects (default {N_SUBJECTS}; anthropometry mean and SD "
                     "match the published cohort only when at least 2)")
    sim.add_argument("--truth", default=None, help="also write the ground truth as JSON here")
    sim.set_defaults(func=_simulate)

    info = sub.add_parser("info", help="describe a measurement file",
                          description="Print what a measurement file holds and whether it is "
                          "synthetic.")
    info.add_argument("file", help="NetCDF measurement file")
    info.set_defaults(func=_info)

    imp = sub.add_parser("import", help="build a measurement file from CSV tables",
                         description="Import transmissibility (and apparent mass) CSV tables "
                         "and a subjects table into the schema (docs/data.md).")
    imp.add_argument("--transmissibility", "-t", required=True,
                     help="CSV: subject, posture, marker, frequency_hz, magnitude+phase_deg or "
                     "real+imag, coherence")
    imp.add_argument("--subjects", "-s", required=True,
                     help="CSV: subject, body_mass_kg[, height_cm, foot_length_cm, age_years, sex]")
    imp.add_argument("--apparent-mass", "-a", default=None,
                     help="optional CSV: [subject,] posture, frequency_hz, magnitude+phase_deg or "
                     "real+imag (normalised by M/2)")
    imp.add_argument("--out", "-o", required=True, help="output NetCDF file")
    imp.add_argument("--title", default="", help="title attribute")
    imp.add_argument("--source", default="", help="source attribute (lab, study, date)")
    imp.set_defaults(func=_import)

