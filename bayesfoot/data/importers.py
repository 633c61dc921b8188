"""Import a lab's own measurements from CSV tables into the schema.

Tables (comma separated, header row, one row per value; docs/data.md has examples):

- transmissibility: ``subject, posture, marker, frequency_hz`` then either
  ``magnitude`` with ``phase_deg`` (or ``phase_rad``), or ``real`` with
  ``imag``, and ``coherence``. Every subject x posture x marker must have the
  same frequency grid. ``location`` is accepted for ``marker``.
- subjects: ``subject, body_mass_kg`` (required) and optionally
  ``height_cm, foot_length_cm, age_years, sex`` (F/M; empty when unknown).
- apparent mass (optional): ``posture, frequency_hz`` (and ``subject`` when
  measured per subject) with magnitude/phase or real/imag, normalised by
  the mass carried by one foot (M/2).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from bayesfoot.data.schema import (
    ANTHROPOMETRY,
    AREAS,
    MARKERS,
    POSTURES,
    build_dataset,
    validate,
)
from bayesfoot.errors import BayesfootError

ALIASES = {"location": "marker", "frequency": "frequency_hz", "re": "real", "im": "imag"}


KNOWN_COLUMNS = {
    "subject", "posture", "marker", "frequency_hz", "magnitude", "phase_deg", "phase_rad",
    "real", "imag", "coherence", *ANTHROPOMETRY, "sex", "file", "time", "time_s",
    "plate_velocity", "plate_acceleration", *AREAS, *ALIASES,
}


def _column_name(raw: str) -> str:
    """Marker names upper case (T1P1), known names lower case with aliases resolved."""
    name = raw.strip()
    if name.upper() in MARKERS:
        return name.upper()
    if name.lower() in KNOWN_COLUMNS:
        return ALIASES.get(name.lower(), name.lower())
    return name


def read_csv(path: str | os.PathLike, required: tuple[str, ...]) -> pd.DataFrame:
    """Read a CSV table with lower-cased, stripped column names; check required columns."""
    path = Path(path)
    if not path.is_file():
        raise BayesfootError(f"{path}: file not found")
    try:
        df = pd.read_csv(path, skipinitialspace=True, comment="#", dtype=str,
                         keep_default_na=False)
    except Exception as err:  # noqa: BLE001 - any parser failure is a bad file
        raise BayesfootError(f"{path}: cannot be read as CSV: {str(err).splitlines()[0]}") from err
    df.columns = [_column_name(c) for c in df.columns]
    for col in required:
        if col not in df.columns:
            raise BayesfootError(
                f"{path}: column '{col}': missing (columns are {', '.join(df.columns)})")
    if df.empty:
        raise BayesfootError(f"{path}: has no data rows")
    for col in df.columns:
        df[col] = df[col].str.strip()
    return df


def numeric_column(df: pd.DataFrame, col: str, path: Path, allow_empty: bool = False
                   ) -> np.ndarray:
    """Column as floats; a non-number (or an empty cell unless allowed) raises, naming the row."""
    raw = df[col]
    values = pd.to_numeric(raw.where(raw != "", None), errors="coerce").to_numpy(float)
    bad = np.isnan(values) & ~((raw == "").to_numpy() & allow_empty)
    bad |= np.isinf(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BayesfootError(
            f"{path}: column '{col}': row {i + 2} holds {raw.iloc[i]!r}, not a finite number")
    return values


def _complex(df: pd.DataFrame, path: Path) -> np.ndarray:
    cols = set(df.columns)
    if {"real", "imag"} <= cols:
        return numeric_column(df, "real", path) + 1j * numeric_column(df, "imag", path)
    if "magnitude" in cols and ({"phase_deg", "phase_rad"} & cols):
        mag = numeric_column(df, "magnitude", path)
        if np.any(mag < 0):
            i = int(np.flatnonzero(mag < 0)[0])
            raise BayesfootError(f"{path}: column 'magnitude': row {i + 2} is negative")
        if "phase_deg" in cols:
            phase = np.deg2rad(numeric_column(df, "phase_deg", path))
        else:
            phase = numeric_column(df, "phase_rad", path)
        return mag * np.exp(1j * phase)
    raise BayesfootError(
        f"{path}: columns: need 'real' and 'imag', or 'magnitude' and 'phase_deg' "
        f"(or 'phase_rad'); the file has {', '.join(df.columns)}")


def read_subjects_csv(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Subjects table -> {subject: {body_mass_kg, height_cm, foot_length_cm, age_years, sex}}."""
    path = Path(path)
    df = read_csv(path, ("subject", "body_mass_kg"))
    cols = {name: numeric_column(df, name, path, allow_empty=name != "body_mass_kg")
            if name in df.columns else np.full(len(df), np.nan) for name in ANTHROPOMETRY}
    sex = df["sex"].str.upper() if "sex" in df.columns else pd.Series([""] * len(df))
    out: dict[str, dict[str, Any]] = {}
    for i, subject in enumerate(df["subject"]):
        if not subject:
            raise BayesfootError(f"{path}: column 'subject': row {i + 2} is empty")
        if subject in out:
            raise BayesfootError(f"{path}: column 'subject': duplicate subject {subject!r} "
                                 f"(row {i + 2})")
        row = {name: float(cols[name][i]) for name in ANTHROPOMETRY}
        for name, (units, (lo, hi)) in ANTHROPOMETRY.items():
            x = row[name]
            if not np.isnan(x) and not lo <= x <= hi:
                raise BayesfootError(
                    f"{path}: column '{name}': row {i + 2} (subject {subject}): {x:g} {units} "
                    f"is outside the physical range [{lo:g}, {hi:g}] {units}")
        row["sex"] = {"FEMALE": "F", "MALE": "M"}.get(sex.iloc[i], sex.iloc[i])
        out[subject] = row
    return out


def anthropometry_columns(subjects: dict[str, dict[str, Any]], ids: list[str], source: str):
    """Anthropometry arrays for ``ids`` from a subjects table; every id must be there."""
    for s in ids:
        if s not in subjects:
            raise BayesfootError(f"{source}: column 'subject': subject {s!r} is not in the "
                                 "subjects table")
    names = [*ANTHROPOMETRY, "sex"]
    return {name: [subjects[s][name] for s in ids] for name in names}


def _label(value: str, known, case) -> str:
    """``value`` in the case of ``known`` when it is one of them (T1p1 -> T1P1), else ""."""
    return case(value) if case(value) in known else ""


def _check_known(df: pd.DataFrame, col: str, known, path: Path, what: str) -> None:
    bad = ~df[col].isin(known).to_numpy()
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        hint = (f"one of {', '.join(POSTURES)}" if what == "posture" else
                "one of the 24 thesis markers (H1, M4, ..., T5P1) or an area")
        raise BayesfootError(f"{path}: column '{col}': row {i + 2}: unknown {what} "
                             f"{df[col].iloc[i]!r}, expected {hint}")


def _grid(df: pd.DataFrame, keys: list[str], path: Path, what: str):
    """Pivot long-format rows onto a complete grid; return (labels per key, freqs, index)."""
    for i, row in enumerate(df[keys].itertuples(index=False)):
        if any(v == "" for v in row):
            col = keys[[v == "" for v in row].index(True)]
            raise BayesfootError(f"{path}: column '{col}': row {i + 2} is empty")
    freq = numeric_column(df, "frequency_hz", path)
    labels = {k: list(dict.fromkeys(df[k])) for k in keys}
    grid_f = np.unique(freq)
    dup = df.assign(_f=freq).duplicated(subset=[*keys, "_f"])
    if dup.any():
        i = int(np.flatnonzero(dup.to_numpy())[0])
        where = ", ".join(f"{k}={df[k].iloc[i]}" for k in keys)
        raise BayesfootError(f"{path}: row {i + 2}: duplicate {what} row ({where}, "
                             f"frequency_hz={freq[i]:g})")
    shape = [len(labels[k]) for k in keys] + [grid_f.size]
    index = tuple(
        pd.Index(labels[k]).get_indexer(df[k]) for k in keys
    ) + (np.searchsorted(grid_f, freq),)
    filled = np.zeros(shape, dtype=bool)
    filled[index] = True
    if not filled.all():
        pos = np.unravel_index(int(np.flatnonzero(~filled.ravel())[0]), shape)
        where = ", ".join(f"{k}={labels[k][p]}" for k, p in zip(keys, pos[:-1], strict=True))
        raise BayesfootError(
            f"{path}: {what} table is incomplete: no row for {where}, frequency_hz="
            f"{grid_f[pos[-1]]:g} (every combination must share one frequency grid)")
    return labels, grid_f, index, shape


def import_csv(
    transmissibility_csv: str | os.PathLike,
    subjects_csv: str | os.PathLike,
    apparent_mass_csv: str | os.PathLike | None = None,
    *,
    title: str = "",
    source: str = "",
) -> xr.Dataset:
    """Build a validated schema dataset from CSV tables (see module docstring)."""
    tpath = Path(transmissibility_csv)
    df = read_csv(tpath, ("subject", "posture", "marker", "frequency_hz", "coherence"))
    df["marker"] = [_label(m, MARKERS, str.upper) or _label(m, AREAS, str.lower) or m
                    for m in df["marker"]]
    df["posture"] = [_label(p, POSTURES, str.lower) or p for p in df["posture"]]
    _check_known(df, "posture", POSTURES, tpath, "posture")
    _check_known(df, "marker", (*MARKERS, *AREAS), tpath, "marker")
    keys = ["subject", "posture", "marker"]
    labels, freq, index, shape = _grid(df, keys, tpath, "transmissibility")
    t = np.zeros(shape, dtype=complex)
    coh = np.zeros(shape)
    t[index] = _complex(df, tpath)
    coh[index] = numeric_column(df, "coherence", tpath)
    subjects = read_subjects_csv(subjects_csv)
    anthro = anthropometry_columns(subjects, labels["subject"], str(tpath))

    am = freq_am = None
    if apparent_mass_csv is not None:
        apath = Path(apparent_mass_csv)
        adf = read_csv(apath, ("posture", "frequency_hz"))
        _check_known(adf, "posture", POSTURES, apath, "posture")
        akeys = ["subject", "posture"] if "subject" in adf.columns else ["posture"]
        alabels, freq_am, aindex, ashape = _grid(adf, akeys, apath, "apparent mass")
        if alabels["posture"] != labels["posture"]:
            raise BayesfootError(
                f"{apath}: column 'posture': postures {alabels['posture']} differ from the "
                f"transmissibility table's {labels['posture']}")
        if "subject" in alabels and alabels["subject"] != labels["subject"]:
            raise BayesfootError(
                f"{apath}: column 'subject': subjects differ from the transmissibility table's "
                "(same subjects in the same order expected)")
        am = np.zeros(ashape, dtype=complex)
        am[aindex] = _complex(adf, apath)

    ds = build_dataset(
        transmissibility=t, coherence=coh, frequency=freq, subjects=labels["subject"],
        postures=labels["posture"], locations=labels["marker"], anthropometry=anthro,
        apparent_mass=am, frequency_am=freq_am,
        attrs={"title": title or f"measurements imported from {tpath.name}",
               "source": source or f"CSV import of {tpath.name}, {Path(subjects_csv).name}"
               + (f", {Path(apparent_mass_csv).name}" if apparent_mass_csv else ""),
               "synthetic": 0, "generator": "bayesfoot.data.import_csv"},
    )
    return validate(ds, source=str(tpath))
