"""The SYNTHETIC cohort generators of the calibration bench (bayesfoot.data.generators)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from bayesfoot.data.areas import area_average
from bayesfoot.data.generators import (
    AREA_MARKER_LIST,
    FAMILY,
    TOE_MARKERS,
    CohortSpec,
    draw_prior_population,
    model_responses,
    sdof_factor,
    simulate,
    stream,
)
from bayesfoot.data.schema import AREA_MARKERS, AREAS, apparent_mass, is_synthetic, transmissibility, validate
from bayesfoot.models import get_model

#: a small, coarse cohort: the tests check algebra, not statistics
SMALL = dict(n_subjects=3, freq_hz=(10.0, 160.0, 10.0), freq_am_hz=(0.5, 20.0, 2.5))


def small(name="t", **kw) -> CohortSpec:
    return CohortSpec(name, **(SMALL | kw))


def marker_t(ds):
    """Complex marker transmissibilities (S, M, F) of the one posture."""
    return transmissibility(ds).isel(posture=0).transpose("subject", "location", "frequency").values


def true_areas(ds, truth, spec):
    """The model's area responses (S, F, A) and apparent masses (S, F_am) at the true θ."""
    return model_responses(spec, np.asarray(truth["theta"]), np.asarray(truth["body_mass_kg"]),
                           ds["frequency"].values, ds["frequency_am"].values)


def test_area_average_is_the_model_response_without_errors():
    spec = small(gain_sd=0.0, noise_sd=0.0, toe_resonance=False)
    ds, truth = simulate(spec, 3)
    t_true, am_true = true_areas(ds, truth, spec)
    areas = area_average(ds)
    outputs = get_model(spec.model).outputs
    got = transmissibility(areas).isel(posture=0).sel(location=list(outputs)).transpose(
        "subject", "frequency", "location").values
    assert np.max(np.abs(got - t_true)) < 1e-10
    # the apparent mass is the cohort mean of the subjects' own, plus its (relative) noise only
    am = apparent_mass(ds).isel(posture=0).values
    assert apparent_mass(ds).dims == ("posture", "frequency_am")
    rel = np.abs(am - am_true.mean(axis=0)) / np.abs(am_true.mean(axis=0))
    assert 0 < rel.max() < 0.2
    assert np.all(np.isfinite(got))


def test_toe_factor_only_on_toe_markers_and_equals_the_sdof_formula():
    spec = small(gain_sd=0.0, noise_sd=0.0, toe_resonance=True)
    ds, truth = simulate(spec, 1)
    plain, _ = simulate(dataclasses.replace(spec, toe_resonance=False), 1)  # same name, seed: same θ and masses
    f = ds["frequency"].values
    ratio = marker_t(ds) / marker_t(plain)
    for i, marker in enumerate(AREA_MARKER_LIST):
        if marker in TOE_MARKERS:
            for s in range(spec.n_subjects):
                fr, zeta = truth["toe_fr_hz"][s], truth["toe_zeta"][s]
                r = f / fr
                expected = (1 + 2j * zeta * r) / (1 - r**2 + 2j * zeta * r)  # written out again, on purpose
                np.testing.assert_allclose(ratio[s, i], expected, rtol=1e-10)
        else:
            np.testing.assert_allclose(ratio[:, i], 1.0, rtol=1e-12)
    assert set(TOE_MARKERS) == set(AREA_MARKERS["toes"])
    np.testing.assert_allclose(sdof_factor(np.array([1e-6]), 120.0, 0.15), 1.0, atol=1e-6)
    # f_r about 120 Hz, ζ about 0.15 (lognormal, small spreads)
    assert all(90 < x < 160 for x in truth["toe_fr_hz"]) and all(0.05 < x < 0.5 for x in truth["toe_zeta"])


def test_gain_errors_have_the_requested_sd():
    spec = CohortSpec("gains", n_subjects=60, gain_sd=0.08, noise_sd=0.0, freq_hz=(10.0, 160.0, 50.0),
                      freq_am_hz=(0.5, 20.0, 9.75))
    ds, truth = simulate(spec, 0)
    a, phi = np.asarray(truth["gain_a"]), np.asarray(truth["gain_phi"])
    assert a.shape == (60, len(AREA_MARKER_LIST))
    assert abs(a.std() / 0.08 - 1) < 0.1 and abs(phi.std() / 0.08 - 1) < 0.1  # 1020 draws each
    assert abs(a.mean()) < 0.01 and abs(phi.mean()) < 0.01
    # the data hold exactly (1 + a)·exp(iφ) times the area's model output
    t_true, _ = true_areas(ds, truth, spec)
    outputs = get_model(spec.model).outputs
    g = np.asarray(truth["gain_re"]) + 1j * np.asarray(truth["gain_im"])
    np.testing.assert_allclose(g, (1 + a) * np.exp(1j * phi), rtol=1e-12)
    data = marker_t(ds)
    for i, marker in enumerate(AREA_MARKER_LIST):
        area = str(ds["area"].sel(location=marker).values)
        np.testing.assert_allclose(data[:, i], t_true[:, :, outputs.index(area)] * g[:, i, None], rtol=1e-10)


def test_white_noise_has_the_requested_sd():
    spec = small(n_subjects=4, gain_sd=0.0, noise_sd=0.05, freq_hz=(10.0, 160.0, 2.0))
    ds, truth = simulate(spec, 0)
    quiet, _ = simulate(dataclasses.replace(spec, noise_sd=0.0), 0)
    resid = marker_t(ds) - marker_t(quiet)
    assert abs(resid.real.std() / 0.05 - 1) < 0.1 and abs(resid.imag.std() / 0.05 - 1) < 0.1


def test_reproducible_for_a_seed_and_different_for_another():
    spec = small(gain_sd=0.03, toe_resonance=True, apparent_mass="independent")
    a, ta = simulate(spec, 5)
    b, tb = simulate(spec, 5)
    c, tc = simulate(spec, 6)
    d, td = simulate(dataclasses.replace(spec, name="other"), 5)
    assert a.identical(b) and ta == tb
    assert not np.allclose(a["transmissibility_re"].values, c["transmissibility_re"].values)
    assert ta["mu"] != tc["mu"] and ta["mu"] != td["mu"]  # the name is part of the seed
    # independent streams: the gain errors do not change the population or the subjects
    e, te = simulate(dataclasses.replace(spec, gain_sd=0.0), 5)
    assert te["theta"] == ta["theta"] and te["body_mass_kg"] == ta["body_mass_kg"]
    assert stream(spec, 5, 1).random() == stream(spec, 5, 1).random() != stream(spec, 5, 2).random()


def test_truth_shapes_and_shifted_population():
    spec = small(spread=0.2)
    ds, truth = simulate(spec, 0)
    json.dumps(truth)  # JSON-serialisable
    m = get_model(spec.model)
    theta = np.asarray(truth["theta"])
    assert theta.shape == (3, m.n_params)
    np.testing.assert_allclose(truth["cohort_mean"], theta.mean(axis=0))
    assert truth["tau"] == [0.2] * m.n_params
    shift = np.asarray(truth["mu"]) - m.default_log_params(spec.posture)
    assert np.all(np.abs(shift) <= np.log(3))
    assert truth["subjects"] == [str(s) for s in ds["subject"].values]
    np.testing.assert_allclose(ds["body_mass_kg"].values, truth["body_mass_kg"])
    assert all(45 <= x <= 120 for x in truth["body_mass_kg"])


def test_prior_truth_draws_from_the_default_prior():
    from bayesfoot.inference.config import RunConfig
    from bayesfoot.inference.priors import population_prior

    spec = CohortSpec("p", truth="prior")
    rc = RunConfig(posture=spec.posture)
    prior = population_prior(spec.model, spec.posture, rc.prior_n, rc.tau_scale)
    rng = np.random.default_rng(0)
    draws = [draw_prior_population(spec, rng) for _ in range(400)]
    mu = np.array([d["mu"] for d in draws])
    tau = np.array([d["tau"] for d in draws])
    np.testing.assert_allclose(mu.mean(axis=0), prior.loc, atol=4 * prior.scale.max() / np.sqrt(400))
    np.testing.assert_allclose(mu.std(axis=0).mean(), prior.scale.mean(), rtol=0.1)
    assert np.all(tau >= 0)
    np.testing.assert_allclose(np.sqrt(np.mean(tau**2)), rc.tau_scale, rtol=0.1)  # HalfNormal: E τ² = scale²
    # simulate uses the drawn τ per parameter as the subjects' spread
    ds, truth = simulate(small(truth="prior", spread=99.0), 0)
    assert max(truth["tau"]) < 5


def test_independent_apparent_mass_is_model_2a():
    from bayesfoot.models import mg2a_apparent_mass

    spec = small(apparent_mass="independent", gain_sd=0.0)
    ds, truth = simulate(spec, 2)
    f = ds["frequency_am"].values
    params = truth["mg2a"]
    assert set(params) == {"k1", "c1", "m1", "k2", "c2", "m2"}
    am_s = np.stack([np.asarray(mg2a_apparent_mass(f, **{k: v[s] for k, v in params.items()}))
                     for s in range(spec.n_subjects)])
    am = apparent_mass(ds).isel(posture=0).values
    rel = np.abs(am - am_s.mean(axis=0)) / np.abs(am_s.mean(axis=0))
    assert rel.max() < 0.15  # 0.02·|AM| noise per part
    _, am_model = true_areas(ds, truth, spec)
    assert np.max(np.abs(am_model.mean(axis=0) - am_s.mean(axis=0))) > 0.01  # not the fitted model's own


@pytest.mark.parametrize("name", list(FAMILY))
def test_every_family_member_simulates_and_validates(name):
    spec = dataclasses.replace(FAMILY[name], **SMALL)
    ds, truth = simulate(spec, 0)
    validate(ds, source=name)
    assert is_synthetic(ds) and ds.attrs["synthetic"] == 1
    assert ds.attrs["title"].startswith("SYNTHETIC") and name in ds.attrs["title"] and "seed 0" in ds.attrs["title"]
    assert "bayesfoot.data.generators" in ds.attrs["source"]
    expected = list(AREAS) if spec.truth == "prior" else list(AREA_MARKER_LIST)  # the prior's: the model's areas
    assert [str(x) for x in ds["location"].values] == expected
    assert len(AREA_MARKER_LIST) == 17
    json.dumps(truth)


def test_family_variants():
    assert {"well_specified", "gain_errors", "gain_errors_large", "toe_resonance", "am_independent", "n8", "n40",
            "spread_0.05", "spread_0.30", "prior"} <= set(FAMILY)
    assert FAMILY["well_specified"].gain_sd == 0 and not FAMILY["well_specified"].toe_resonance
    assert FAMILY["well_specified"].apparent_mass == "model"
    assert FAMILY["gain_errors_large"].gain_sd == 0.08 and FAMILY["toe_resonance"].toe_resonance
    assert FAMILY["am_independent"].apparent_mass == "independent"
    assert (FAMILY["n8"].n_subjects, FAMILY["n40"].n_subjects) == (8, 40)
    assert (FAMILY["spread_0.05"].spread, FAMILY["spread_0.30"].spread) == (0.05, 0.30)
    assert FAMILY["prior"].truth == "prior" and FAMILY["prior"].freq_hz == (10.0, 100.0, 1.0)


def test_prior_cohort_follows_the_fitted_observation_model():
    """T_obs = T·(1 + g0 + g1·x) + e per subject and area: regressing T_obs − T on [T, x·T] leaves white noise of
    sd σ_a per part, and the prior's scales are in the truth."""
    from bayesfoot.data.generators import band_regressor
    from bayesfoot.models import get_model

    spec = dataclasses.replace(FAMILY["prior"], n_subjects=6)
    ds, truth = simulate(spec, 3)
    m = get_model(spec.model)
    f = ds["frequency"].values
    x = band_regressor(f, (10.0, 100.0))
    np.testing.assert_allclose([x.min(), x.max()], [-0.5, 0.5])
    t_obs = (ds["transmissibility_re"] + 1j * ds["transmissibility_im"]).isel(posture=0).values  # (S, A, F)
    fn = m.response_function(spec.posture)
    for s in range(spec.n_subjects):
        t, _ = fn(np.asarray(truth["theta"][s]), truth["body_mass_kg"][s], f)
        t = np.asarray(t).T  # (A, F)
        for a in range(len(m.outputs)):
            u = np.stack([t[a], x * t[a]], axis=1)
            coef, *_ = np.linalg.lstsq(u, t_obs[s, a] - t[a], rcond=None)
            rest = t_obs[s, a] - t[a] - u @ coef
            sd = np.sqrt(np.mean(np.abs(rest) ** 2) / 2 * len(f) / (len(f) - 2))
            assert abs(sd / truth["sigma_t"][a] - 1) < 0.35, (s, a, sd, truth["sigma_t"][a])
    assert set(truth) >= {"sigma_t", "sigma_am", "gain_sd", "gain_slope_sd", "mu", "tau", "theta"}
    assert ds.attrs["title"].startswith("SYNTHETIC")
    assert all(name == spec.name for name, spec in FAMILY.items())


def test_bad_spec_is_refused():
    from bayesfoot.errors import BayesfootError

    with pytest.raises(BayesfootError, match="truth"):
        CohortSpec("x", truth="nope")
    with pytest.raises(BayesfootError, match="apparent_mass"):
        CohortSpec("x", apparent_mass="nope")
    with pytest.raises(BayesfootError, match="n_subjects"):
        CohortSpec("x", n_subjects=0)
