"""UFF dataset 58 (function at nodal DOF) -> transmissibility, coherence and apparent mass (via pyuff).

Every dataset 58 is one function of one response node; the node id or the
response entity name goes through the channel map
(:mod:`bayesfoot.data.channel_map`). Function types read:

- 4 (frequency response function) or 5 (transmissibility) at a node mapped as
  ``transmissibility``: the marker's transmissibility, plate velocity ->
  marker velocity. The ordinate / denominator data characteristics
  (record 9 / 10) must both be displacement, velocity or acceleration (then
  ``H = data (i 2 pi f)^(p_den - p_num)`` with p = 0, 1, 2), or both unknown /
  general (the data are taken as the transmissibility).
- 4 at a node mapped as ``apparent_mass``: force (reaction or excitation) over
  acceleration [kg], over velocity (divided by i 2 pi f) or over displacement,
  or mass (16) over nothing. The apparent mass in kg is divided by
  ``feet * M / 2`` (``feet`` from the map: 1 when the plate carried one foot, 2
  when both), so that it is normalised by the mass carried by one foot, M/2,
  as the schema stores it; one with unknown data characteristics needs the
  map's ``unit`` ("kg", or "1" when already normalised by M/2).
- 6 (coherence) at a node mapped as ``transmissibility``: that marker's
  coherence (at an ``apparent_mass`` node it is skipped: the schema stores none).

Other function types (time responses, spectra) are skipped and reported.
Values at 0 Hz and below are dropped. Units are taken as SI; a file whose
dataset 164 declares other units is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

from bayesfoot.data.channel_map import FRF_QUANTITIES, ChannelMap, Mapped, resolve
from bayesfoot.data.importers import anthropometry_columns
from bayesfoot.data.schema import AREAS, MARKERS, POSTURES, build_dataset, validate
from bayesfoot.errors import BayesfootError

FRF_TYPES = {4: "FRF", 5: "transmissibility"}
COHERENCE_TYPE = 6
DATA_TYPES = {0: "unknown", 1: "general", 8: "displacement", 9: "reaction force", 11: "velocity",
              12: "acceleration", 13: "excitation force", 16: "mass"}
_POWER = {8: 0, 11: 1, 12: 2}  # power of i*omega from displacement
_FORCE = (9, 13)
_UNKNOWN = (0, 1)
_ORDER = {m: i for i, m in enumerate((*MARKERS, *AREAS))}
COHERENCE_TOL = 1e-6


class UffFunction(NamedTuple):
    """One dataset 58 through the map, on f > 0."""

    where: str  # "FILE dataset N, node K ('NAME')"
    dataset: int  # 1-based position in its file
    mapped: Mapped
    func_type: int
    freq: np.ndarray  # (F,) [Hz]
    data: np.ndarray  # (F,) complex or real
    numerator: int  # record 9 specific data type
    denominator: int  # record 10 specific data type


def _read_sets(path: Path) -> list[dict[str, Any]]:
    import pyuff  # imported here: only this command needs it

    try:
        uff = pyuff.UFF(str(path))
        sets = uff.read_sets()
    except Exception as err:  # noqa: BLE001 - any reader failure is a bad file
        raise BayesfootError(f"{path}: cannot be read as UFF: {str(err).splitlines()[0] if str(err) else err!r}"
                             ) from err
    return [sets] if isinstance(sets, dict) else list(sets)


def read_uff_functions(path: str | Path, cmap: ChannelMap) -> tuple[list[UffFunction], list[str]]:
    """The file's datasets 58 through the map, and a note per skipped dataset."""
    path = Path(path)
    functions, skipped = [], []
    sets = _read_sets(path)
    if not any(d.get("type") == 58 for d in sets):
        types = sorted({str(d.get("type")) for d in sets})
        raise BayesfootError(f"{path}: pyuff read no dataset 58 from it ({len(sets)} dataset(s) of type "
                             f"{', '.join(types)}); write it as ASCII dataset 58")
    for i, d in enumerate(sets, start=1):
        if d.get("type") == 164 and int(d.get("units_code", 1)) != 1:
            raise BayesfootError(f"{path}: dataset {i} (164, units): units code {d.get('units_code')} "
                                 f"({d.get('units_description', '').strip()!r}); only SI (code 1) is read")
        if d.get("type") != 58:
            continue
        node = int(d["rsp_node"])
        name = str(d.get("rsp_ent_name", "")).strip()
        keys: list[str | int] = [node] + ([name] if name and name.upper() != "NONE" else [])
        shown = f"node {node}" + (f" ({name!r})" if len(keys) > 1 else "")
        where = f"{path} dataset {i}, {shown}"
        mapped = resolve(cmap, path, keys, shown)
        if mapped is None:
            continue
        if mapped.entry.quantity not in FRF_QUANTITIES:
            raise BayesfootError(f"{path}: channel {shown}: the map's {mapped.entry.label()} is a "
                                 f"{mapped.entry.quantity} time series; a UFF58 node is a transmissibility or an "
                                 "apparent_mass")
        ftype = int(d["func_type"])
        if ftype not in FRF_TYPES and ftype != COHERENCE_TYPE:
            skipped.append(f"skipped {where}: function type {ftype} (imported: 4 FRF, 5 transmissibility, "
                           "6 coherence)")
            continue
        if ftype == COHERENCE_TYPE and mapped.entry.quantity == "apparent_mass":
            skipped.append(f"skipped {where}: coherence of the apparent mass (the schema stores none)")
            continue
        if int(d.get("abscissa_spec_data_type", 18)) not in (0, 1, 18):
            raise BayesfootError(f"{where}: abscissa is "
                                 f"{DATA_TYPES.get(int(d['abscissa_spec_data_type']), 'not frequency')}, "
                                 "expected frequency (18)")
        f = np.asarray(d["x"], dtype=np.float64)
        data = np.asarray(d["data"])
        if f.shape != data.shape or f.ndim != 1:
            raise BayesfootError(f"{where}: {f.size} abscissa values for {data.size} data values")
        keep = f > 0
        f, data = f[keep], data[keep]
        if f.size < 2 or np.any(np.diff(f) <= 0) or not np.all(np.isfinite(data)):
            raise BayesfootError(f"{where}: needs at least 2 finite values at increasing frequencies above 0 Hz")
        functions.append(UffFunction(where, i, mapped, ftype, f, data, int(d.get("ordinate_spec_data_type", 0)),
                                     int(d.get("orddenom_spec_data_type", 0))))
    return functions, skipped


def _kind(code: int) -> str:
    return DATA_TYPES.get(code, f"type {code}")


def transmissibility_values(fn: UffFunction) -> np.ndarray:
    """Plate velocity -> marker velocity from an FRF's data and its data characteristics."""
    num, den = fn.numerator, fn.denominator
    if num in _UNKNOWN and den in _UNKNOWN:
        return fn.data.astype(complex)
    if num in _POWER and den in _POWER:
        return fn.data * (2j * np.pi * fn.freq) ** (_POWER[den] - _POWER[num])
    raise BayesfootError(f"{fn.where}: wrong units for a transmissibility: {_kind(num)} over {_kind(den)} "
                         "(expected displacement, velocity or acceleration over the same kinds)")


def apparent_mass_values(fn: UffFunction, body_mass_kg: float) -> np.ndarray:
    """Apparent mass normalised by M/2 from an FRF, the map's unit and feet (module docstring)."""
    num, den, e = fn.numerator, fn.denominator, fn.mapped.entry
    if num in _FORCE and den in _POWER:
        kg = fn.data * (2j * np.pi * fn.freq) ** (_POWER[den] - 2)
    elif num == 16 and den in _UNKNOWN:
        kg = fn.data.astype(complex)
    elif num in _UNKNOWN and den in _UNKNOWN:
        kg = None
    else:
        raise BayesfootError(f"{fn.where}: wrong units for an apparent mass: {_kind(num)} over {_kind(den)} "
                             "(expected force over acceleration, velocity or displacement, or mass)")
    if kg is not None and e.unit == "1":
        raise BayesfootError(f"{fn.where}: wrong units: the file gives {_kind(num)} over {_kind(den)} (kg), the "
                             f"map's {e.label()} says unit = '1'")
    if kg is None and e.unit is None:
        raise BayesfootError(f"{fn.where}: the file does not say the apparent mass's units; set unit = 'kg' or "
                             f"'1' (normalised by M/2) in the map's {e.label()}")
    if kg is None and e.unit == "1":
        return fn.data.astype(complex)
    if e.feet is None:
        raise BayesfootError(f"{fn.where}: apparent mass in kg: set feet = 1 or 2 (feet on the force plate) in the "
                             f"map's {e.label()}")
    return (fn.data.astype(complex) if kg is None else kg) / (e.feet * body_mass_kg / 2)


def _put(table: dict, key: tuple, fn: UffFunction, what: str) -> None:
    if key in table:
        raise BayesfootError(f"{fn.where}: ambiguous: a second {what} for {', '.join(key)} (the first is "
                             f"{table[key].where})")
    table[key] = fn


def _same_grid(fns: list[UffFunction], what: str) -> np.ndarray:
    grid = fns[0].freq
    for fn in fns[1:]:
        if fn.freq.shape != grid.shape or not np.allclose(fn.freq, grid, rtol=1e-9, atol=1e-9):
            raise BayesfootError(f"{fn.where}: {what} frequencies ({fn.freq.size} from {fn.freq[0]:g} Hz) differ "
                                 f"from {fns[0].where}'s ({grid.size} from {grid[0]:g} Hz)")
    return grid


def uff_measurements(
    functions: list[UffFunction], cmap: ChannelMap, *, sources: list[str], title: str = "", source: str = "",
) -> tuple[xr.Dataset, list[tuple[tuple[str, str, str], str]]]:
    """Assemble mapped UFF58 functions into a validated schema dataset, and what each entry came from."""
    frfs: dict[tuple, UffFunction] = {}
    cohs: dict[tuple, UffFunction] = {}
    ams: dict[tuple, UffFunction] = {}
    for fn in functions:
        m = fn.mapped
        if m.entry.quantity == "apparent_mass":
            _put(ams, (m.subject, m.posture), fn, "apparent mass")
        elif fn.func_type == COHERENCE_TYPE:
            _put(cohs, (m.subject, m.posture, m.entry.marker), fn, "coherence")
        else:
            _put(frfs, (m.subject, m.posture, m.entry.marker), fn, "transmissibility")
    if not frfs:
        raise BayesfootError(f"{', '.join(sources)}: no transmissibility (function type 4 or 5 at a node mapped as "
                             "transmissibility)")
    subjects = [s for s in cmap.subjects if any(k[0] == s for k in frfs)]
    postures = [p for p in POSTURES if any(k[1] == p for k in frfs)]
    markers = sorted({k[2] for k in frfs}, key=_ORDER.__getitem__)
    freq = _same_grid(list(frfs.values()), "transmissibility")
    t = np.zeros((len(subjects), len(postures), len(markers), freq.size), complex)
    coh = np.zeros(t.shape)
    lines = []
    for i, s in enumerate(subjects):
        for j, p in enumerate(postures):
            for k, m in enumerate(markers):
                fn = frfs.get((s, p, m))
                if fn is None:
                    raise BayesfootError(f"{', '.join(sources)}: no transmissibility for subject {s!r}, posture "
                                         f"{p!r}, marker {m} (every subject and posture needs every marker)")
                t[i, j, k] = transmissibility_values(fn)
                c = cohs.get((s, p, m))
                if c is not None:
                    _same_grid([fn, c], "coherence")
                    if np.iscomplexobj(c.data) or np.any(c.data < -COHERENCE_TOL) or np.any(
                            c.data > 1 + COHERENCE_TOL):
                        raise BayesfootError(f"{c.where}: coherence must be real and in [0, 1]")
                    coh[i, j, k] = np.clip(c.data.real, 0.0, 1.0)
                elif cmap.missing_coherence is not None:
                    coh[i, j, k] = cmap.missing_coherence
                else:
                    raise BayesfootError(f"{fn.where}: no coherence dataset (function type 6) for this node; add "
                                         f"one, or set missing_coherence in {cmap.path}")
                note = f"coherence from dataset {c.dataset}" if c else (
                    f"coherence {cmap.missing_coherence:g} assumed (missing_coherence)")
                lines.append(((s, p, m), f"{fn.where}: {FRF_TYPES[fn.func_type]} {_kind(fn.numerator)}/"
                              f"{_kind(fn.denominator)}, {note}"))
    am = freq_am = None
    if ams:
        freq_am = _same_grid(list(ams.values()), "apparent-mass")
        am = np.zeros((len(subjects), len(postures), freq_am.size), complex)
        for i, s in enumerate(subjects):
            for j, p in enumerate(postures):
                fn = ams.get((s, p))
                if fn is None:
                    raise BayesfootError(f"{', '.join(sources)}: no apparent mass for subject {s!r}, posture {p!r} "
                                         "(when one is given, every subject and posture needs one)")
                am[i, j] = apparent_mass_values(fn, cmap.subjects[s]["body_mass_kg"])
                scale = "as given (unit '1')" if fn.mapped.entry.unit == "1" else (
                    f"normalised by {fn.mapped.entry.feet} x M/2 = "
                    f"{fn.mapped.entry.feet * cmap.subjects[s]['body_mass_kg'] / 2:g} kg")
                lines.append(((s, p, "apparent mass"), f"{fn.where}: {_kind(fn.numerator)}/"
                              f"{_kind(fn.denominator)}, {scale}"))
        extra = sorted(k for k in ams if k[0] not in subjects or k[1] not in postures)
        if extra:
            raise BayesfootError(f"{ams[extra[0]].where}: apparent mass for subject {extra[0][0]!r}, posture "
                                 f"{extra[0][1]!r}, which has no transmissibility")
    ds = build_dataset(
        transmissibility=t, coherence=coh, frequency=freq, subjects=subjects, postures=postures,
        locations=markers, anthropometry=anthropometry_columns(cmap.subjects, subjects, str(cmap.path)),
        apparent_mass=am, frequency_am=freq_am,
        attrs={"title": title or f"FRFs imported from {len(sources)} UFF58 file(s)",
               "source": source or "; ".join(sources), "synthetic": int(cmap.synthetic),
               "generator": "bayesfoot.data.import_lab_files (UFF58)", "channel_map": str(cmap.path.name)},
    )
    return validate(ds, source=sources[0]), lines
