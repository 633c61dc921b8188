"""Schema validation and NetCDF I/O: round trips, determinism and clear errors."""

import hashlib

import numpy as np
import pytest
from data_factories import make_dataset

from bayesfoot.data import load_measurements, save_measurements, validate
from bayesfoot.data.io import write_netcdf
from bayesfoot.data.schema import MARKER_AREA
from bayesfoot.errors import BayesfootError


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_round_trip_preserves_values_and_metadata(small_ds, tmp_path):
    path = save_measurements(small_ds, tmp_path / "m.nc")
    back = load_measurements(path)
    for name in small_ds.data_vars:
        np.testing.assert_array_equal(back[name].values, small_ds[name].values)
    assert list(back["location"].values) == list(small_ds["location"].values)
    assert [str(a) for a in back["area"].values] == [MARKER_AREA[m] for m in back["location"].values]
    assert back["body_mass_kg"].attrs["units"] == "kg"
    assert back["frequency"].attrs["units"] == "Hz"
    assert back.attrs["synthetic"] == 0 and back.attrs["title"] == "test data"


def test_same_dataset_gives_identical_bytes(small_ds, tmp_path):
    a = save_measurements(small_ds, tmp_path / "a.nc")
    b = save_measurements(small_ds, tmp_path / "b.nc")
    assert _sha(a) == _sha(b)


def test_dimension_order_is_canonicalised(small_ds):
    ds = small_ds.transpose("frequency", "location", "posture", "subject", ...)
    out = validate(ds)
    assert out["coherence"].dims == ("subject", "posture", "location", "frequency")


def test_area_only_dataset_is_valid():
    ds = make_dataset(markers=("heel", "ankle", "midfoot", "forefoot", "toes"))
    assert [str(a) for a in validate(ds)["area"].values] == list(ds["location"].values)


def test_rounding_above_one_in_coherence_is_clipped(small_ds):
    ds = small_ds.copy(deep=True)
    ds["coherence"][0, 0, 0, 0] = 1 + 1e-12
    assert float(validate(ds)["coherence"].max()) == 1.0


def _write_raw(ds, path):
    """Write without validation (what another tool might produce)."""
    write_netcdf(ds, path)
    return path


def _corrupt(kind, ds):
    ds = ds.copy(deep=True)
    if kind == "missing variable":
        ds = ds.drop_vars("coherence")
    elif kind == "nan":
        ds["transmissibility_re"][1, 0, 3, 5] = np.nan
    elif kind == "coherence > 1":
        ds["coherence"][0, 0, 2, 4] = 1.3
    elif kind == "coherence < 0":
        ds["coherence"][0, 0, 2, 4] = -0.2
    elif kind == "decreasing frequencies":
        f = ds["frequency"].values.copy()
        f[[3, 4]] = f[[4, 3]]
        ds = ds.assign_coords(frequency=f)
    elif kind == "non-positive frequency":
        f = ds["frequency"].values.copy()
        f[0] = 0.0
        ds = ds.assign_coords(frequency=f)
    elif kind == "unknown marker":
        locs = [str(x) for x in ds["location"].values]
        locs[5] = "T9P9"
        ds = ds.drop_vars("area").assign_coords(location=locs)
    elif kind == "body mass 0":
        ds = ds.assign_coords(body_mass_kg=("subject", [0.0, 70.0]))
    elif kind == "missing body mass":
        ds = ds.drop_vars("body_mass_kg")
    elif kind == "duplicate subject":
        ds = ds.assign_coords(subject=["P00", "P00"])
    elif kind == "wrong area":
        areas = [str(a) for a in ds["area"].values]
        areas[-1] = "toes"  # H1 is the heel
        ds = ds.assign_coords(area=("location", areas))
    elif kind == "unknown posture":
        ds = ds.assign_coords(posture=["sitting"])
    elif kind == "bad sex":
        ds = ds.assign_coords(sex=("subject", ["F", "X"]))
    elif kind == "half apparent mass":
        ds = ds.drop_vars("apparent_mass_im")
    elif kind == "nan apparent mass":
        ds["apparent_mass_re"][0, 0, 3] = np.nan
    elif kind == "synthetic flag":
        ds.attrs["synthetic"] = 7
    return ds


CASES = {
    # kind: (variable named in the message, words of the fault)
    "missing variable": ("coherence", "missing"),
    "nan": ("transmissibility_re", "non-finite"),
    "coherence > 1": ("coherence", "outside [0, 1]"),
    "coherence < 0": ("coherence", "outside [0, 1]"),
    "decreasing frequencies": ("frequency", "not strictly increasing"),
    "non-positive frequency": ("frequency", "positive"),
    "unknown marker": ("location", "unknown marker 'T9P9'"),
    "body mass 0": ("body_mass_kg", "outside the physical range"),
    "missing body mass": ("body_mass_kg", "missing"),
    "duplicate subject": ("subject", "duplicate subject 'P00'"),
    "wrong area": ("area", "'H1' is in area 'heel'"),
    "unknown posture": ("posture", "unknown posture 'sitting'"),
    "bad sex": ("sex", "'X'"),
    "half apparent mass": ("apparent_mass_im", "missing"),
    "nan apparent mass": ("apparent_mass_re", "non-finite"),
    "synthetic flag": ("synthetic", "must be 0 or 1"),
}


@pytest.mark.parametrize("kind", list(CASES))
def test_bad_file_gets_one_clear_message(kind, small_ds, tmp_path):
    path = _write_raw(_corrupt(kind, small_ds), tmp_path / "bad.nc")
    with pytest.raises(BayesfootError) as err:
        load_measurements(path)
    msg = str(err.value)
    variable, fault = CASES[kind]
    assert "\n" not in msg
    assert msg.startswith(str(path)), msg
    assert f"'{variable}'" in msg, msg
    assert fault in msg, msg


def test_nan_message_says_where(small_ds, tmp_path):
    path = _write_raw(_corrupt("nan", small_ds), tmp_path / "bad.nc")
    with pytest.raises(BayesfootError, match=r"subject=P01, posture=neutral, location=T2P1"):
        load_measurements(path)


def test_truncated_file(small_ds, tmp_path):
    good = save_measurements(small_ds, tmp_path / "good.nc")
    data = good.read_bytes()
    bad = tmp_path / "truncated.nc"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(BayesfootError, match=r"truncated\.nc: cannot be read as NetCDF"):
        load_measurements(bad)


def test_not_netcdf_and_missing_file(tmp_path):
    text = tmp_path / "notes.nc"
    text.write_text("hello")
    with pytest.raises(BayesfootError, match="cannot be read as NetCDF"):
        load_measurements(text)
    with pytest.raises(BayesfootError, match="file not found"):
        load_measurements(tmp_path / "nope.nc")


def test_invalid_dataset_is_not_written(small_ds, tmp_path):
    target = tmp_path / "out.nc"
    with pytest.raises(BayesfootError, match="coherence"):
        save_measurements(_corrupt("coherence > 1", small_ds), target)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_leaves_old_file_and_no_temp(small_ds, tmp_path, monkeypatch):
    target = save_measurements(small_ds, tmp_path / "out.nc")
    before = _sha(target)

    def boom(self, *args, **kwargs):
        path = args[0]
        with open(path, "wb") as fh:  # a partial file, then a failure
            fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(type(small_ds), "to_netcdf", boom)
    with pytest.raises(BayesfootError, match="disk full"):
        save_measurements(small_ds, target)
    assert _sha(target) == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.nc"]


def test_write_into_missing_directory(small_ds, tmp_path):
    with pytest.raises(BayesfootError, match="does not exist"):
        save_measurements(small_ds, tmp_path / "no" / "out.nc")
