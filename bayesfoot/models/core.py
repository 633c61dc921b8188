"""The public model object, the model registry and the validated ``response`` entry point."""

from __future__ import annotations

from functools import cached_property

import jax
import numpy as np

from bayesfoot._jax import float64
from bayesfoot.errors import BayesfootError
from bayesfoot.models.geometry import posture_angles_rad
from bayesfoot.models.insole import Insole, validate_insole
from bayesfoot.models.linear import LinearModel, linearise
from bayesfoot.models.response import AM_METHODS, ResponseFn, make_response_function
from bayesfoot.models.spec import ModelSpec, ParamInfo


class Model:
    """A registered lumped model: parameter names, defaults and response functions."""

    def __init__(self, spec: ModelSpec):
        self.spec = spec
        self._fns: dict[tuple[str, str], ResponseFn] = {}
        self._jitted: dict[tuple[str, str], ResponseFn] = {}

    def __repr__(self) -> str:
        return f"Model({self.name!r}: {self.spec.description})"

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def outputs(self) -> tuple[str, ...]:
        return self.spec.outputs

    @cached_property
    def parameters(self) -> tuple[ParamInfo, ...]:
        """Log-parameters in order: stiffness k of each element, then damping c."""
        els = self.spec.elements
        ks = [ParamInfo(f"k_{e.letter}", f"k_{e.slug}", f"{e.label} stiffness", e.k_units) for e in els]
        cs = [ParamInfo(f"c_{e.letter}", f"c_{e.slug}", f"{e.label} damping", e.c_units) for e in els]
        return tuple(ks + cs)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def n_params(self) -> int:
        return len(self.parameters)

    def param_index(self, name: str) -> int:
        """Index of a parameter given its canonical name (``k_e``) or alias (``k_heel_pad``)."""
        for i, p in enumerate(self.parameters):
            if name in (p.name, p.alias):
                return i
        raise BayesfootError(f"model {self.name!r} has no parameter {name!r}; known: {', '.join(self.param_names)}")

    def default_params(self, posture: str) -> tuple[np.ndarray, np.ndarray]:
        """Linear-scale (k, c) defaults for a posture (see the model module for sources)."""
        posture_angles_rad(posture)  # validates the posture name
        k, c = self.spec.default_params(posture)
        return np.asarray(k, dtype=float), np.asarray(c, dtype=float)

    def default_log_params(self, posture: str) -> np.ndarray:
        """Natural logs of the default (k, c) for a posture, shape (n_params,)."""
        return np.log(np.concatenate(self.default_params(posture)))

    def linear_model(self, posture: str) -> LinearModel:
        """Constant matrices (G, P, M0, M1) of the model linearised in a posture."""
        return linearise(self.spec, posture_angles_rad(posture))

    @float64
    def response_function(self, posture: str, am_method: str = "reaction") -> ResponseFn:
        """Pure JAX ``fn(log_params, body_mass_kg, freqs_hz, insole=None) -> (T, am)``.

        No input validation (it may be traced); use :func:`response` for checked calls.
        """
        key = (posture, am_method)
        if key not in self._fns:
            if am_method not in AM_METHODS:
                known = ", ".join(AM_METHODS)
                raise BayesfootError(f"unknown apparent-mass method {am_method!r}; expected one of {known}")
            self._fns[key] = make_response_function(self.spec, self.linear_model(posture), am_method)
        return self._fns[key]

    def _jitted_response(self, posture: str, am_method: str) -> ResponseFn:
        key = (posture, am_method)
        if key not in self._jitted:
            self._jitted[key] = jax.jit(self.response_function(posture, am_method))
        return self._jitted[key]


_REGISTRY: dict[str, Model] = {}


def register_model(spec: ModelSpec) -> Model:
    """Register a model variant under ``spec.name`` (replacing any earlier one)."""
    model = Model(spec)
    _REGISTRY[spec.name] = model
    return model


def list_models() -> tuple[str, ...]:
    return tuple(sorted(_REGISTRY))


@float64
def get_model(name: str | Model) -> Model:
    """Look up a registered model by name (``fas8``, ``fas7``, …)."""
    if isinstance(name, Model):
        return name
    if name not in _REGISTRY:
        raise BayesfootError(f"unknown model {name!r}; registered models: {', '.join(list_models())}")
    return _REGISTRY[name]


def _check_inputs(model: Model, theta, body_mass, freqs) -> tuple[np.ndarray, float, np.ndarray]:
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (model.n_params,):
        raise BayesfootError(
            f"model {model.name!r} takes {model.n_params} log-parameters "
            f"({', '.join(model.param_names)}), got shape {theta.shape}"
        )
    if not np.all(np.isfinite(theta)):
        bad = [model.param_names[i] for i in np.flatnonzero(~np.isfinite(theta))]
        raise BayesfootError(f"log-parameters must be finite; not finite: {', '.join(bad)}")
    mass = np.asarray(body_mass, dtype=float)
    if mass.shape != () or not np.isfinite(mass) or mass <= 0:
        raise BayesfootError(f"body mass must be one positive number in kg, got {body_mass!r}")
    f = np.asarray(freqs, dtype=float)
    if f.ndim != 1 or f.size == 0:
        raise BayesfootError(f"frequencies must be a non-empty 1-D grid in Hz, got shape {f.shape}")
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise BayesfootError("frequencies must be finite and positive (Hz)")
    if np.any(np.diff(f) <= 0):
        i = int(np.flatnonzero(np.diff(f) <= 0)[0])
        raise BayesfootError(
            f"frequencies must be strictly increasing; f[{i}]={f[i]} is followed by f[{i + 1}]={f[i + 1]}"
        )
    return theta, float(mass), f


@float64
def response(
    model: str | Model,
    theta,
    *,
    posture: str,
    body_mass: float,
    freqs,
    insole: Insole | None = None,
    am_method: str = "reaction",
) -> tuple[np.ndarray, np.ndarray]:
    """Validated frequency response of one subject.

    Args:
        model: registered model name or :class:`Model`.
        theta: log-parameters (natural logs of k then c, ``model.param_names`` order).
        posture: ``neutral``, ``forward`` or ``backward``.
        body_mass: subject body mass M [kg]; each foot carries M/2.
        freqs: strictly increasing positive frequencies [Hz].
        insole: optional series layer under the sole pads.
        am_method: ``reaction`` (constraint-reaction row) or ``pads`` (sum of pad forces).

    Returns:
        T: complex (len(freqs), 5) transmissibility plate → heel, ankle, midfoot, forefoot, toes.
        am: complex (len(freqs),) apparent mass normalised by body_mass / 2.
    """
    m = get_model(model)
    posture_angles_rad(posture)
    theta, mass, f = _check_inputs(m, theta, body_mass, freqs)
    if insole is not None:
        validate_insole(insole)
    if am_method not in AM_METHODS:
        m.response_function(posture, am_method)  # raises the clear error
    fn = m._jitted_response(posture, am_method)
    t, am = fn(theta, mass, f, insole)
    return np.asarray(t), np.asarray(am)
