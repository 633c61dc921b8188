"""``bayesfoot frf``: H1 transmissibility and coherence from raw time series."""

from __future__ import annotations

import argparse
from pathlib import Path

from bayesfoot.cli.defaults import WELCH_OVERLAP
from bayesfoot.errors import BayesfootError


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from bayesfoot.data import save_measurements
    from bayesfoot.data.importers import read_csv, read_subjects_csv
    from bayesfoot.data.timeseries import frf_measurements, read_recording

    if args.fmax <= args.fmin or args.df <= 0:
        raise BayesfootError(f"frequency grid: need fmin < fmax and df > 0, got "
                             f"{args.fmin}, {args.fmax}, {args.df}")
    freqs = np.round(np.arange(args.fmin, args.fmax + args.df / 2, args.df), 9)
    if args.manifest:
        if args.files or args.subject or args.posture:
            raise BayesfootError("give either --manifest or FILE with --subject/--posture")
        table = read_csv(args.manifest, ("file", "subject", "posture"))
        base = Path(args.manifest).parent
        items = [(base / f, s, p) for f, s, p in zip(table["file"], table["subject"],
                                                     table["posture"], strict=True)]
    else:
        if len(args.files) != 1 or not args.subject or not args.posture:
            raise BayesfootError("give one time-series FILE with --subject and --posture, or "
                                 "--manifest")
        items = [(args.files[0], args.subject, args.posture)]
    if args.subjects:
        subjects = read_subjects_csv(args.subjects)
    elif args.body_mass is not None and not args.manifest:
        subjects = {args.subject: {"body_mass_kg": args.body_mass, "sex": ""}}
        subjects[args.subject].update(height_cm=np.nan, foot_length_cm=np.nan, age_years=np.nan)
    else:
        raise BayesfootError("give --subjects TABLE (or --body-mass for a single recording)")
    recordings = [(read_recording(f, fs=args.fs), s, p) for f, s, p in items]
    ds = frf_measurements(recordings, subjects, freqs=freqs, resolution_hz=args.resolution,
                          overlap=args.overlap, window=args.window, title=args.title)
    path = save_measurements(ds, args.out)
    print(f"wrote {path}: H1 for {ds.sizes['subject']} subject(s), {ds.sizes['posture']} "
          f"posture(s), {ds.sizes['location']} location(s), {freqs[0]:g}-{freqs[-1]:g} Hz; "
          f"Welch {args.window} window, {args.resolution:g} Hz resolution, "
          f"{100 * args.overlap:g} % overlap")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``frf`` command."""
    p = subparsers.add_parser(
        "frf", help="H1 transmissibility from raw time series",
        description="Estimate H1 transmissibility (plate velocity -> marker velocity) and "
        "coherence from time series with Welch averaging, written in the measurement schema. "
        "Time-series files: CSV with time, plate_velocity or plate_acceleration and one column "
        "per marker; or NPZ/NetCDF with the same names.")
    p.add_argument("files", nargs="*", metavar="FILE", help="one time-series file")
    p.add_argument("--manifest", metavar="CSV",
                   help="table file, subject, posture: one row per recording, paths relative to it (default: none)")
    p.add_argument("--subject", help="subject id, with a single FILE (default: none)")
    p.add_argument("--posture", help="posture of a single FILE: neutral, forward or backward (default: none)")
    p.add_argument("--subjects", metavar="CSV", help="subjects table: subject, body_mass_kg, ... (default: none)")
    p.add_argument("--body-mass", type=float, metavar="KG",
                   help="body mass [kg] of a single FILE without --subjects (default: none)")
    p.add_argument("--fs", type=float, metavar="HZ",
                   help="sampling rate [Hz] (default: from the file's time column)")
    p.add_argument("--fmin", type=float, default=10.0, help="frequency grid start [Hz]")
    p.add_argument("--fmax", type=float, default=160.0, help="frequency grid end [Hz]")
    p.add_argument("--df", type=float, default=1.0, help="frequency grid step [Hz]")
    p.add_argument("--resolution", type=float, default=1.0,
                   help="Welch resolution [Hz]: segments of fs/resolution samples")
    p.add_argument("--overlap", type=float, default=WELCH_OVERLAP,
                   help="Welch segment overlap, a fraction of a segment (docs/data.md)")
    p.add_argument("--window", default="hann", help="Welch window (scipy.signal name)")
    p.add_argument("--title", default="", help="title attribute (default: empty)")
    p.add_argument("--out", "-o", required=True, metavar="FILE", help="output NetCDF file (required)")
    p.set_defaults(func=_run)
