"""SYNTHETIC lab files for the TDMS / UFF58 import tests, written with npTDMS's and pyuff's own writers.

The system is a single-d.o.f. base-excited oscillator with a known FRF,
T(f) = (1 + 2 i zeta r) / (1 - r^2 + 2 i zeta r), r = f / fn. TDMS files hold
its time series under a sweep (exact frequency-domain filtering,
``data_factories.signals``); UFF58 files hold the exact FRF.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from data_factories import CFG, signals

FN, ZETA = 40.0, 0.15  # data_factories.known_frf's defaults
UFF_FN, UFF_ZETA = 60.0, 0.10
UFF_FREQS = np.arange(0.0, 200.0 + 0.25, 0.5)  # with 0 Hz, as an analyser exports it
AM_FREQS = np.arange(0.0, 20.0 + 0.125, 0.25)


def sdof(f, fn=UFF_FN, zeta=UFF_ZETA):
    r = np.asarray(f) / fn
    return (1 + 2j * zeta * r) / (1 - r**2 + 2j * zeta * r)


def body_am_kg(f, mass_kg=70.0, fn=5.0, zeta=0.4):
    """Apparent mass [kg] of a mass on a spring-damper, driven at its base."""
    return mass_kg * sdof(f, fn, zeta)


def write_tdms(path: Path, *, plate="acceleration", units=None, extra=(), fn=FN, group="Sweep") -> Path:
    """One SYNTHETIC recording: plate, LDV1 (marker with the known FRF, in mm/s), LDV2 (moves with the plate)."""
    from nptdms import ChannelObject, RootObject, TdmsWriter

    _, x, acc, y = signals(fn)
    units = {"Plate": "m/s^2" if plate == "acceleration" else "m/s", "LDV1": "mm/s", "LDV2": "m/s", **(units or {})}
    data = {"Plate": acc if plate == "acceleration" else x, "LDV1": 1e3 * y[0], "LDV2": y[1]}
    data.update({name: np.zeros(x.size) for name in extra})
    objects = [RootObject({"description": "SYNTHETIC test recording (bayesfoot tests)"})]
    for name, values in data.items():
        props = {"wf_increment": 1.0 / CFG.fs}
        if units.get(name):
            props["unit_string"] = units[name]
        objects.append(ChannelObject(group, name, values, properties=props))
    with TdmsWriter(str(path)) as writer:
        writer.write_segment(objects)
    return path


def tdms_map(tmp_path: Path, files: dict[str, tuple[str, str]], *, extra: str = "", plate="acceleration",
             subjects=("P01", "P02")) -> Path:
    """A channel map for ``write_tdms`` files: {file name: (subject, posture)}."""
    lines = ["synthetic = true", "", "[frf]", "fmin_hz = 12", "fmax_hz = 150", "", "[subjects]"]
    lines += [f"{s} = {{ body_mass_kg = {70.0 + 5 * i}, sex = \"M\" }}" for i, s in enumerate(subjects)]
    for name, (s, p) in files.items():
        lines += ["", "[[file]]", f"name = \"{name}\"", f"subject = \"{s}\"", f"posture = \"{p}\""]
    for ch, marker, q in (("Plate", "plate", plate), ("LDV1", "h1", "velocity"), ("LDV2", "M4", "velocity")):
        lines += ["", "[[channel]]", f"channel = \"Sweep/{ch}\"", f"marker = \"{marker}\"", f"quantity = \"{q}\""]
    path = tmp_path / "map.toml"
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def frf_set(node, name, data, x, *, func_type=4, num=11, den=11):
    import pyuff

    return pyuff.prepare_58(
        func_type=func_type, rsp_node=node, rsp_dir=3, ref_node=1, ref_dir=3, data=data, x=x,
        id1="SYNTHETIC bayesfoot test", rsp_ent_name=name, ref_ent_name="plate", abscissa_spacing=1,
        abscissa_spec_data_type=18, ordinate_spec_data_type=num, orddenom_spec_data_type=den)


def write_uff(path: Path, sets) -> Path:
    import pyuff

    pyuff.UFF(str(path)).write_sets(list(sets), mode="overwrite")
    return path


def uff_sets(*, fn=UFF_FN, coherence=True, am=True, mass_kg=70.0, velocity_over_acceleration=False):
    """Datasets 58 of one subject and posture: H1 (node 101), T1P1 (node 'T1P1'), coherence, apparent mass."""
    f = UFF_FREQS
    h = sdof(f, fn)
    w = 2j * np.pi * f
    h1 = frf_set(101, "NONE", h, f)
    if velocity_over_acceleration:  # marker velocity / plate acceleration = H / (i omega)
        safe = np.where(f > 0, w, 1.0)
        h1 = frf_set(101, "NONE", np.where(f > 0, h / safe, 0.0), f, num=11, den=12)
    sets = [h1, frf_set(102, "T1P1", sdof(f, 1.3 * fn), f, num=12, den=12)]
    if coherence:
        sets += [frf_set(101, "NONE", np.full(f.size, 0.97), f, func_type=6, num=0, den=0),
                 frf_set(102, "T1P1", np.full(f.size, 0.95), f, func_type=6, num=0, den=0)]
    sets.append(frf_set(101, "NONE", np.abs(h) ** 2, f, func_type=2, num=11, den=11))  # auto spectrum: skipped
    if am:
        sets.append(frf_set(900, "NONE", body_am_kg(AM_FREQS, mass_kg), AM_FREQS, num=9, den=12))
    return sets


def uff_map(tmp_path: Path, files: dict[str, tuple[str, str]], *, extra: str = "", am_unit: str = "",
            feet: int | None = 2, missing_coherence: str = "") -> Path:
    lines = ["synthetic = true", missing_coherence, "", "[subjects]", "P01 = { body_mass_kg = 70.0 }",
             "P02 = { body_mass_kg = 80.0 }"]
    for name, (s, p) in files.items():
        lines += ["", "[[file]]", f"name = \"{name}\"", f"subject = \"{s}\"", f"posture = \"{p}\""]
    lines += ["", "[[channel]]", "channel = 101", "marker = \"H1\"", "quantity = \"transmissibility\""]
    lines += ["", "[[channel]]", "channel = \"T1P1\"", "marker = \"t1p1\"", "quantity = \"transmissibility\""]
    lines += ["", "[[channel]]", "channel = 900", "quantity = \"apparent_mass\""]
    if feet is not None:
        lines.append(f"feet = {feet}")
    if am_unit:
        lines.append(f"unit = \"{am_unit}\"")
    path = tmp_path / "map.toml"
    path.write_text("\n".join(lines) + "\n" + extra)
    return path
