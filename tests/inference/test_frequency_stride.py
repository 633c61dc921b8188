"""Every N-th frequency of the band (``--frequency-stride``), and the residuals' lag-one correlation."""

import json

import arviz as az
import numpy as np
import pytest
import xarray as xr
from shared_runs import read_with_config, sample_config

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig
from bayesfoot.inference.observations import band_edge_note, observations_from_dataset
from bayesfoot.inference.summary import (
    CORRELATED_RESIDUALS,
    _residual_correlation_lines,
    lag_correlation,
    residual_correlation,
)
from bayesfoot.models import get_model

AREAS = get_model("fas8").outputs


def test_stride_keeps_every_nth_frequency_of_the_band(small_dataset):
    ds, _ = small_dataset
    full = observations_from_dataset(ds, "backward", (15.0, 100.0), AREAS)
    for stride in (2, 3):
        obs = observations_from_dataset(ds, "backward", (15.0, 100.0), AREAS, stride=stride)
        np.testing.assert_array_equal(obs.freqs, full.freqs[::stride])
        assert obs.freqs[0] == 15.0  # counted from the band's lowest frequency, not the file's
        np.testing.assert_array_equal(obs.t, full.t[:, ::stride])
        np.testing.assert_array_equal(obs.coherence, full.coherence[:, ::stride])
        # the apparent mass (the same estimator's bins) thinned alike on its own grid
        np.testing.assert_array_equal(obs.freqs_am, full.freqs_am[::stride])
        np.testing.assert_array_equal(obs.am, full.am[..., ::stride])


@pytest.mark.parametrize("stride", [0, -1, 1.5, True, "2"])
def test_bad_strides_are_refused(small_dataset, stride):
    with pytest.raises(BayesfootError, match="stride must be a whole number >= 1"):
        observations_from_dataset(small_dataset[0], "backward", (10.0, 100.0), AREAS, stride=stride)
    with pytest.raises(BayesfootError, match="frequency_stride must be a whole number >= 1"):
        RunConfig(frequency_stride=stride)


def test_a_stride_that_leaves_one_frequency_is_refused(small_dataset):
    with pytest.raises(BayesfootError, match="stride 30 leaves 1 frequency of the band 10-100 Hz"):
        observations_from_dataset(small_dataset[0], "backward", (10.0, 100.0), AREAS, stride=30)


def test_default_is_two_for_one_posture_and_for_the_joint_model():
    assert RunConfig().frequency_stride == 2
    assert RunConfig(posture="all").frequency_stride == 2
    assert RunConfig(frequency_stride=3).frequency_stride == 3
    assert RunConfig(frequency_stride=1).for_job("all", (10.0, 100.0)).frequency_stride == 1  # the user's own
    assert RunConfig.from_json(RunConfig().to_json()) == RunConfig()
    older = json.loads(RunConfig().to_json())
    del older["frequency_stride"]
    assert RunConfig.from_json(json.dumps(older)).frequency_stride == 1  # what a run file before the option used


@pytest.mark.parametrize("toml, expected", [("", 2), ("[model]\nfrequency_stride = 3", 3)])
def test_cli_passes_the_stride(toml, expected):
    assert sample_config(toml=toml).frequency_stride == expected


def test_the_run_fits_and_stores_every_second_frequency(tiny_run_file, small_dataset):
    """The shared tiny run (the default stride): its observed data, coherence and replicated data are on every
    second frequency of the band; the noise-free curves stay on the data's full grid."""
    idata, cfg = read_with_config(tiny_run_file)
    assert cfg.frequency_stride == 2
    f = small_dataset[0]["frequency"].values
    band = f[(f >= cfg.band_hz[0]) & (f <= cfg.band_hz[1])]
    for group, var in (("observed_data", "transmissibility_re"), ("constant_data", "coherence"),
                       ("posterior_predictive", "transmissibility_re")):
        np.testing.assert_array_equal(idata[group][var]["frequency"].values, band[::2])
    np.testing.assert_array_equal(idata.posterior_predictive["frequency_full"].values, f)


def _ar1(rng, rho, shape):
    e = rng.normal(size=shape)
    x = np.empty(shape)
    x[..., 0] = e[..., 0]
    for k in range(1, shape[-1]):
        x[..., k] = rho * x[..., k - 1] + np.sqrt(1 - rho**2) * e[..., k]
    return x


@pytest.mark.parametrize("rho", [0.0, 0.45, -0.3])
def test_lag_correlation_of_ar1_series(rho):
    """An AR(1) series has lag-one correlation ρ. With 100 series of 2000 the estimate's sd is about 0.002 and
    its small-sample bias, about −(1 + 4ρ)/n, under 0.002 (it is −0.03 for the band's 91 frequencies)."""
    x = _ar1(np.random.default_rng(1), rho, (100, 2000)) + 5.0  # an offset, removed per series
    assert lag_correlation(x) == pytest.approx(rho, abs=0.01)


def _fake_run(rng, rho_by_area: dict[str, float], n_s=6, n_f=120):
    """A run file's two groups that ``residual_correlation`` reads: data = curve + AR(1) noise per area."""
    f_full = np.arange(5.0, 5.0 + n_f + 20)
    f = f_full[5:5 + n_f]
    areas = list(rho_by_area)
    curve = np.broadcast_to(rng.normal(size=(n_s, f_full.size, len(areas))),
                            (1, 3, n_s, f_full.size, len(areas)))  # 1 chain x 3 draws, the same curve in each
    noise = np.stack([np.stack([_ar1(rng, r, (n_s, n_f)) for r in rho_by_area.values()], axis=-1)
                      for _ in range(2)])  # (re/im, S, F, A)
    data = [curve[0, 0][:, 5:5 + n_f] + 0.01 * noise[i] for i in range(2)]
    dims_pp = ("chain", "draw", "subject", "frequency_full", "area")
    pp = xr.Dataset({f"t_subject_{p}": (dims_pp, curve) for p in ("re", "im")},
                    coords={"frequency_full": f_full, "area": areas})
    od = xr.Dataset({f"transmissibility_{p}": (("subject", "frequency", "area"), d) for p, d in zip(("re", "im"),
                                                                                                      data)},
                    coords={"frequency": f, "area": areas})
    return az.InferenceData(posterior_predictive=pp, observed_data=od)


def test_residual_correlation_finds_each_areas_own():
    idata = _fake_run(np.random.default_rng(2), {"heel": 0.0, "toes": 0.8, "ankle": 0.45})
    got = residual_correlation(idata)
    assert list(got) == ["heel", "toes", "ankle"]
    for area, want in (("heel", 0.0), ("toes", 0.8), ("ankle", 0.45)):
        assert got[area] == pytest.approx(want, abs=0.06)
    assert got["heel"] < CORRELATED_RESIDUALS < got["ankle"]


@pytest.mark.parametrize("discrepancy, says", [("none", "overstates what they tell"),
                                                ("gain", "this run's discrepancy gain models residuals")])
def test_summary_flags_correlated_areas_only(discrepancy, says):
    """The summary's lines: every area's correlation, and a flag for those at 0.3 or more that are fitted."""
    fake = _fake_run(np.random.default_rng(3), {"heel": 0.0, "toes": 0.8, "ankle": 0.6})
    idata = az.InferenceData(
        posterior=xr.Dataset({"mu": (("chain", "draw"), np.zeros((1, 3)))},
                             attrs={"run_config": json.dumps({"discrepancy": discrepancy})}),
        constant_data=xr.Dataset({"area_fitted": ("area", [1, 1, 0])}, coords={"area": ["heel", "toes", "ankle"]}),
        posterior_predictive=fake.posterior_predictive, observed_data=fake.observed_data)
    lines = _residual_correlation_lines(idata, None)
    assert lines[0].startswith("residual correlation between neighbouring fitted frequencies per area: heel ")
    assert ", toes +0.7" in lines[0] and ", ankle +0.6" in lines[0]
    assert len(lines) == 2 and "toes (+0.7" in lines[1] and "ankle" not in lines[1] and says in lines[1]


def test_a_band_at_the_datas_first_frequencies_gets_a_note():
    f = np.arange(10.0, 161.0)
    for low in (10.0, 11.0):
        note = band_edge_note((low, 100.0), f)
        assert note.startswith(f"note: the band starts at {low:g} Hz, within 2 bins of the data's lowest frequency "
                               "(10 Hz)") and "--band 12 100" in note
    assert band_edge_note((12.0, 100.0), f) is None
    assert band_edge_note((10.0, 100.0), np.array([10.0, 20.0])) is None  # too few frequencies to judge
