"""The synthetic reference cohort: anthropometry, truth, noise model, determinism.

Most checks read the shipped default cohort (seed 2018); the expensive
regeneration of the whole cohort happens once, in the reproducibility test.
"""

import hashlib
import json

import numpy as np
import pytest

from bayesfoot._reference import thesis
from bayesfoot.data import (
    AREAS,
    MARKERS,
    CohortConfig,
    load_default_cohort,
    load_measurements,
    save_measurements,
    simulate_cohort,
    transmissibility,
)
from bayesfoot.data import cohort_config as cfg_mod
from bayesfoot.data import default_cohort as default_mod
from bayesfoot.data import synthetic as syn
from bayesfoot.data import truth as truth_mod
from bayesfoot.data.tuning import POPULATION_SHIFT
from bayesfoot.models import get_model

SMALL = CohortConfig(n_subjects=2, postures=("neutral",), markers=("H1", "M4", "M1", "T1P1"))


@pytest.fixture(scope="module")
def cohort():
    return load_default_cohort()


@pytest.fixture(scope="module")
def small():
    return simulate_cohort(config=SMALL)


def test_anthropometry_matches_published_mean_and_sd():
    ref = thesis()["cohort"]
    a = syn.anthropometry(cfg_mod.DEFAULT_SEED, 21)
    for name, key in (("age_years", "age_years"), ("height_cm", "height_cm"),
                      ("body_mass_kg", "mass_kg"), ("foot_length_cm", "foot_length_cm")):
        assert a[name].mean() == pytest.approx(ref[key]["mean"], rel=1e-12)
        assert a[name].std(ddof=1) == pytest.approx(ref[key]["sd"], rel=1e-12)
    assert list(a["sex"]).count("F") == ref["female"] == 6
    assert list(a["sex"]).count("M") == ref["male"] == 15
    assert a["age_years"].min() >= 18 and a["body_mass_kg"].min() >= 45


def test_shipped_cohort_has_the_study_shape_and_anthropometry(cohort):
    assert dict(cohort.sizes) == {"subject": 21, "posture": 3, "location": 24, "frequency": 151,
                                  "frequency_am": 79}
    assert list(cohort["location"].values) == list(MARKERS)
    np.testing.assert_array_equal(cohort["frequency"].values, np.arange(10.0, 161.0))
    np.testing.assert_array_equal(cohort["frequency_am"].values, np.arange(0.5, 20.01, 0.25))
    ref = thesis()["cohort"]
    assert cohort["body_mass_kg"].values.mean() == pytest.approx(70.1, rel=1e-12)
    assert cohort["body_mass_kg"].values.std(ddof=1) == pytest.approx(14.0, rel=1e-12)
    assert cohort["height_cm"].values.std(ddof=1) == pytest.approx(ref["height_cm"]["sd"])
    assert cohort.attrs["synthetic"] == 1 and "SYNTHETIC" in cohort.attrs["title"]
    assert cohort.attrs["seed"] == cfg_mod.DEFAULT_SEED


def test_truth_is_complete_and_consistent(cohort):
    truth = truth_mod.cohort_truth(cohort)
    m = get_model("fas8")
    assert truth["param_names"] == list(m.param_names)
    for p in ("neutral", "forward", "backward"):
        np.testing.assert_allclose(truth["population_log_median"][p],
                                   m.default_log_params(p) + POPULATION_SHIFT, atol=1e-11)
    theta = np.asarray(truth["subject_log_params"])
    assert theta.shape == (21, 3, 16)
    mu = np.asarray([truth["population_log_median"][p] for p in truth["postures"]])
    effects = theta - mu
    # shared subject effects dominate, posture deviations are small
    sd_shared = effects.mean(axis=1).std(axis=0, ddof=1)
    sd_posture = (effects - effects.mean(axis=1, keepdims=True)).std(axis=(0, 1), ddof=1)
    assert np.all((sd_shared > 0.08) & (sd_shared < 0.35))
    assert np.all(sd_posture < 0.08)
    np.testing.assert_allclose(truth["body_mass_kg"], cohort["body_mass_kg"].values, atol=1e-11)
    assert len(truth["tuning_report"]["tuned"]) == 7


def test_marker_deviations_average_to_the_model_output_per_area():
    rng = np.random.default_rng(0)
    f = np.arange(10.0, 161.0)
    t_model = rng.normal(size=(f.size, 5)) + 1j * rng.normal(size=(f.size, 5))
    dev = rng.normal(size=(24, 4)) * 0.1
    resp = syn.marker_responses(t_model, f, dev, None, 0.1)
    for i, area in enumerate(AREAS):
        idx = [k for k, m in enumerate(MARKERS) if syn.MARKER_AREA[m] == area]
        np.testing.assert_allclose(resp[idx].mean(axis=0), t_model[:, i], rtol=1e-12)
        if len(idx) > 1:  # the markers do differ from each other
            assert np.max(np.abs(resp[idx[0]] - resp[idx[1]])) > 1e-3
    # markers outside the areas are interpolated from their neighbours
    m3 = MARKERS.index("M3")
    expected = 0.5 * (t_model[:, 2] + t_model[:, 1])
    assert np.max(np.abs(resp[m3] / expected - 1)) < 0.6


def test_toe_resonance_is_unmodelled_and_above_100_hz(cohort):
    truth = truth_mod.cohort_truth(cohort)
    fr = np.array([[np.nan if x is None else x for x in row]
                   for row in truth["toe_resonance"]["fr_hz"]])
    toes = [MARKERS.index(m) for m in MARKERS if m.endswith("P1")]
    assert np.all((fr[:, toes] > 100) & (fr[:, toes] < 150))
    assert np.all(np.isnan(fr[:, [MARKERS.index(m) for m in ("H1", "M1", "T1P3")]]))
    # the toes' data differ from the model's toes output only at high frequency
    f = np.arange(10.0, 161.0)
    t_model = np.ones((f.size, 5), complex)
    resp = syn.marker_responses(t_model, f, None, fr[0], truth["toe_resonance"]["zeta"][0])
    ratio = np.abs(resp[toes].mean(axis=0))
    assert np.all(np.abs(ratio[f <= 50] - 1) < 0.25)
    assert 100 < f[np.argmax(ratio)] < 150 and ratio.max() > 2


def test_coherence_falls_above_130_hz_at_ankle_and_heel(cohort):
    coh = cohort["coherence"]
    for m in ("M4", "L4", "H1"):
        high = float(coh.sel(location=m, frequency=slice(135, 160)).median())
        mid = float(coh.sel(location=m, frequency=slice(20, 100)).median())
        assert 0.5 < high < 0.7, (m, high)
        assert mid > 0.95
    others = coh.drop_sel(location=["M4", "L4", "H1"]).sel(frequency=slice(135, 160))
    assert float(others.median()) > 0.95


def test_h1_estimate_is_close_to_truth_where_coherence_is_high(small):
    true = truth_mod.true_transmissibility(small)
    est = transmissibility(small)
    good = small["coherence"] > 0.95
    rel = (np.abs(est - true) / np.abs(true)).where(good)
    assert float(rel.median()) < 0.03  # noise and Welch bias, a few per cent
    assert float(rel.quantile(0.95)) < 0.15
    # where the coherence is low (ankle/heel above 130 Hz) the estimate is much noisier
    bad = (np.abs(est - true) / np.abs(true)).sel(location=["H1", "M4"],
                                                    frequency=slice(135, 160))
    assert float(bad.median()) > 2 * float(rel.median())


def test_apparent_mass_is_model_2a_like(cohort):
    am = np.abs(cohort["apparent_mass_re"] + 1j * cohort["apparent_mass_im"])
    assert am.dims == ("subject", "posture", "frequency_am")
    mean = am.sel(posture="neutral").mean("subject")
    f_pk = float(mean["frequency_am"][int(np.argmax(mean.values))])
    assert 3.5 <= f_pk <= 7.0  # Matsumoto & Griffin: resonance near 5.5 Hz
    assert abs(float(mean[0]) - 0.968) < 0.06  # m1 + m2 at low frequency
    per_subject = am.sel(posture="neutral").max("frequency_am")
    assert float(per_subject.std()) > 0.03  # subject variability


def test_same_seed_identical_bytes_other_seed_differs(small, tmp_path):
    a = save_measurements(small, tmp_path / "a.nc")
    b = save_measurements(simulate_cohort(config=SMALL), tmp_path / "b.nc")
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
    other = simulate_cohort(config=CohortConfig(**{**SMALL.__dict__, "seed": 7}))
    assert not np.array_equal(other["transmissibility_re"].values,
                              small["transmissibility_re"].values)


def test_marker_subset_reproduces_full_marker_set(small):
    sub = simulate_cohort(config=CohortConfig(n_subjects=2, postures=("neutral",),
                                              markers=("M4",)))
    np.testing.assert_array_equal(sub["transmissibility_re"].values[:, :, 0],
                                  small["transmissibility_re"].sel(location="M4").values)


def assert_same_json(ours, theirs, rtol: float = 1e-12, where: str = "truth") -> None:
    """Equal structure and strings; numbers equal to ``rtol`` (a CPU's rounding of exp and log)."""
    if isinstance(theirs, dict):
        assert sorted(ours) == sorted(theirs), where
        for k in theirs:
            assert_same_json(ours[k], theirs[k], rtol, f"{where}/{k}")
    elif isinstance(theirs, list):
        assert len(ours) == len(theirs), where
        for i, (a, b) in enumerate(zip(ours, theirs)):
            assert_same_json(a, b, rtol, f"{where}[{i}]")
    elif isinstance(theirs, float):
        assert ours == pytest.approx(theirs, rel=rtol), where
    else:
        assert ours == theirs, where


def test_regenerating_default_seed_reproduces_shipped_file(cohort, tmp_path):
    """The shipped file is `bayesfoot data simulate` output for the default seed.

    The values agree to 1e-9 (another CPU rounds the model's solves differently: one
    machine differed by up to 4e-12, against a measurement noise of ~4e-3), the truth's
    numbers to 1e-12 relative (that machine: 3e-16, in two of them), and the other
    attributes exactly. Bytes are compared when this environment writes the same library
    versions (the ``_NCProperties`` attribute) and computed the very same floats.
    """
    shipped = default_mod.shipped_cohort_path()
    fresh = save_measurements(simulate_cohort(cfg_mod.DEFAULT_SEED), tmp_path / "fresh.nc")
    again = load_measurements(fresh)
    same_floats = True
    for name in cohort.variables:
        ours, theirs = again[name].values, cohort[name].values
        if np.issubdtype(theirs.dtype, np.floating):
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9, err_msg=name)
            same_floats &= bool(np.array_equal(ours, theirs, equal_nan=True))
        else:
            np.testing.assert_array_equal(ours, theirs, err_msg=name)
    assert_same_json(json.loads(again.attrs["truth"]), json.loads(cohort.attrs["truth"]))
    assert {k: v for k, v in again.attrs.items() if k != "truth"} == {
        k: v for k, v in cohort.attrs.items() if k != "truth"}
    import h5py

    with h5py.File(shipped) as f1, h5py.File(fresh) as f2:
        same_libs = f1.attrs.get("_NCProperties") == f2.attrs.get("_NCProperties")
    if same_libs and same_floats:
        assert fresh.read_bytes() == shipped.read_bytes()


def test_default_cohort_generated_on_first_use_when_not_shipped(tmp_path, monkeypatch):
    monkeypatch.setattr(default_mod, "shipped_cohort_path", lambda: tmp_path / "absent.nc")
    monkeypatch.setenv("BAYESFOOT_CACHE", str(tmp_path / "cache"))
    calls = []

    def fake(seed):
        calls.append(seed)
        return simulate_cohort(config=SMALL)

    monkeypatch.setattr(default_mod, "simulate_cohort", fake)
    path = default_mod.default_cohort_path()
    assert path == tmp_path / "cache" / "bayesfoot" / cfg_mod.COHORT_FILE and path.is_file()
    assert default_mod.default_cohort_path() == path and calls == [cfg_mod.DEFAULT_SEED]  # cached


def test_truth_file_round_trip(small, tmp_path):
    path = truth_mod.write_truth(small, tmp_path / "truth.json")
    assert truth_mod.read_truth(path) == truth_mod.cohort_truth(small)
    nc = save_measurements(small, tmp_path / "s.nc")
    assert truth_mod.read_truth(nc) == truth_mod.cohort_truth(small)
