"""Raw time series -> H1 transmissibility in the schema (CSV, NPZ, NetCDF recordings)."""

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from data_factories import GRID, SUBJECTS, known_frf, signals, write_csv

from bayesfoot.data import frf_measurements, read_recording, transmissibility
from bayesfoot.errors import BayesfootError


@pytest.mark.parametrize("plate", ["plate_velocity", "plate_acceleration"])
def test_csv_recording_gives_known_frf(tmp_path, plate):
    rec = read_recording(write_csv(tmp_path / "r.csv", plate))
    assert rec.fs == pytest.approx(512.0) and rec.plate_kind == plate.split("_")[1]
    assert list(rec.responses) == ["H1", "M4"]  # marker names are matched case-insensitively
    ds = frf_measurements([(rec, "S1", "neutral")], SUBJECTS, freqs=GRID)
    t = transmissibility(ds).sel(subject="S1", posture="neutral")
    np.testing.assert_allclose(t.sel(location="H1"), known_frf(GRID), rtol=0.02, atol=0.01)
    np.testing.assert_allclose(t.sel(location="M4"), 1.0, atol=0.01)
    assert float(ds["coherence"].min()) > 0.95
    assert "overlap=0.75" in ds.attrs["frf_welch"]


def test_npz_and_netcdf_recordings(tmp_path):
    t, x, _, y = signals()
    np.savez(tmp_path / "r.npz", fs=512.0, plate_velocity=x, H1=y[0])
    xr.Dataset({"plate_velocity": ("time", x), "H1": ("time", y[0])},
               coords={"time": t}).to_netcdf(tmp_path / "r.nc")
    a = read_recording(tmp_path / "r.npz")
    b = read_recording(tmp_path / "r.nc")
    np.testing.assert_array_equal(a.responses["H1"], b.responses["H1"])
    assert a.fs == pytest.approx(b.fs)


def test_two_postures_in_one_dataset(tmp_path):
    r1 = read_recording(write_csv(tmp_path / "a.csv", fn=40.0))
    r2 = read_recording(write_csv(tmp_path / "b.csv", fn=60.0))
    ds = frf_measurements([(r1, "S1", "neutral"), (r2, "S1", "forward")], SUBJECTS, freqs=GRID)
    t = np.abs(transmissibility(ds).sel(subject="S1", location="H1"))
    assert float(t["frequency"][int(t.sel(posture="forward").argmax("frequency"))]) > float(
        t["frequency"][int(t.sel(posture="neutral").argmax("frequency"))]) + 10


@pytest.mark.parametrize("kind, match", [
    ("unknown marker", "variable 'T9P9': unknown marker"),
    ("two plates", "need exactly one of them"),
    ("no plate", "need exactly one of them"),
    ("uneven time", "uniformly spaced"),
    ("nan", "column 'H1': row 12 holds '', not a finite number"),
])
def test_bad_recordings(tmp_path, kind, match):
    path = write_csv(tmp_path / "r.csv")
    df = pd.read_csv(path)
    if kind == "unknown marker":
        df["T9P9"] = 0.0
    elif kind == "two plates":
        df["plate_acceleration"] = 0.0
    elif kind == "no plate":
        df = df.drop(columns="plate_velocity")
    elif kind == "uneven time":
        df.loc[100, "time_s"] += 0.001
    elif kind == "nan":
        df.loc[10, "H1"] = np.nan
    df.to_csv(path, index=False)
    with pytest.raises(BayesfootError, match=match) as err:
        read_recording(path)
    assert str(err.value).startswith(str(path))


def test_incomplete_recordings(tmp_path):
    rec = read_recording(write_csv(tmp_path / "a.csv"))
    two = {**SUBJECTS, "S2": dict(SUBJECTS["S1"])}
    with pytest.raises(BayesfootError, match="no recording for subject 'S2', posture 'neutral'"):
        frf_measurements([(rec, "S1", "neutral"), (rec, "S2", "forward"),
                          (rec, "S1", "forward")], two, freqs=GRID)
    with pytest.raises(BayesfootError, match="second recording"):
        frf_measurements([(rec, "S1", "neutral"), (rec, "S1", "neutral")], SUBJECTS, freqs=GRID)
    with pytest.raises(BayesfootError, match="not in the subjects table"):
        frf_measurements([(rec, "S9", "neutral")], SUBJECTS, freqs=GRID)
    with pytest.raises(BayesfootError, match="unknown time-series format"):
        read_recording(tmp_path / "a.txt")


@pytest.mark.parametrize("plate", ["plate_velocity", "plate_acceleration"])
def test_velocity_plates_give_the_estimators_kernel_moments(tmp_path, plate):
    from bayesfoot.data import load_measurements, save_measurements
    from bayesfoot.data.estimator import dataset_kernel_moments
    from bayesfoot.inference.observations import frf_stencil

    rec = read_recording(write_csv(tmp_path / "r.csv", plate, fn=30.0))
    ds = frf_measurements([(rec, "S1", "neutral")], SUBJECTS, freqs=GRID)
    moments = dataset_kernel_moments(load_measurements(save_measurements(ds, tmp_path / "d.nc")))
    if plate == "plate_acceleration":  # integrating the plate changes the kernel; not modelled
        assert moments is None
        return
    assert moments.shape == (2, GRID.size)
    h1 = transmissibility(ds).sel(subject="S1", posture="neutral", location="H1").values
    nodes, w = frf_stencil(GRID, moments, 1.0)
    raw = np.abs(h1 / known_frf(GRID, 30.0) - 1)
    seen = np.abs(h1 / (w @ known_frf(nodes, 30.0)) - 1)
    assert np.sqrt(np.mean(seen**2)) < 0.5 * np.sqrt(np.mean(raw**2))  # the rest is the recording's noise
