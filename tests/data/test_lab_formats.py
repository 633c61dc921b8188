"""A lab's own files: SYNTHETIC TDMS time series and UFF58 FRFs through a channel map into the schema."""

import re
from pathlib import Path

import numpy as np
import pytest
from data_factories import GRID, known_frf
from lab_factories import (
    AM_FREQS,
    UFF_FREQS,
    frf_set,
    sdof,
    tdms_map,
    uff_map,
    uff_sets,
    write_tdms,
    write_uff,
)

from bayesfoot.data import apparent_mass, detect_format, import_lab_files, read_channel_map, transmissibility
from bayesfoot.errors import BayesfootError

H1_TOL = 0.02  # the H1 estimate within 2 % of the known FRF in the test band


def _tdms_files(tmp_path, plate="acceleration", layout=(("P01", "neutral"),), **kw):
    files = {}
    for s, p in layout:
        name = f"synthetic_{s}_{p}.tdms"
        write_tdms(tmp_path / name, plate=plate, **kw)
        files[name] = (s, p)
    return [tmp_path / n for n in files], files


# ------------------------------------------------------------------ TDMS
def test_tdms_import_recovers_known_frf(tmp_path):
    layout = (("P01", "neutral"), ("P01", "forward"), ("P02", "neutral"), ("P02", "forward"))
    paths, files = _tdms_files(tmp_path, layout=layout)
    ds, fmt, lines = import_lab_files(paths[::-1], tdms_map(tmp_path, files))
    assert fmt == "TDMS" and ds.attrs["synthetic"] == 1
    assert list(ds.subject.values) == ["P01", "P02"] and list(ds.posture.values) == ["neutral", "forward"]
    assert list(ds.location.values) == ["M4", "H1"]  # the thesis's order
    np.testing.assert_allclose(ds.frequency.values, GRID)
    np.testing.assert_allclose(ds.body_mass_kg.values, [70.0, 75.0])
    t = transmissibility(ds)
    err = np.abs(t.sel(location="H1").values / known_frf(GRID) - 1)
    assert err.max() < H1_TOL  # LDV1 was written in mm/s, the plate as an acceleration: both converted
    assert np.abs(t.sel(location="M4").values - 1).max() < H1_TOL
    assert float(ds.coherence.min()) > 0.95
    assert len(lines) == 8 and lines[1].startswith("P01 neutral H1: channel 'Sweep/LDV1' (mm/s)")
    assert "frf_moment1_re" not in ds  # an acceleration plate: the kernel's moments are not modelled


def test_tdms_velocity_plate_keeps_kernel_moments(tmp_path):
    paths, files = _tdms_files(tmp_path, plate="velocity")
    ds, _, _ = import_lab_files(paths, tdms_map(tmp_path, files, plate="velocity"))
    err = np.abs(transmissibility(ds).sel(location="H1").values[0, 0] / known_frf(GRID) - 1)
    assert err.max() < H1_TOL and "frf_moment1_re" in ds


def test_tdms_unit_from_map_when_file_has_none(tmp_path):
    paths, files = _tdms_files(tmp_path, units={"LDV1": ""})  # LDV1 holds mm/s but does not say so
    ds, _, _ = import_lab_files(paths, tdms_map(tmp_path, files))  # no unit anywhere: taken as SI, m/s
    ratio = transmissibility(ds).sel(location="H1").values[0, 0] / known_frf(GRID)
    np.testing.assert_allclose(np.abs(ratio), 1000.0, rtol=H1_TOL)
    m = tdms_map(tmp_path, files)
    m.write_text(m.read_text().replace('marker = "h1"', 'marker = "h1"\nunit = "mm/s"'))
    ds, _, _ = import_lab_files(paths, m)
    assert np.abs(transmissibility(ds).sel(location="H1").values[0, 0] / known_frf(GRID) - 1).max() < H1_TOL


def _error(paths, cmap) -> str:
    with pytest.raises(BayesfootError) as info:
        import_lab_files(paths, cmap)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_tdms_unmapped_channel_is_refused_then_ignored(tmp_path):
    paths, files = _tdms_files(tmp_path, extra=("Trigger",))
    msg = _error(paths, tdms_map(tmp_path, files))
    assert msg.startswith(str(paths[0])) and "'Sweep/Trigger'" in msg and "not in the channel map" in msg
    ignore = '\n[[channel]]\nchannel = "Sweep/Trigger"\nignore = true\n'
    ds, _, lines = import_lab_files(paths, tdms_map(tmp_path, files, extra=ignore))
    assert len(lines) == 2 and "Trigger" not in " ".join(lines)


def test_tdms_ambiguous_mapping_is_refused(tmp_path):
    paths, files = _tdms_files(tmp_path, extra=("Trigger",))
    twice = f'\n[[channel]]\nchannel = "Sweep/LDV1"\nfile = "{paths[0].name}"\nmarker = "L4"\nquantity = "velocity"\n'
    msg = _error(paths, tdms_map(tmp_path, files, extra=twice + '[[channel]]\nchannel = "Sweep/Trigger"\n'
                                                       'ignore = true\n'))
    assert "'Sweep/LDV1'" in msg and "ambiguous" in msg and "channel[2]" in msg and "channel[4]" in msg
    same_marker = '\n[[channel]]\nchannel = "Sweep/Trigger"\nmarker = "H1"\nquantity = "velocity"\n'
    msg = _error(paths, tdms_map(tmp_path, files, extra=same_marker))
    assert "ambiguous" in msg and "'Sweep/LDV1'" in msg and "'Sweep/Trigger'" in msg and "marker H1" in msg


@pytest.mark.parametrize(("units", "plate_kind", "fault"), [
    ({"LDV1": "m/s^2"}, "acceleration", "'Sweep/LDV1': wrong units"),
    ({"Plate": "m/s"}, "acceleration", "'Sweep/Plate': wrong units"),
    ({"Plate": "V"}, "acceleration", "'Sweep/Plate': unit_string: unit 'V' is not a velocity"),
])
def test_tdms_wrong_units_are_refused(tmp_path, units, plate_kind, fault):
    paths, files = _tdms_files(tmp_path, units=units)
    msg = _error(paths, tdms_map(tmp_path, files, plate=plate_kind))
    assert msg.startswith(str(paths[0])) and fault in msg


def test_map_refuses_an_acceleration_marker(tmp_path):
    paths, files = _tdms_files(tmp_path)
    m = tdms_map(tmp_path, files)
    m.write_text(m.read_text().replace('marker = "h1"\nquantity = "velocity"', 'marker = "h1"\n'
                                                                              'quantity = "acceleration"'))
    msg = _error(paths, m)
    assert msg.startswith(str(m)) and "channel[2]" in msg and "must be velocities" in msg


def test_tdms_missing_subject_is_refused(tmp_path):
    paths, files = _tdms_files(tmp_path, layout=(("P09", "neutral"),))
    msg = _error(paths, tdms_map(tmp_path, files))
    assert msg.startswith(str(paths[0])) and "'Sweep/Plate'" in msg and "subject 'P09' is not in" in msg
    msg = _error(paths, tdms_map(tmp_path, {}))
    assert "'Sweep/Plate'" in msg and "no subject" in msg


# ------------------------------------------------------------------ UFF58
def _uff_files(tmp_path, layout=(("P01", "neutral"), ("P02", "neutral")), **kw):
    files = {}
    for s, p in layout:
        name = f"synthetic_{s}_{p}.uff"
        write_uff(tmp_path / name, uff_sets(mass_kg=70.0 if s == "P01" else 80.0, **kw))
        files[name] = (s, p)
    return [tmp_path / n for n in files], files


def test_uff_import_gives_the_exact_frf_coherence_and_apparent_mass(tmp_path):
    paths, files = _uff_files(tmp_path)
    ds, fmt, lines = import_lab_files(paths, uff_map(tmp_path, files))
    assert fmt == "UFF58" and ds.attrs["synthetic"] == 1
    f = ds.frequency.values
    np.testing.assert_allclose(f, UFF_FREQS[1:])  # 0 Hz dropped
    t = transmissibility(ds)
    assert list(ds.location.values) == ["T1P1", "H1"]
    assert np.abs(t.sel(location="H1").values / sdof(f) - 1).max() < H1_TOL
    assert np.abs(t.sel(location="T1P1").values / sdof(f, 1.3 * 60.0) - 1).max() < 1e-6
    np.testing.assert_allclose(ds.coherence.sel(location="H1"), 0.97)
    np.testing.assert_allclose(ds.coherence.sel(location="T1P1"), 0.95)
    am = apparent_mass(ds)
    assert am.dims == ("subject", "posture", "frequency_am")
    # force / acceleration in kg over 2 feet x M/2: the body's normalised apparent mass, for either mass
    np.testing.assert_allclose(am.values[:, 0], np.stack([sdof(AM_FREQS[1:], 5.0, 0.4)] * 2), rtol=1e-9)
    assert sum("P01 neutral" in x for x in lines) == 3 and sum(x.startswith("skipped") for x in lines) == 2
    assert "normalised by 2 x M/2 = 80 kg" in " ".join(lines)


def test_uff_velocity_over_acceleration_is_converted(tmp_path):
    paths, files = _uff_files(tmp_path, layout=(("P01", "backward"),), velocity_over_acceleration=True)
    ds, _, _ = import_lab_files(paths, uff_map(tmp_path, files))
    f = ds.frequency.values
    assert np.abs(transmissibility(ds).sel(location="H1").values[0, 0] / sdof(f) - 1).max() < H1_TOL


def test_uff_wrong_units_are_refused(tmp_path):
    path = write_uff(tmp_path / "a.uff", [frf_set(101, "NONE", sdof(UFF_FREQS), UFF_FREQS, num=9, den=11)])
    msg = _error([path], uff_map(tmp_path, {"a.uff": ("P01", "neutral")}, missing_coherence="missing_coherence = 1"))
    assert msg.startswith(f"{path} dataset 1, node 101") and "wrong units for a transmissibility" in msg
    assert "reaction force over velocity" in msg


def test_uff_missing_coherence_is_refused_unless_the_map_sets_it(tmp_path):
    paths, files = _uff_files(tmp_path, layout=(("P01", "neutral"),), coherence=False, am=False)
    msg = _error(paths, uff_map(tmp_path, files))
    assert "node 102 ('T1P1')" in msg and "no coherence dataset" in msg
    ds, _, _ = import_lab_files(paths, uff_map(tmp_path, files, missing_coherence="missing_coherence = 0.9"))
    np.testing.assert_allclose(ds.coherence, 0.9)
    assert "apparent_mass_re" not in ds


def test_uff_apparent_mass_needs_feet_or_a_unit(tmp_path):
    paths, files = _uff_files(tmp_path, layout=(("P01", "neutral"),))
    msg = _error(paths, uff_map(tmp_path, files, feet=None))
    assert "node 900" in msg and "feet = 1 or 2" in msg
    msg = _error(paths, uff_map(tmp_path, files, am_unit="1"))
    assert "node 900" in msg and "wrong units" in msg
    f = UFF_FREQS
    path = write_uff(tmp_path / "b.uff", [*uff_sets(am=False),
                                          frf_set(900, "NONE", sdof(f, 5.0, 0.4), f, num=0, den=0)])
    cmap = uff_map(tmp_path, {"b.uff": ("P02", "neutral")}, feet=None, am_unit="1")
    ds, _, _ = import_lab_files([path], cmap)
    np.testing.assert_allclose(apparent_mass(ds).values[0, 0], sdof(f[1:], 5.0, 0.4), rtol=1e-9)


def test_uff_unmapped_node_is_refused(tmp_path):
    paths, files = _uff_files(tmp_path, layout=(("P01", "neutral"),))
    write_uff(paths[0], [*uff_sets(), frf_set(103, "NONE", sdof(UFF_FREQS), UFF_FREQS)])
    msg = _error(paths, uff_map(tmp_path, files))
    assert msg.startswith(str(paths[0])) and "node 103" in msg and "not in the channel map" in msg


# ------------------------------------------------------------------ formats and the map
def test_format_is_read_from_the_content(tmp_path):
    tdms_as_uff = write_tdms(tmp_path / "rec.uff")
    assert detect_format(tdms_as_uff) == "TDMS"
    assert detect_format(write_uff(tmp_path / "frf.txt", uff_sets(am=False))) == "UFF58"
    (tmp_path / "x.csv").write_text("time,plate_velocity\n0,1\n")
    with pytest.raises(BayesfootError, match="unknown format"):
        detect_format(tmp_path / "x.csv")
    (tmp_path / "u15.unv").write_text("    -1\n    15\n         1         0         0        11  0.0  0.0  0.0\n"
                                      "    -1\n")
    with pytest.raises(BayesfootError, match="without dataset 58"):
        detect_format(tmp_path / "u15.unv")


def test_mixed_formats_are_refused(tmp_path):
    t = write_tdms(tmp_path / "a.tdms")
    u = write_uff(tmp_path / "b.uff", uff_sets())
    msg = _error([t, u], tdms_map(tmp_path, {}))
    assert msg.startswith(str(u)) and "mixed formats" in msg and "UFF58" in msg and "TDMS" in msg


@pytest.mark.parametrize(("edit", "fault"), [
    (("synthetic = true", "synthetic = true\ncolour = 1"), "top level: unknown key 'colour'"),
    (("body_mass_kg = 70.0", "height_cm = 170"), "subjects.P01: body_mass_kg missing"),
    (("body_mass_kg = 70.0", "body_mass_kg = 0"), "subjects.P01.body_mass_kg: 0 kg is outside"),
    (('posture = "neutral"', 'posture = "sitting"'), "unknown posture 'sitting'"),
    (('marker = "h1"', 'marker = "T9P9"'), "channel[2] ('Sweep/LDV1').marker: unknown marker 'T9P9'"),
    (('marker = "h1"', 'marker = "h1"\nunit = "m/s^2"'), "is an acceleration unit but the quantity is velocity"),
])
def test_channel_map_faults_are_one_line(tmp_path, edit, fault):
    m = tdms_map(tmp_path, {"a.tdms": ("P01", "neutral")})
    m.write_text(m.read_text().replace(*edit, 1))
    with pytest.raises(BayesfootError) as info:
        read_channel_map(m)
    assert str(info.value).startswith(str(m)) and fault in str(info.value) and "\n" not in str(info.value)


def test_the_channel_maps_of_docs_data_md_read(tmp_path):
    text = (Path(__file__).resolve().parents[2] / "docs" / "data.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 2
    maps = []
    for i, block in enumerate(blocks):
        (tmp_path / f"m{i}.toml").write_text(block)
        maps.append(read_channel_map(tmp_path / f"m{i}.toml"))
    tdms_doc, uff_doc = maps
    assert tdms_doc.subjects["P02"]["sex"] == "F" and tdms_doc.files["P01_neutral.tdms"]["posture"] == "neutral"
    assert [c.marker for c in tdms_doc.channels] == ["plate", "H1", "T1P1", None]
    assert [c.channel for c in uff_doc.channels] == [101, "toe1", 900] and uff_doc.channels[2].feet == 2
