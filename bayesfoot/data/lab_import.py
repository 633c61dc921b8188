"""``bayesfoot data import FILE ... --map MAP``: a lab's TDMS or UFF58 files -> one schema dataset.

The format is read from the content, not the name: a TDMS file starts with
the lead-in tag ``TDSm``; a UFF file is text with ``-1`` delimiter lines, and
a dataset number 58 (or 58b, binary) after one of them. All files of one
import must have the same format.

- TDMS: raw time series (:mod:`bayesfoot.data.tdms`) -> H1 transmissibility
  and coherence by :func:`bayesfoot.data.timeseries.frf_measurements`, the
  estimator of ``bayesfoot frf``, with the map's ``[frf]`` settings.
- UFF58: FRFs, coherences and apparent masses (:mod:`bayesfoot.data.uff`).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import xarray as xr

from bayesfoot.data import tdms, uff
from bayesfoot.data.channel_map import ChannelMap, read_channel_map
from bayesfoot.data.schema import AREAS, MARKERS, POSTURES, validate
from bayesfoot.data.timeseries import frf_measurements
from bayesfoot.errors import BayesfootError

TDMS, UFF58 = "TDMS", "UFF58"
_UFF58 = re.compile(rb"^[ \t]*-1[ \t]*\r?\n[ \t]*58b?[ \t\r\n]", re.MULTILINE)
_ORDER = {m: i for i, m in enumerate((*MARKERS, *AREAS))}
_UFF_START = re.compile(rb"\A(\s*-1[ \t]*\r?\n)+[ \t]*\d+b?[ \t\r\n]")


def detect_format(path: str | os.PathLike) -> str:
    """TDMS or UFF58, from the file's content (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise BayesfootError(f"{path}: file not found")
    with path.open("rb") as fh:
        head = fh.read(400)
    if head[:4] == b"TDSm":
        return TDMS
    if _UFF_START.match(head):
        if _UFF58.search(path.read_bytes()):
            return UFF58
        raise BayesfootError(f"{path}: a UFF file without dataset 58 (function at nodal DOF); nothing to import")
    raise BayesfootError(f"{path}: unknown format: not TDMS (no 'TDSm' lead-in) and not UFF58 (no '-1' delimiter "
                         "line followed by a dataset number)")


def _line(key: tuple[str, str, str], text: str) -> str:
    return f"{key[0]} {key[1]} {key[2]}: {text}"


def _sort_key(cmap: ChannelMap, key: tuple[str, ...]) -> tuple[int, int, int]:
    """Subjects in the map's order, postures and markers in the schema's, the apparent mass last."""
    return list(cmap.subjects).index(key[0]), POSTURES.index(key[1]), (
        _ORDER.get(key[2], len(_ORDER)) if len(key) > 2 else 0)


def _import_tdms(paths: list[Path], cmap: ChannelMap, title: str, source: str):
    recs, described = [], []
    for p in paths:
        channels = tdms.read_tdms_channels(p, cmap)
        recs += tdms.recordings(p, channels)
        described += tdms.describe_mapping(channels)
    recs.sort(key=lambda r: _sort_key(cmap, (r[1], r[2])))
    f = cmap.frf
    ds = frf_measurements(recs, cmap.subjects, freqs=f.freqs(), resolution_hz=f.resolution_hz, overlap=f.overlap,
                          window=f.window, title=title or f"H1 transmissibility from {len(paths)} TDMS file(s)")
    ds.attrs.update(source=source or "; ".join(str(p) for p in paths), synthetic=int(cmap.synthetic),
                    generator="bayesfoot.data.import_lab_files (TDMS)", channel_map=cmap.path.name)
    described.sort(key=lambda d: _sort_key(cmap, d[0]))
    return validate(ds, source=str(paths[0])), [_line(k, t) for k, t in described]


def _import_uff(paths: list[Path], cmap: ChannelMap, title: str, source: str):
    functions, skipped = [], []
    for p in paths:
        fns, notes = uff.read_uff_functions(p, cmap)
        functions += fns
        skipped += notes
    ds, described = uff.uff_measurements(functions, cmap, sources=[str(p) for p in paths], title=title,
                                         source=source)
    described.sort(key=lambda d: _sort_key(cmap, d[0]))
    return ds, [_line(k, t) for k, t in described] + skipped


def import_lab_files(
    files: Sequence[str | os.PathLike], channel_map: str | os.PathLike, *, title: str = "", source: str = "",
) -> tuple[xr.Dataset, str, list[str]]:
    """Import TDMS or UFF58 files through a channel map.

    Returns:
        (validated dataset, format name, one line per subject/posture/marker
        saying what it was mapped from, then any skipped UFF datasets).

    Raises:
        BayesfootError: one line naming the file and channel (unmapped,
            ambiguous, wrong units, missing subject), or mixed formats.
    """
    if not files:
        raise BayesfootError("no input files given")
    paths = [Path(f) for f in files]
    formats = [detect_format(p) for p in paths]
    if len(set(formats)) > 1:
        other = next(i for i, f in enumerate(formats) if f != formats[0])
        raise BayesfootError(f"{paths[other]}: mixed formats: it is {formats[other]}, {paths[0]} is {formats[0]} "
                             "(import one format at a time)")
    seen: set[Path] = set()
    for p in paths:
        if p.resolve() in seen:
            raise BayesfootError(f"{p}: given twice")
        seen.add(p.resolve())
    cmap = read_channel_map(channel_map)
    run = _import_tdms if formats[0] == TDMS else _import_uff
    ds, lines = run(paths, cmap, title, source)
    return ds, formats[0], lines
