"""Insole / shoe-sole layer in series with the sole pads (MODEL.md §6)."""

import numpy as np
import numpy_reference as R
import pytest

from bayesfoot.models import Insole, get_model, response

NF = 40
FREQS = np.linspace(1.0, 200.0, NF)  # [Hz]
MODELS = ("fas8", "fas7")


def _np(x):
    return np.asarray(x)


def _call(model, theta, insole=None, posture="neutral", body_mass=70.0, freqs=FREQS, **kw):
    T, am = response(model, theta, posture=posture, body_mass=body_mass, freqs=freqs, insole=insole, **kw)
    return _np(T), _np(am)


SOFT = dict(k=np.array([4.0e4, 3.0e4, 2.0e3]), c=np.array([15.0, 8.0, 2.0]), eta=np.array([0.15, 0.10, 0.20]))


@pytest.mark.parametrize("model", MODELS)
def test_very_stiff_insole_is_barefoot(model):
    theta = get_model(model).default_log_params("neutral")
    bare = _call(model, theta)
    # |z_pad / z_insole| <~ 1e5 / 1e15: the series correction is ~1e-10
    stiff = Insole(k=np.full(3, 1e15), c=np.zeros(3), eta=np.zeros(3))
    shod = _call(model, theta, stiff)
    np.testing.assert_allclose(shod[0], bare[0], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(shod[1], bare[1], rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_soft_insole_changes_response_and_matches_reference(model):
    theta = get_model(model).default_log_params("neutral")
    bare_T, bare_am = _call(model, theta)
    T, am = _call(model, theta, Insole(**SOFT))
    assert np.abs(T - bare_T).max() > 1e-2
    assert np.abs(am - bare_am).max() / np.abs(bare_am).max() > 1e-3
    T_ref, am_ref = R.reference_response(
        model, theta, "neutral", 70.0, FREQS, insole=(SOFT["k"], SOFT["c"], SOFT["eta"])
    )
    np.testing.assert_allclose(T, T_ref, rtol=1e-8, atol=1e-11 * np.abs(T_ref).max())
    np.testing.assert_allclose(am, am_ref, rtol=1e-8, atol=1e-11 * np.abs(am_ref).max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_insole_matches_reference_both_am_methods(seed):
    posture = "forward"
    rng = np.random.default_rng(seed)
    m = get_model("fas8")
    theta = m.default_log_params(posture) + 0.5 * rng.standard_normal(len(m.param_names))
    ins = (
        np.exp(rng.uniform(np.log(1e3), np.log(1e6), 3)),
        np.exp(rng.uniform(np.log(0.1), np.log(300.0), 3)),
        rng.uniform(0.0, 0.4, 3),
    )
    _, am_r_ref, am_p_ref = R.reference_response("fas8", theta, posture, 75.0, FREQS, insole=ins, return_both=True)
    for method, am_ref in (("reaction", am_r_ref), ("pads", am_p_ref)):
        T, am = _call(
            "fas8", theta, Insole(k=ins[0], c=ins[1], eta=ins[2]), posture=posture, body_mass=75.0, am_method=method
        )
        T_ref, _ = R.reference_response("fas8", theta, posture, 75.0, FREQS, insole=ins)
        np.testing.assert_allclose(T, T_ref, rtol=1e-8, atol=1e-11 * np.abs(T_ref).max())
        np.testing.assert_allclose(am, am_ref, rtol=1e-8, atol=1e-11 * np.abs(am_ref).max())


def test_series_formula_equals_barefoot_with_equivalent_pads():
    """At each frequency, an insole is the same as barefoot pads with
    k = Re z_eq and c = Im z_eq / omega (1/z_eq = 1/z_pad + 1/z_insole).
    Uses only the package (independent of the numpy oracle)."""
    m = get_model("fas8")
    theta = np.array(m.default_log_params("neutral"))
    k = np.exp(theta[:8])
    c = np.exp(theta[8:])
    ins = Insole(**SOFT)
    T_shod, am_shod = _call("fas8", theta, ins)
    pads = [m.param_names.index(f"k_{e}") for e in "efg"]
    f_probe = FREQS[[0, 7, 19, 33]]
    for f in f_probe:
        w = 2 * np.pi * f
        z_pad = k[pads] + 1j * w * c[pads]
        z_ins = SOFT["k"] * (1 + 1j * SOFT["eta"]) + 1j * w * SOFT["c"]
        z_eq = 1.0 / (1.0 / z_pad + 1.0 / z_ins)
        assert np.all(z_eq.real > 0) and np.all(z_eq.imag > 0)
        k2, c2 = k.copy(), c.copy()
        k2[pads] = z_eq.real
        c2[pads] = z_eq.imag / w
        # a grid of NF points whose first entry is f (reuses the compiled shape)
        grid = f + np.arange(NF) * 1.0
        T_eq, am_eq = _call("fas8", np.log(np.concatenate([k2, c2])), freqs=grid)
        i = int(np.flatnonzero(FREQS == f)[0])
        np.testing.assert_allclose(T_eq[0], T_shod[i], rtol=1e-10)
        np.testing.assert_allclose(am_eq[0], am_shod[i], rtol=1e-10)


def test_insole_keeps_passivity():
    f = np.geomspace(0.5, 300.0, NF)
    theta = get_model("fas8").default_log_params("neutral")
    _, am = _call("fas8", theta, Insole(**SOFT), freqs=f)
    assert np.all(am.imag <= 1e-10 * np.abs(am))


def test_insole_does_not_change_the_static_limit():
    f = np.geomspace(1e-3, 2e-3, NF)
    theta = get_model("fas8").default_log_params("neutral")
    T, am = _call("fas8", theta, Insole(**SOFT), freqs=f)
    np.testing.assert_allclose(T, 1.0, atol=1e-5)
    np.testing.assert_allclose(am, 0.968 + R.M_FOOT / 35.0, rtol=1e-5)
