"""``bayesfoot data``: simulate the synthetic cohort, describe a file, import TDMS/UFF58 files or CSV tables."""

from __future__ import annotations

import argparse

from bayesfoot.cli.defaults import SYNTHETIC_SEED, SYNTHETIC_SUBJECTS


def _simulate(args: argparse.Namespace) -> int:
    from bayesfoot.data import simulate_cohort, write_truth
    from bayesfoot.data.cohort_config import CohortConfig
    from bayesfoot.data.io import save_measurements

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
    if args.files:
        return _import_lab(args)
    from bayesfoot.data import import_csv, save_measurements
    from bayesfoot.errors import BayesfootError

    if args.map or not (args.transmissibility and args.subjects):
        raise BayesfootError("data import: give FILE ... --map MAP.toml (TDMS or UFF58), or --transmissibility "
                             "and --subjects (CSV tables)")
    ds = import_csv(args.transmissibility, args.subjects, args.apparent_mass, title=args.title,
                    source=args.source)
    path = save_measurements(ds, args.out)
    print(f"wrote {path}: {ds.sizes['subject']} subjects, {ds.sizes['posture']} postures, "
          f"{ds.sizes['location']} locations, {ds.sizes['frequency']} frequencies")
    return 0


def _import_lab(args: argparse.Namespace) -> int:
    from bayesfoot.data import import_lab_files, save_measurements
    from bayesfoot.errors import BayesfootError

    if not args.map or args.transmissibility or args.subjects or args.apparent_mass:
        raise BayesfootError("data import: FILE ... needs --map MAP.toml and no CSV tables "
                             "(--transmissibility/--subjects/--apparent-mass)")
    ds, fmt, lines = import_lab_files(args.files, args.map, title=args.title, source=args.source)
    path = save_measurements(ds, args.out)
    for line in lines:
        print(line)
    am = ", apparent mass" if "apparent_mass_re" in ds else ""
    synthetic = " SYNTHETIC (the map says so)," if ds.attrs.get("synthetic") == 1 else ""
    print(f"wrote {path}:{synthetic} {fmt}, {ds.sizes['subject']} subjects, {ds.sizes['posture']} postures, "
          f"{ds.sizes['location']} locations, {ds.sizes['frequency']} frequencies{am}")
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
    parser = subparsers.add_parser("data", help="measurement files: simulate, info, import",
                                   description="Measurement datasets (docs/data.md).")
    sub = parser.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    sim = sub.add_parser("simulate", help="write the SYNTHETIC reference cohort",
                         description="Simulate the synthetic reference cohort (docs/data.md); "
                         "the same seed gives a byte-identical file.")
    sim.add_argument("--seed", type=int, default=SYNTHETIC_SEED,
                     help=f"random seed (default: {SYNTHETIC_SEED}, the shipped cohort)")
    sim.add_argument("--out", default="synthetic_cohort.nc", metavar="FILE", help="output NetCDF file")
    sim.add_argument("--subjects", type=_positive_int, default=SYNTHETIC_SUBJECTS, metavar="N",
                     help="number of simulated subjects (the cohort's anthropometry needs at least 2)")
    sim.add_argument("--truth", default=None, metavar="FILE",
                     help="also write the ground truth as JSON here (default: not written)")
    sim.set_defaults(func=_simulate)

    info = sub.add_parser("info", help="describe a measurement file",
                          description="Print what a measurement file holds and whether it is "
                          "synthetic.")
    info.add_argument("file", help="NetCDF measurement file")
    info.set_defaults(func=_info)

    imp = sub.add_parser("import", help="build a measurement file from a lab's files or CSV tables",
                         description="Import a lab's LabVIEW TDMS time series or UFF58 FRFs through a channel "
                         "map (FILE ... --map MAP.toml; the format is read from the content), or "
                         "transmissibility (and apparent mass) CSV tables and a subjects table "
                         "(-t/-s/-a), into the schema (docs/data.md).")
    imp.add_argument("files", nargs="*", metavar="FILE", help="TDMS or UFF58 files (one format per import)")
    imp.add_argument("--map", "-m", default=None, metavar="MAP.toml",
                     help="channel map of the FILEs: channels -> subject, posture, marker, quantity; body masses "
                     "(default: none)")
    imp.add_argument("--transmissibility", "-t", default=None, metavar="CSV",
                     help="table: subject, posture, marker, frequency_hz, magnitude+phase_deg or real+imag, "
                     "coherence (default: none)")
    imp.add_argument("--subjects", "-s", default=None, metavar="CSV",
                     help="table: subject, body_mass_kg[, height_cm, foot_length_cm, age_years, sex] (default: none)")
    imp.add_argument("--apparent-mass", "-a", default=None, metavar="CSV",
                     help="table: [subject,] posture, frequency_hz, magnitude+phase_deg or real+imag, normalised by "
                     "M/2 (default: none)")
    imp.add_argument("--out", "-o", required=True, metavar="FILE", help="output NetCDF file (required)")
    imp.add_argument("--title", default="", help="title attribute (default: empty)")
    imp.add_argument("--source", default="", help="source attribute: lab, study, date (default: empty)")
    imp.set_defaults(func=_import)

