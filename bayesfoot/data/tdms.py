"""LabVIEW TDMS time series -> recordings for the H1 estimator (via npTDMS).

Every channel of the file, named ``"group/channel"``, goes through the
channel map (:mod:`bayesfoot.data.channel_map`): each mapped channel is the
plate signal or a marker velocity of one subject and posture. Per channel:

- sampling rate: ``1 / wf_increment`` [Hz] (the waveform property LabVIEW
  writes), else the map's ``frf.fs_hz``;
- unit: the ``unit_string`` property when present, else the map's ``unit``,
  else the SI unit of the mapped quantity; the signal is converted to SI
  (m/s, m/s^2). A unit that disagrees with the mapped quantity, or with the
  map's ``unit``, is refused.

The channels of one subject and posture form one recording: exactly one
plate channel and at least one marker, all of one length and rate.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from bayesfoot.data.channel_map import PLATE, TIME_QUANTITIES, ChannelMap, Mapped, resolve
from bayesfoot.data.schema import AREAS, MARKERS
from bayesfoot.data.timeseries import Recording
from bayesfoot.data.units import Unit, parse_unit, si_unit
from bayesfoot.errors import BayesfootError

_ORDER = {m: i for i, m in enumerate((*MARKERS, *AREAS))}


class TdmsChannel(NamedTuple):
    """One mapped TDMS channel, converted to SI."""

    name: str  # "group/channel"
    mapped: Mapped
    unit: Unit
    fs: float  # [Hz]
    data: np.ndarray  # (N,) in m/s or m/s^2


def _read(path: Path):
    from nptdms import TdmsFile  # imported here: only this command needs it

    try:
        return TdmsFile.read(path)
    except Exception as err:  # noqa: BLE001 - any reader failure is a bad file
        raise BayesfootError(f"{path}: cannot be read as TDMS: {str(err).splitlines()[0] if str(err) else err!r}"
                             ) from err


def _unit(path: Path, name: str, props: dict, mapped: Mapped) -> Unit:
    entry = mapped.entry
    text = str(props.get("unit_string", "")).strip()
    where = f"{path}: channel {name!r}"
    try:
        file_unit = parse_unit(text) if text else None
    except BayesfootError as err:
        raise BayesfootError(f"{where}: unit_string: {err}") from err
    map_unit = parse_unit(entry.unit) if entry.unit else None
    if file_unit and file_unit.quantity != entry.quantity:
        raise BayesfootError(f"{where}: wrong units: the file says {text!r} ({file_unit.quantity}), the map's "
                             f"{entry.label()} says {entry.quantity}")
    if file_unit and map_unit and file_unit.factor != map_unit.factor:
        raise BayesfootError(f"{where}: wrong units: the file says {text!r}, the map's {entry.label()} says "
                             f"{entry.unit!r}")
    return file_unit or map_unit or parse_unit(si_unit(entry.quantity))


def _fs(path: Path, name: str, props: dict, cmap: ChannelMap) -> float:
    inc = props.get("wf_increment")
    if inc is None:
        if cmap.frf.fs_hz is None:
            raise BayesfootError(f"{path}: channel {name!r}: no wf_increment property (sampling interval); "
                                 f"give fs_hz in the [frf] table of {cmap.path}")
        return float(cmap.frf.fs_hz)
    inc = float(inc)
    if not (np.isfinite(inc) and inc > 0):
        raise BayesfootError(f"{path}: channel {name!r}: wf_increment {inc!r} s is not a positive interval")
    fs = 1.0 / inc
    if cmap.frf.fs_hz is not None and abs(fs - cmap.frf.fs_hz) > 1e-6 * fs:
        raise BayesfootError(f"{path}: channel {name!r}: sampled at {fs:g} Hz (wf_increment), the map's "
                             f"frf.fs_hz says {cmap.frf.fs_hz:g} Hz")
    return fs


def read_tdms_channels(path: str | Path, cmap: ChannelMap) -> list[TdmsChannel]:
    """Every channel of a TDMS file through the map; unmapped or ambiguous channels raise."""
    path = Path(path)
    tdms = _read(path)
    out = []
    for group in tdms.groups():
        for channel in group.channels():
            name = f"{group.name}/{channel.name}"
            mapped = resolve(cmap, path, [name], repr(name))
            if mapped is None:
                continue
            if mapped.entry.quantity not in TIME_QUANTITIES:
                raise BayesfootError(f"{path}: channel {name!r}: the map's {mapped.entry.label()} is a "
                                     f"{mapped.entry.quantity}, which UFF58 files hold; a TDMS channel is a "
                                     "velocity or an acceleration")
            props = dict(channel.properties)
            unit = _unit(path, name, props, mapped)
            data = np.asarray(channel[:])
            if not np.issubdtype(data.dtype, np.number) or np.iscomplexobj(data):
                raise BayesfootError(f"{path}: channel {name!r}: holds {data.dtype} values, not real numbers")
            data = data.astype(np.float64) * unit.factor
            if data.size == 0 or not np.all(np.isfinite(data)):
                raise BayesfootError(f"{path}: channel {name!r}: empty or has non-finite samples")
            out.append(TdmsChannel(name, mapped, unit, _fs(path, name, props, cmap), data))
    if not out:
        raise BayesfootError(f"{path}: no channel mapped by {cmap.path}")
    return out


def recordings(path: str | Path, channels: list[TdmsChannel]) -> list[tuple[Recording, str, str]]:
    """Group one file's channels by subject and posture into (Recording, subject, posture)."""
    path = Path(path)
    groups: dict[tuple[str, str], list[TdmsChannel]] = {}
    for ch in channels:
        groups.setdefault((ch.mapped.subject, ch.mapped.posture), []).append(ch)
    out = []
    for (subject, posture), chans in groups.items():
        where = f"{path}: subject {subject!r}, posture {posture!r}"
        plates = [c for c in chans if c.mapped.entry.marker == PLATE]
        if len(plates) != 1:
            fault = "no plate channel" if not plates else (
                f"ambiguous plate: channels {plates[0].name!r} and {plates[1].name!r}")
            raise BayesfootError(f"{where}: {fault} (exactly one channel with marker = \"plate\")")
        markers: dict[str, TdmsChannel] = {}
        for c in chans:
            m = c.mapped.entry.marker
            if m == PLATE:
                continue
            if m in markers:
                raise BayesfootError(f"{where}: ambiguous: channels {markers[m].name!r} and {c.name!r} are both "
                                     f"marker {m}")
            markers[m] = c
        if not markers:
            raise BayesfootError(f"{where}: no marker channel besides the plate {plates[0].name!r}")
        plate = plates[0]
        for c in markers.values():
            if c.data.size != plate.data.size or abs(c.fs - plate.fs) > 1e-6 * plate.fs:
                raise BayesfootError(f"{path}: channel {c.name!r}: {c.data.size} samples at {c.fs:g} Hz, the plate "
                                     f"{plate.name!r} has {plate.data.size} at {plate.fs:g} Hz")
        responses = {m: markers[m].data for m in sorted(markers, key=_ORDER.__getitem__)}
        rec = Recording(plate.fs, plate.data, plate.mapped.entry.quantity, responses, str(path))
        out.append((rec, subject, posture))
    return out


def describe_mapping(channels: list[TdmsChannel]) -> list[tuple[tuple[str, str, str], str]]:
    """((subject, posture, marker), text) for each marker channel: what it was mapped from."""
    plates = {(c.mapped.subject, c.mapped.posture): c for c in channels if c.mapped.entry.marker == PLATE}
    out = []
    for c in channels:
        m = c.mapped.entry.marker
        if m == PLATE:
            continue
        p = plates[(c.mapped.subject, c.mapped.posture)]
        out.append(((c.mapped.subject, c.mapped.posture, m),
                    f"channel {c.name!r} ({c.unit.text}) over plate {p.name!r} ({p.mapped.entry.quantity}, "
                    f"{p.unit.text}), {c.fs:g} Hz, {c.data.size / c.fs:.3g} s"))
    return out
