"""The channel map of ``bayesfoot data import``: which channel of a lab file is which measurement.

A TOML file (read with :mod:`tomllib`; docs/data.md has an example):

- ``[subjects]``: one table per subject id with ``body_mass_kg`` (required; the
  files are not searched for it) and optionally ``height_cm``,
  ``foot_length_cm``, ``age_years``, ``sex`` ("F", "M" or "").
- ``[[file]]`` (optional, repeated): ``name`` (a file name, no directory) with
  the ``subject`` and ``posture`` of the channels of that file that do not
  name their own.
- ``[[channel]]`` (repeated): ``channel`` = a TDMS ``"group/channel"``, or for
  UFF58 the response node (an integer) or the response entity name (a
  string); optional ``file`` (the entry applies to that file only; otherwise
  to every file); ``subject``, ``posture``; ``marker`` (a thesis marker or an
  area, case-insensitive, or ``plate``); ``quantity``: ``velocity`` or
  ``acceleration`` (TDMS time series; markers must be velocities),
  ``transmissibility`` or ``apparent_mass`` (UFF58 FRFs); ``unit`` (TDMS: the
  signal's unit when the file does not state it; apparent mass: ``kg`` or
  ``1``, already normalised by M/2); ``feet`` (apparent mass in kg: 1 or 2,
  the feet on the plate that measured the force). ``ignore = true`` skips a
  channel.
- ``[frf]`` (optional, TDMS only): ``fmin_hz`` 10, ``fmax_hz`` 160, ``df_hz`` 1,
  ``resolution_hz`` 1, ``overlap`` 0.75, ``window`` "hann", ``fs_hz`` (used
  for channels without a ``wf_increment`` property).
- ``missing_coherence`` (optional, UFF58): the coherence stored for a
  transmissibility that has no coherence dataset, in (0, 1].
- ``synthetic`` (optional, default false): the files hold simulated data.

Every fault raises :class:`bayesfoot.errors.BayesfootError` with one line
naming the map file and the entry.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from bayesfoot.data.frf import DEFAULT_OVERLAP
from bayesfoot.data.schema import ANTHROPOMETRY, AREAS, MARKERS, POSTURES
from bayesfoot.data.units import parse_unit
from bayesfoot.errors import BayesfootError

PLATE = "plate"
TIME_QUANTITIES = ("velocity", "acceleration")
FRF_QUANTITIES = ("transmissibility", "apparent_mass")
AM_UNITS = ("kg", "1")

_TOP_KEYS = {"subjects", "file", "channel", "frf", "missing_coherence", "synthetic"}
_CHANNEL_KEYS = {"channel", "file", "subject", "posture", "marker", "quantity", "unit", "feet", "ignore"}
_FILE_KEYS = {"name", "subject", "posture"}
_SUBJECT_KEYS = {*ANTHROPOMETRY, "sex"}
_FRF_DEFAULTS: dict[str, Any] = {"fmin_hz": 10.0, "fmax_hz": 160.0, "df_hz": 1.0, "resolution_hz": 1.0,
                                 "overlap": DEFAULT_OVERLAP, "window": "hann", "fs_hz": None}


@dataclass(frozen=True)
class ChannelEntry:
    """One ``[[channel]]`` entry, checked; ``number`` is its 1-based position in the map."""

    number: int
    channel: str | int
    file: str | None
    subject: str | None
    posture: str | None
    marker: str | None  # thesis marker, area, "plate", or None (apparent mass, ignored)
    quantity: str | None  # velocity, acceleration, transmissibility, apparent_mass; None if ignored
    unit: str | None
    feet: int | None
    ignore: bool

    def label(self) -> str:
        return f"channel[{self.number}] ({self.channel!r})"


@dataclass(frozen=True)
class FrfSettings:
    """Output grid [Hz] and Welch settings for TDMS time series (``bayesfoot frf``'s defaults)."""

    fmin_hz: float
    fmax_hz: float
    df_hz: float
    resolution_hz: float
    overlap: float
    window: str
    fs_hz: float | None

    def freqs(self) -> np.ndarray:
        return np.round(np.arange(self.fmin_hz, self.fmax_hz + self.df_hz / 2, self.df_hz), 9)


@dataclass(frozen=True)
class ChannelMap:
    """A checked channel map."""

    path: Path
    subjects: dict[str, dict[str, Any]]  # id -> body_mass_kg, height_cm, foot_length_cm, age_years, sex
    files: dict[str, dict[str, str]]  # file name -> {"subject": ..., "posture": ...} (either may be absent)
    channels: tuple[ChannelEntry, ...]
    frf: FrfSettings
    missing_coherence: float | None
    synthetic: bool


class Mapped(NamedTuple):
    """A file's channel resolved through the map."""

    entry: ChannelEntry
    subject: str
    posture: str


# ------------------------------------------------------------------ reading
def _fail(path: Path, where: str, fault: str) -> BayesfootError:
    return BayesfootError(f"{path}: {where}: {fault}")


def _unknown_keys(table: Mapping[str, Any], allowed: set[str], path: Path, where: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise _fail(path, where, f"unknown key {extra[0]!r} (allowed: {', '.join(sorted(allowed))})")


def _number(value: Any, path: Path, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise _fail(path, where, f"must be a finite number, is {value!r}")
    return float(value)


def _text(value: Any, path: Path, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(path, where, f"must be a non-empty string, is {value!r}")
    return value.strip()


def _posture(value: Any, path: Path, where: str) -> str:
    p = _text(value, path, where).lower()
    if p not in POSTURES:
        raise _fail(path, where, f"unknown posture {value!r}, expected one of {', '.join(POSTURES)}")
    return p


def _marker(value: Any, path: Path, where: str) -> str:
    m = _text(value, path, where)
    if m.upper() in MARKERS:
        return m.upper()
    if m.lower() in (*AREAS, PLATE):
        return m.lower()
    raise _fail(path, where, f"unknown marker {value!r}: expected a thesis marker (H1, M4, ..., T5P1), "
                f"an area ({', '.join(AREAS)}) or 'plate'")


def _subjects(table: Any, path: Path) -> dict[str, dict[str, Any]]:
    if not isinstance(table, dict) or not table:
        raise _fail(path, "[subjects]", "missing or empty (one table per subject with body_mass_kg)")
    out: dict[str, dict[str, Any]] = {}
    for sid, row in table.items():
        where = f"subjects.{sid}"
        if not isinstance(row, dict):
            raise _fail(path, where, "must be a table such as { body_mass_kg = 72.5 }")
        _unknown_keys(row, _SUBJECT_KEYS, path, where)
        if "body_mass_kg" not in row:
            raise _fail(path, where, "body_mass_kg missing (body mass of every subject is required)")
        rec: dict[str, Any] = {}
        for name, (units, (lo, hi)) in ANTHROPOMETRY.items():
            x = _number(row[name], path, f"{where}.{name}") if name in row else np.nan
            if not np.isnan(x) and not lo <= x <= hi:
                raise _fail(path, f"{where}.{name}", f"{x:g} {units} is outside the physical range "
                            f"[{lo:g}, {hi:g}] {units}")
            rec[name] = x
        sex = str(row.get("sex", "")).strip().upper()
        sex = {"FEMALE": "F", "MALE": "M"}.get(sex, sex)
        if sex not in ("F", "M", ""):
            raise _fail(path, f"{where}.sex", f"{row['sex']!r} is not 'F', 'M' or ''")
        rec["sex"] = sex
        out[str(sid)] = rec
    return out


def _files(items: Any, path: Path) -> dict[str, dict[str, str]]:
    if not isinstance(items, list):
        raise _fail(path, "[[file]]", "must be an array of tables ([[file]] entries)")
    out: dict[str, dict[str, str]] = {}
    for i, item in enumerate(items, start=1):
        where = f"file[{i}]"
        if not isinstance(item, dict):
            raise _fail(path, where, "must be a table")
        _unknown_keys(item, _FILE_KEYS, path, where)
        name = _text(item.get("name"), path, f"{where}.name")
        if Path(name).name != name:
            raise _fail(path, f"{where}.name", f"{name!r}: give the file name without a directory")
        if name in out:
            raise _fail(path, where, f"second [[file]] entry for {name!r}")
        rec = {}
        if "subject" in item:
            rec["subject"] = _text(item["subject"], path, f"{where}.subject")
        if "posture" in item:
            rec["posture"] = _posture(item["posture"], path, f"{where}.posture")
        out[name] = rec
    return out


def _channel_key(value: Any, path: Path, where: str) -> str | int:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    return _text(value, path, where)


def _entry(number: int, item: Any, path: Path) -> ChannelEntry:
    where = f"channel[{number}]"
    if not isinstance(item, dict):
        raise _fail(path, where, "must be a table")
    _unknown_keys(item, _CHANNEL_KEYS, path, where)
    if "channel" not in item:
        raise _fail(path, where, "'channel' missing (TDMS \"group/channel\", or a UFF node id or name)")
    key = _channel_key(item["channel"], path, f"{where}.channel")
    where = f"channel[{number}] ({key!r})"
    file = _text(item["file"], path, f"{where}.file") if "file" in item else None
    ignore = item.get("ignore", False)
    if not isinstance(ignore, bool):
        raise _fail(path, f"{where}.ignore", f"must be true or false, is {ignore!r}")
    if ignore:
        _unknown_keys(item, {"channel", "file", "ignore"}, path, f"{where} (ignored)")
        return ChannelEntry(number, key, file, None, None, None, None, None, None, True)
    quantity = _text(item.get("quantity"), path, f"{where}.quantity").lower()
    if quantity not in (*TIME_QUANTITIES, *FRF_QUANTITIES):
        raise _fail(path, f"{where}.quantity", f"{quantity!r} is not one of "
                    f"{', '.join((*TIME_QUANTITIES, *FRF_QUANTITIES))}")
    marker = _marker(item["marker"], path, f"{where}.marker") if "marker" in item else None
    unit = _text(item["unit"], path, f"{where}.unit") if "unit" in item else None
    feet = item.get("feet")
    if quantity == "apparent_mass":
        if marker is not None:
            raise _fail(path, where, "an apparent_mass channel has no marker")
        if unit is not None and unit not in AM_UNITS:
            raise _fail(path, f"{where}.unit", f"{unit!r}: an apparent mass is in 'kg' or '1' (normalised by M/2)")
        if feet is not None and (isinstance(feet, bool) or feet not in (1, 2)):
            raise _fail(path, f"{where}.feet", f"must be 1 or 2 (feet on the force plate), is {feet!r}")
    else:
        if feet is not None:
            raise _fail(path, f"{where}.feet", "only an apparent_mass channel has feet")
        if marker is None:
            raise _fail(path, where, "'marker' missing (a thesis marker, an area, or 'plate')")
    if quantity == "transmissibility":
        if marker == PLATE:
            raise _fail(path, f"{where}.marker", "a transmissibility belongs to a marker, not the plate")
        if unit is not None:
            raise _fail(path, f"{where}.unit", "a transmissibility has no unit (its units come from the file)")
    if quantity in TIME_QUANTITIES:
        if marker != PLATE and quantity != "velocity":
            raise _fail(path, f"{where}.quantity", f"marker {marker} is an {quantity}: marker channels must be "
                        "velocities (m/s), as `bayesfoot frf` takes them; only the plate may be an acceleration")
        if unit is not None:
            try:
                parsed = parse_unit(unit)
            except BayesfootError as err:
                raise _fail(path, f"{where}.unit", str(err)) from err
            if parsed.quantity != quantity:
                raise _fail(path, f"{where}.unit", f"{unit!r} is an {parsed.quantity} unit but the quantity "
                            f"is {quantity}")
    subject = _text(item["subject"], path, f"{where}.subject") if "subject" in item else None
    posture = _posture(item["posture"], path, f"{where}.posture") if "posture" in item else None
    return ChannelEntry(number, key, file, subject, posture, marker, quantity, unit, feet, False)


def _frf(table: Any, path: Path) -> FrfSettings:
    if not isinstance(table, dict):
        raise _fail(path, "[frf]", "must be a table")
    _unknown_keys(table, set(_FRF_DEFAULTS), path, "[frf]")
    values = dict(_FRF_DEFAULTS)
    for k, v in table.items():
        values[k] = _text(v, path, f"frf.{k}") if k == "window" else _number(v, path, f"frf.{k}")
    s = FrfSettings(**values)
    if not (0 < s.fmin_hz < s.fmax_hz and s.df_hz > 0):
        raise _fail(path, "[frf]", f"need 0 < fmin_hz < fmax_hz and df_hz > 0, got {s.fmin_hz:g}, "
                    f"{s.fmax_hz:g}, {s.df_hz:g}")
    if s.fs_hz is not None and not s.fs_hz > 0:
        raise _fail(path, "frf.fs_hz", f"must be positive, is {s.fs_hz:g}")
    return s


def read_channel_map(path: str | os.PathLike) -> ChannelMap:
    """Read and check a channel map (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise BayesfootError(f"{path}: file not found")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise BayesfootError(f"{path}: cannot be read as TOML: {err}") from err
    _unknown_keys(doc, _TOP_KEYS, path, "top level")
    items = doc.get("channel")
    if not isinstance(items, list) or not items:
        raise _fail(path, "[[channel]]", "missing (one [[channel]] entry per channel)")
    missing = doc.get("missing_coherence")
    if missing is not None:
        missing = _number(missing, path, "missing_coherence")
        if not 0 < missing <= 1:
            raise _fail(path, "missing_coherence", f"must be in (0, 1], is {missing:g}")
    synthetic = doc.get("synthetic", False)
    if not isinstance(synthetic, bool):
        raise _fail(path, "synthetic", f"must be true or false, is {synthetic!r}")
    return ChannelMap(
        path=path,
        subjects=_subjects(doc.get("subjects"), path),
        files=_files(doc.get("file", []), path),
        channels=tuple(_entry(i, item, path) for i, item in enumerate(items, start=1)),
        frf=_frf(doc.get("frf", {}), path),
        missing_coherence=missing,
        synthetic=synthetic,
    )


# ------------------------------------------------------------------ resolving
def resolve(cmap: ChannelMap, file: Path, keys: Sequence[str | int], shown: str) -> Mapped | None:
    """The map entry of a file's channel known by ``keys``; None when the map ignores it.

    ``keys`` are the names the channel goes by (TDMS: "group/channel"; UFF58:
    the node id and the entity name); ``shown`` names it in messages.

    Raises:
        BayesfootError: unmapped channel, more than one matching entry, no
            subject or posture, or a subject not in ``[subjects]``.
    """
    name = Path(file).name
    hits = [e for e in cmap.channels if any(type(e.channel) is type(k) and e.channel == k for k in keys)
            and (e.file is None or e.file == name)]
    if not hits:
        raise BayesfootError(f"{file}: channel {shown}: not in the channel map {cmap.path} (map it, or add an "
                             "entry with ignore = true)")
    if len(hits) > 1:
        raise BayesfootError(f"{file}: channel {shown}: ambiguous, matched by {hits[0].label()} and "
                             f"{hits[1].label()} of {cmap.path}")
    entry = hits[0]
    if entry.ignore:
        return None
    defaults = cmap.files.get(name, {})
    subject = entry.subject or defaults.get("subject")
    posture = entry.posture or defaults.get("posture")
    for what, value in (("subject", subject), ("posture", posture)):
        if value is None:
            raise BayesfootError(f"{file}: channel {shown}: no {what} ({entry.label()} of {cmap.path} gives none "
                                 f"and there is no [[file]] entry for {name!r} that does)")
    if subject not in cmap.subjects:
        raise BayesfootError(f"{file}: channel {shown}: subject {subject!r} is not in {cmap.path}'s [subjects] "
                             "(its body mass is needed)")
    return Mapped(entry, subject, posture)
