"""Area averaging (complex mean of an area's markers) and band selection."""

import json

import numpy as np
import pytest
from data_factories import make_dataset

from bayesfoot.data import AREA_MARKERS, AREAS, area_average, select_band, transmissibility
from bayesfoot.errors import BayesfootError


def test_area_average_is_complex_mean_of_markers(small_ds):
    out = area_average(small_ds)
    assert list(out["location"].values) == list(AREAS)
    assert list(out["area"].values) == list(AREAS)
    t = transmissibility(small_ds)
    for area in AREAS:
        expected = t.sel(location=list(AREA_MARKERS[area])).mean("location")
        np.testing.assert_allclose(transmissibility(out).sel(location=area), expected)
        np.testing.assert_allclose(
            out["coherence"].sel(location=area),
            small_ds["coherence"].sel(location=list(AREA_MARKERS[area])).mean("location"))
    assert json.loads(out.attrs["area_markers"])["ankle"] == ["M4", "L4"]
    # subject coordinates and apparent mass are carried over
    np.testing.assert_array_equal(out["body_mass_kg"], small_ds["body_mass_kg"])
    np.testing.assert_array_equal(out["apparent_mass_re"], small_ds["apparent_mass_re"])


def test_markers_of_no_area_are_dropped_and_partial_areas_use_what_is_there():
    ds = make_dataset(markers=("T1P2", "M3", "H1", "M4"))
    out = area_average(ds)
    assert list(out["location"].values) == ["heel", "ankle"]
    np.testing.assert_allclose(transmissibility(out).sel(location="ankle"),
                               transmissibility(ds).sel(location="M4"))


def test_area_average_of_areas_is_identity():
    ds = make_dataset(markers=tuple(AREAS))
    out = area_average(ds)
    np.testing.assert_array_equal(out["transmissibility_re"], ds["transmissibility_re"])


def test_area_average_errors():
    with pytest.raises(BayesfootError, match="no marker that belongs to an area"):
        area_average(make_dataset(markers=("M3", "L3")))
    with pytest.raises(BayesfootError, match="is an area and the dataset also has its markers"):
        area_average(make_dataset(markers=("heel", "H1")))


def test_select_band(small_ds):
    out = select_band(small_ds, 10.0, 100.0)
    f = out["frequency"].values
    assert f[0] == 10.0 and f[-1] <= 100.0 and f.size == np.sum(small_ds["frequency"] <= 100)
    assert out.attrs["band_hz"] == [10.0, 100.0]
    assert out.sizes["frequency_am"] == small_ds.sizes["frequency_am"]


@pytest.mark.parametrize("band, match", [((100.0, 10.0), "fmin < fmax"),
                                         ((200.0, 300.0), "holds 0"),
                                         ((float("nan"), 10.0), "fmin < fmax")])
def test_select_band_errors(small_ds, band, match):
    with pytest.raises(BayesfootError, match=match):
        select_band(small_ds, *band)
