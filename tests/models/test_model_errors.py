"""Bad input to bayesfoot.models raises BayesfootError with one clear line."""

import jax.numpy as jnp
import numpy as np
import pytest

from bayesfoot.errors import BayesfootError
from bayesfoot.models import Insole, get_model, response

F = np.linspace(1.0, 10.0, 5)


def _theta(model="fas8"):
    return get_model(model).default_log_params("neutral")


def _resp(model="fas8", theta=None, posture="neutral", body_mass=70.0, freqs=F, **kw):
    theta = _theta(model) if theta is None else theta
    return response(model, theta, posture=posture, body_mass=body_mass, freqs=freqs, **kw)


def _check(excinfo, *words):
    msg = str(excinfo.value)
    assert isinstance(excinfo.value, ValueError)
    assert msg and "\n" not in msg.strip(), f"message is not one line: {msg!r}"
    assert "Traceback" not in msg
    low = msg.lower()
    assert any(w.lower() in low for w in words), f"{msg!r} names none of {words}"


def test_error_is_a_value_error():
    assert issubclass(BayesfootError, ValueError)


def test_unknown_model():
    with pytest.raises(BayesfootError) as e:
        get_model("fas9")
    _check(e, "fas9")
    with pytest.raises(BayesfootError) as e:
        response("fas9", np.zeros(16), posture="neutral", body_mass=70.0, freqs=F)
    _check(e, "fas9")


@pytest.mark.parametrize("call", ["response", "default_log_params", "response_function"])
def test_unknown_posture(call):
    m = get_model("fas8")
    with pytest.raises(BayesfootError) as e:
        if call == "response":
            _resp(posture="sideways")
        elif call == "default_log_params":
            m.default_log_params("sideways")
        else:
            m.response_function("sideways")
    _check(e, "sideways")
    _check(e, "posture")


@pytest.mark.parametrize("mass", [0.0, -70.0])
def test_non_positive_body_mass(mass):
    with pytest.raises(BayesfootError) as e:
        _resp(body_mass=mass)
    _check(e, "mass")


@pytest.mark.parametrize("model,n", [("fas8", 15), ("fas8", 17), ("fas8", 14), ("fas7", 16)])
def test_wrong_length_theta(model, n):
    with pytest.raises(BayesfootError) as e:
        _resp(model=model, theta=np.zeros(n))
    expected = "16" if model == "fas8" else "14"
    _check(e, expected)
    _check(e, "param", "theta")


@pytest.mark.parametrize("freqs", [[10.0, 5.0, 20.0], [1.0, 1.0, 2.0], F[::-1]])
def test_non_increasing_freqs(freqs):
    with pytest.raises(BayesfootError) as e:
        _resp(freqs=np.asarray(freqs))
    _check(e, "increasing")


@pytest.mark.parametrize("freqs", [[0.0, 1.0, 2.0], [-1.0, 1.0, 2.0], [-3.0, -2.0, -1.0]])
def test_non_positive_freqs(freqs):
    with pytest.raises(BayesfootError) as e:
        _resp(freqs=np.asarray(freqs))
    _check(e, "positive")


def test_unknown_am_method():
    with pytest.raises(BayesfootError) as e:
        _resp(am_method="momentum")
    _check(e, "momentum")


@pytest.mark.parametrize("bad", [dict(k=-np.ones(3)), dict(c=-np.ones(3)), dict(eta=-np.ones(3)), dict(k=np.ones(2))])
def test_bad_insole(bad):
    kw = dict(k=np.full(3, 1e5), c=np.ones(3), eta=np.full(3, 0.1))
    kw.update(bad)
    with pytest.raises(BayesfootError) as e:
        _resp(insole=Insole(**kw))
    _check(e, "insole")


@pytest.mark.parametrize("model,n", [("fas8", 15), ("fas8", 17), ("fas7", 16)])
def test_response_function_rejects_wrong_length_theta(model, n):
    """The shape of theta is static under jit/vmap, so the pure function can (and
    must) refuse it at trace time: otherwise a fas8 vector fed to fas7 silently
    reads k_h as c_a, and a short vector reads out of bounds (JAX clamps)."""
    fn = get_model(model).response_function("neutral")
    with pytest.raises(BayesfootError) as e:
        fn(jnp.zeros(n), 70.0, jnp.asarray(F))
    _check(e, "16" if model == "fas8" else "14")
