"""Physics of bayesfoot.models checked against the independent numpy oracle
(tests/models/numpy_reference.py) and against the identities of MODEL.md §4.
"""

import numpy as np
import numpy_reference as R
import pytest

from bayesfoot._reference import thesis
from bayesfoot.models import get_model, mg2a_apparent_mass, response

POSTURES = ("backward", "neutral", "forward")
MODELS = ("fas8", "fas7")
NF = 40  # one grid length everywhere: the package compiles once per shape
FREQS = np.linspace(1.0, 200.0, NF)  # [Hz]

# Package vs oracle tolerance. Both solve the same float64 linear system by
# LU with pivoting, so they differ only by rounding: forward error
# <~ cond(D_FF) * eps. D_FF mixes N/m (1e2..1e6) with N·m/rad (1e-3..1e2) and
# inertias 1e-6..1e1, so cond can reach ~1e8 for random parameters, i.e.
# ~1e-8 worst case; observed differences are ~1e-13. An error in the physics
# (a wrong Jacobian entry, mass, sign or normalisation) shows up at >= 1e-4.
RTOL = 1e-8


def _atol(x):
    # absolute floor for entries that pass near zero (e.g. an anti-resonance)
    return 1e-11 * np.abs(x).max()


def random_theta(model, posture, seed, sigma=0.7):
    m = get_model(model)
    rng = np.random.default_rng(seed)
    base = np.asarray(m.default_log_params(posture), dtype=float)
    return base + sigma * rng.standard_normal(base.size)


def _np(x):
    return np.asarray(x)


# ------------------------------------------------------------------ metadata
def test_model_metadata():
    m8, m7 = get_model("fas8"), get_model("fas7")
    letters8, letters7 = "abcdefgh", "abcdefg"
    assert tuple(m8.param_names) == tuple(f"k_{e}" for e in letters8) + tuple(f"c_{e}" for e in letters8)
    assert tuple(m7.param_names) == tuple(f"k_{e}" for e in letters7) + tuple(f"c_{e}" for e in letters7)
    for m in (m8, m7):
        assert tuple(m.outputs) == ("heel", "ankle", "midfoot", "forefoot", "toes")


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("posture", POSTURES)
def test_default_log_params_are_table17(model, posture):
    m = get_model(model)
    p = np.asarray(m.default_log_params(posture))
    assert p.dtype == np.float64
    n = len(m.param_names) // 2
    table = thesis()["fas8"]["posture"]
    expect = np.array(table[f"k_{posture}"][:n] + table[f"c_{posture}"][:n])
    i_cf = m.param_names.index("c_f")
    mask = np.arange(p.size) != i_cf
    np.testing.assert_allclose(p[mask], np.log(expect[mask]), rtol=1e-14)
    assert np.isfinite(p[i_cf]) and 0 < np.exp(p[i_cf]) < 10.0  # "small positive"


def test_output_shapes_and_dtypes():
    m = get_model("fas8")
    T, am = response("fas8", m.default_log_params("neutral"), posture="neutral", body_mass=70.0, freqs=FREQS)
    T, am = _np(T), _np(am)
    assert T.shape == (NF, 5) and am.shape == (NF,)
    assert np.iscomplexobj(T) and np.iscomplexobj(am)
    assert T.dtype == np.complex128 and am.dtype == np.complex128


# ------------------------------------------------------ package vs reference
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("posture", POSTURES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_agrees_with_numpy_reference(model, posture, seed):
    theta = random_theta(model, posture, seed)
    mass = 50.0 + 10.0 * seed
    T, am = response(model, theta, posture=posture, body_mass=mass, freqs=FREQS)
    T_ref, am_ref = R.reference_response(model, theta, posture, mass, FREQS)
    np.testing.assert_allclose(_np(T), T_ref, rtol=RTOL, atol=_atol(T_ref))
    np.testing.assert_allclose(_np(am), am_ref, rtol=RTOL, atol=_atol(am_ref))


@pytest.mark.parametrize("model", MODELS)
def test_agrees_with_numpy_reference_at_defaults(model):
    for posture in POSTURES:
        theta = get_model(model).default_log_params(posture)
        T, am = response(model, theta, posture=posture, body_mass=70.0, freqs=FREQS)
        T_ref, am_ref = R.reference_response(model, theta, posture, 70.0, FREQS)
        np.testing.assert_allclose(_np(T), T_ref, rtol=RTOL, atol=_atol(T_ref))
        np.testing.assert_allclose(_np(am), am_ref, rtol=RTOL, atol=_atol(am_ref))


# ---------------------------------------------------------- static limit
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("posture", POSTURES)
def test_static_limit(model, posture):
    # At f = 1e-3 Hz the dynamic corrections are ~(f / f_body)^2 ~ 1e-7 and the
    # rounding of the reaction force ~eps * k_pad / (omega^2 m) ~ 1e-8.
    f = np.geomspace(1e-3, 2e-3, NF)
    for seed, mass in ((None, 70.0), (5, 55.0), (6, 92.0)):
        theta = get_model(model).default_log_params(posture) if seed is None else random_theta(model, posture, seed)
        T, am = response(model, theta, posture=posture, body_mass=mass, freqs=f)
        np.testing.assert_allclose(_np(T), 1.0, atol=1e-6)
        body_fraction = 0.574 + 0.394 if model == "fas8" else 1.0
        expect = (body_fraction * mass / 2 + R.M_FOOT) / (mass / 2)
        np.testing.assert_allclose(_np(am), expect, rtol=1e-6)


def test_static_limit_value_fas8_neutral_70kg():
    theta = get_model("fas8").default_log_params("neutral")
    f = np.geomspace(1e-3, 2e-3, NF)
    _, am = response("fas8", theta, posture="neutral", body_mass=70.0, freqs=f)
    # 0.968 + (0.294 + 0.294 + 0.196 + 0.098) / 35
    np.testing.assert_allclose(_np(am)[0].real, 0.968 + 0.882 / 35.0, rtol=1e-6)


# ------------------------------------------------------- rigid-foot limit
def _rigid_theta(model, body_mass, scale=1e11, c_small=1e-9):
    """a (and h) at model-2a values; the foot elements b..g made rigid.

    Error budget at stiffness scale S [N/m] (torsional b, c: S * (0.1 m)^2):
    the leading truncation error is the pad compliance in series with the
    body spring, ~k_a / S ~ 1.5e5 / 1e11 = 1.5e-6 (observed 3.7e-6 over
    0.5-20 Hz), while rounding in the reaction force grows like
    eps * S / (omega^2 m) ~ 1e-16 * 1e11 / (10 * 35) ~ 3e-8 at 0.5 Hz.
    S = 1e10 would leave 3.7e-5 (too large), S = 1e13 loses ~1e-5 to rounding.
    """
    m = get_model(model)
    half = body_mass / 2.0
    vals = {"k_a": 4390.0 * half, "c_a": 37.1 * half, "k_h": 553.0 * half, "c_h": 11.8 * half}
    for e in "bcdefg":
        vals[f"k_{e}"] = scale * (1e-2 if e in "bc" else 1.0)
        vals[f"c_{e}"] = c_small
    return np.log([vals[name] for name in m.param_names])


@pytest.mark.parametrize("am_method", ["reaction", "pads"])
@pytest.mark.parametrize("body_mass", [70.0, 84.0])
def test_rigid_foot_limit_fas8_is_model_2a(am_method, body_mass):
    f = np.geomspace(0.5, 20.0, NF)
    theta = _rigid_theta("fas8", body_mass)
    T, am = response("fas8", theta, posture="neutral", body_mass=body_mass, freqs=f, am_method=am_method)
    expect = _np(mg2a_apparent_mass(f)) + R.M_FOOT / (body_mass / 2)
    np.testing.assert_allclose(_np(am), expect, rtol=1e-5)
    np.testing.assert_allclose(_np(T), 1.0, atol=1e-4)  # the foot moves with the plate


@pytest.mark.parametrize("posture", POSTURES)
def test_rigid_foot_limit_fas7_is_single_mass(posture):
    # fas7: ankle -(a)- M/2, i.e. a one-degree-of-freedom base-excited oscillator
    f = np.geomspace(0.5, 20.0, NF)
    body_mass = 70.0
    half = body_mass / 2
    m = get_model("fas7")
    vals = {"k_a": 4390.0 * half, "c_a": 37.1 * half}
    for e in "bcdefg":
        vals[f"k_{e}"] = 1e11 * (1e-2 if e in "bc" else 1.0)
        vals[f"c_{e}"] = 1e-9
    theta = np.log([vals[n] for n in m.param_names])
    _, am = response("fas7", theta, posture=posture, body_mass=body_mass, freqs=f)
    w = 2 * np.pi * f
    z = vals["k_a"] + 1j * w * vals["c_a"]
    sdof = z * half / (z - w**2 * half)
    np.testing.assert_allclose(_np(am), sdof / half + R.M_FOOT / half, rtol=1e-5)


# --------------------------------------------------- pads == reaction
@pytest.mark.parametrize(
    "model,posture", [("fas8", "backward"), ("fas8", "neutral"), ("fas8", "forward"), ("fas7", "neutral")]
)
def test_am_pads_equals_reaction(model, posture):
    theta = random_theta(model, posture, seed=21)
    kw = dict(posture=posture, body_mass=66.0, freqs=FREQS)
    T1, am_r = response(model, theta, am_method="reaction", **kw)
    T2, am_p = response(model, theta, am_method="pads", **kw)
    np.testing.assert_allclose(_np(T1), _np(T2), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(_np(am_p), _np(am_r), rtol=1e-8, atol=_atol(_np(am_r)))
    _, am_ref_p = R.reference_response(model, theta, posture, 66.0, FREQS, am_method="pads")
    np.testing.assert_allclose(_np(am_p), am_ref_p, rtol=RTOL, atol=_atol(am_ref_p))


# ------------------------------------------------------------- passivity
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_passivity(model, seed):
    # Re(i*omega*m) = -omega * Im(m) >= 0  <=>  Im(am) <= 0
    f = np.geomspace(0.5, 300.0, NF)
    posture = POSTURES[seed % 3]
    theta = random_theta(model, posture, 100 + seed, sigma=1.5)
    # (am_method="pads" equals "reaction", test above, so one method suffices)
    _, am = response(model, theta, posture=posture, body_mass=70.0, freqs=f)
    am = _np(am)
    assert np.all(am.imag <= 1e-10 * np.abs(am)), am.imag.max()
    assert np.all(-(2 * np.pi * f) * am.imag >= -1e-10 * np.abs(am))  # Re(i w m) >= 0


# -------------------------------------------------------- posture effect
def test_posture_changes_response_only_through_angles():
    theta = get_model("fas8").default_log_params("neutral")
    out = {p: response("fas8", theta, posture=p, body_mass=70.0, freqs=FREQS) for p in POSTURES}
    # same parameters, different posture: the response must differ...
    assert np.abs(_np(out["forward"][0]) - _np(out["backward"][0])).max() > 1e-3
    # ...but the static limit does not depend on posture
    for p in POSTURES:
        _, am = response("fas8", theta, posture=p, body_mass=70.0, freqs=np.geomspace(1e-3, 2e-3, NF))
        np.testing.assert_allclose(_np(am)[0], 0.968 + R.M_FOOT / 35, rtol=1e-6)
