"""Self-checks of the independent numpy oracle (tests/models/numpy_reference.py).

These do not import ``bayesfoot.models``: they make sure the oracle itself
satisfies the identities of MODEL.md §4 before it is used to judge the package.
"""

import numpy as np
import numpy_reference as R
import pytest

from bayesfoot._reference import thesis

POSTURES = tuple(R.POSTURE_DEG)
MODELS = tuple(R.MODELS)


def test_constants_match_shared_thesis_file():
    ref = thesis()
    seg = ref["geometry"]["segments"]
    np.testing.assert_array_equal(R.SEG_MASS, seg["mass_kg"])
    np.testing.assert_array_equal(R.SEG_LENGTH, seg["length_m"])
    np.testing.assert_array_equal(R.SEG_INERTIA, seg["inertia_kgm2"])
    for p in POSTURES:
        assert list(R.POSTURE_DEG[p]) == ref["geometry"]["angles_deg"][p]
        assert R.TABLE17_K[p] == ref["fas8"]["posture"][f"k_{p}"]
        assert R.TABLE17_C[p] == ref["fas8"]["posture"][f"c_{p}"]
    mg = ref["mg2a"]
    assert R.MG2A == {
        "k1": mg["k1_N_per_m_kg"],
        "c1": mg["c1_Ns_per_m_kg"],
        "m1": mg["m1_kg_per_kg"],
        "k2": mg["k2_N_per_m_kg"],
        "c2": mg["c2_Ns_per_m_kg"],
        "m2": mg["m2_kg_per_kg"],
    }


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("posture", POSTURES)
def test_complex_step_jacobians_match_central_differences(model, posture):
    a = R.linearise(model, posture, 70.0, method="complex")
    b = R.linearise(model, posture, 70.0, method="central")
    np.testing.assert_allclose(a.G, b.G, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.M, b.M, rtol=0, atol=1e-8 * np.abs(a.M).max())


@pytest.mark.parametrize("model", MODELS)
def test_linearised_matrices_are_sane(model):
    lin = R.linearise(model, "neutral", 70.0)
    np.testing.assert_allclose(lin.M, lin.M.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(lin.M) >= -1e-12)
    assert np.all(lin.M[:, -1] == 0)  # the plate carries no mass
    # a rigid vertical translation (all y's and u move by 1, angles fixed)
    # elongates nothing and lifts every output point by 1
    coords = R.MODELS[model].coords
    rigid = np.array([1.0 if c.startswith("y") or c == "u" else 0.0 for c in coords])
    np.testing.assert_allclose(lin.G @ rigid, 0, atol=1e-15)
    np.testing.assert_allclose(lin.P @ rigid, 1, atol=1e-15)
    # translational mass of the rigid motion = foot + body share
    np.testing.assert_allclose(rigid @ lin.M @ rigid, R.carried_mass(model, 70.0), rtol=1e-14)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("posture", POSTURES)
def test_reference_static_limit(model, posture):
    T, am = R.reference_response(model, R.default_log_params(model, posture), posture, 70.0, [1e-3])
    np.testing.assert_allclose(T, 1, atol=1e-6)
    np.testing.assert_allclose(am, R.carried_mass(model, 70.0) / 35.0, rtol=1e-6)


@pytest.mark.parametrize("model", MODELS)
def test_reference_pads_equal_reaction(model):
    f = np.linspace(1, 200, 40)
    rng = np.random.default_rng(3)
    th = R.default_log_params(model) + 0.7 * rng.standard_normal(2 * len(R.MODELS[model].elements))
    _, a, b = R.reference_response(model, th, "forward", 63.0, f, return_both=True)
    np.testing.assert_allclose(a, b, rtol=1e-9)


def test_reference_rigid_foot_limit_is_model_2a():
    f = np.geomspace(0.5, 20, 30)
    M2 = 35.0
    k = dict(a=4390 * M2, h=553 * M2)
    c = dict(a=37.1 * M2, h=11.8 * M2)
    for e in "bcdefg":
        k[e] = 1e11 * (1e-2 if e in "bc" else 1.0)
        c[e] = 1e-9
    th = np.log([k[e] for e in "abcdefgh"] + [c[e] for e in "abcdefgh"])
    _, am = R.reference_response("fas8", th, "neutral", 70.0, f)
    np.testing.assert_allclose(am, R.mg2a_reference(f) + R.M_FOOT / M2, rtol=1e-5)


def test_mg2a_reference_matches_thesis_closed_form():
    f = np.geomspace(0.1, 100, 50)
    w = 2 * np.pi * f
    p = R.MG2A
    z1 = 1j * p["c1"] * w + p["k1"]
    z2 = 1j * p["c2"] * w + p["k2"]
    num = z1 * (p["m1"] * (-p["m2"] * w**2 + z2) + p["m2"] * z2)
    den = (-p["m1"] * w**2 + 1j * (p["c1"] + p["c2"]) * w + p["k1"] + p["k2"]) * (-p["m2"] * w**2 + z2) - z2**2
    np.testing.assert_allclose(R.mg2a_reference(f), num / den, rtol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_reference_passivity(model):
    f = np.geomspace(0.5, 300, 80)
    rng = np.random.default_rng(11)
    n = 2 * len(R.MODELS[model].elements)
    for _ in range(3):
        th = R.default_log_params(model) + rng.standard_normal(n)
        _, am = R.reference_response(model, th, "neutral", 70.0, f)
        assert np.all(am.imag <= 1e-10 * np.abs(am))
