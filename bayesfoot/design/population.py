"""Read a run file (``bayesfoot sample`` output) into what the design and identification need.

Reads the file only (never refits): posterior μ, τ (log scale, ``parameter`` dim)
and θ (``subject``, ``parameter``), the subjects' body masses (constant_data
``body_mass_kg``), and model, posture and band from the attributes. Handles the
single-posture layout and the ``--posture all`` layout (a ``posture`` dim on μ, θ,
…), from which one posture is selected. A ``toe_resonance`` run's soft-tissue
factor travels with the draws (see :class:`RunPosterior`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesfoot._jax import float64
from bayesfoot.errors import BayesfootError
from bayesfoot.inference.coordinates import new_subject_spread
from bayesfoot.inference.hierarchical import TOE_SUBJECT_SITES
from bayesfoot.models import POSTURES, get_model, list_models
from bayesfoot.models.soft_tissue import with_soft_tissue


class RunPosterior(NamedTuple):
    """Posterior of one posture, draws flattened over chains.

    mu, tau: (D, P) log-scale population median and spread (a joint ``posture_deviation`` run's spread of a
    subject in one posture, √(τ² + ω²)); theta: (D, S, P) per subject;
    body_mass_kg: (S,); band_hz: the calibration band (the model's validated range).
    With ``toe_resonance`` (a ``toe_resonance`` run) P is the model's parameters plus
    log f_r and log ζ of the toes' soft-tissue factor (τ = 0 for both when population-level;
    with ``toe_resonance_per_subject`` τ is their spread over subjects and θ each subject's
    own); :func:`design_response_function` applies the factor.
    """

    path: str
    model: str
    posture: str
    band_hz: tuple[float, float]
    param_names: tuple[str, ...]
    subjects: tuple[str, ...]
    mu: np.ndarray
    tau: np.ndarray
    theta: np.ndarray
    body_mass_kg: np.ndarray
    synthetic: bool
    toe_resonance: bool = False
    #: the run's convergence diagnostics (:func:`bayesfoot.inference.verdict.diagnostics_dict`); None where the
    #: file has none (not made by the sampler). A failed run is loaded only with ``accept_failed_run``.
    diagnostics: dict | None = None

    @property
    def n_draws(self) -> int:
        return self.mu.shape[0]

    @property
    def mean_body_mass_kg(self) -> float:
        return float(self.body_mass_kg.mean())

    @property
    def failed_checks(self) -> bool:
        """True when the run failed its convergence checks (loaded with ``accept_failed_run``)."""
        return self.diagnostics is not None and not self.diagnostics["ok"]

    @property
    def convergence_note(self) -> str:
        """``run.nc FAILED its convergence checks: …`` (or passed them, or has none)."""
        from bayesfoot.inference.verdict import verdict_words

        d = self.diagnostics
        return f"{self.path} " + (verdict_words(None) if d is None else verdict_words(d["ok"], d["failures"]))


def _flat(da, posture: str | None) -> np.ndarray:
    if "posture" in da.dims:
        da = da.sel(posture=posture)
    rest = [d for d in da.dims if d not in ("chain", "draw")]
    da = da.transpose("chain", "draw", *rest)
    return np.asarray(da.values, dtype=float).reshape((-1,) + da.shape[2:])


def _choose_posture(attr_posture: str, requested: str | None, path: str, available: list[str]) -> str:
    if attr_posture == "all":
        if requested is None:
            raise BayesfootError(
                f"{path}: run file holds all postures ({', '.join(available)}); choose one with --posture")
        if requested not in available:
            raise BayesfootError(f"{path}: posture {requested!r} not in the run file ({', '.join(available)})")
        return requested
    if requested is not None and requested != attr_posture:
        raise BayesfootError(f"{path}: run file is for posture {attr_posture!r}, not {requested!r}")
    return attr_posture


@float64
def load_run_posterior(
    path: str | os.PathLike, posture: str | None = None, expect_model: str | None = None,
    accept_failed_run: bool = False,
) -> RunPosterior:
    """Load and check a run file; raise a one-line :class:`BayesfootError` for a bad one, and for one that
    failed its convergence checks (its stored diagnostics) unless ``accept_failed_run``."""
    from bayesfoot.inference.run_file import read_run
    from bayesfoot.inference.verdict import checked_diagnostics, diagnostics_dict

    p = Path(path)
    idata = read_run(p)
    if "posterior" not in idata.groups() or "mu" not in idata.posterior:
        raise BayesfootError(f"{p}: not a bayesfoot run file (no posterior mu); make one with 'bayesfoot sample'")
    post = idata.posterior
    attrs = post.attrs
    model_name = str(attrs.get("model", ""))
    if model_name not in list_models():
        raise BayesfootError(
            f"{p}: run file is from model {model_name or '(none)'!r}, which bayesfoot does not have "
            f"(registered: {', '.join(list_models())})")
    if expect_model is not None and model_name != expect_model:
        raise BayesfootError(f"{p}: run file is from model {model_name!r}, expected {expect_model!r}")
    model = get_model(model_name)
    names = tuple(str(n) for n in post["parameter"].values)
    if names != model.param_names:
        raise BayesfootError(
            f"{p}: run file parameters ({', '.join(names)}) are not those of model {model_name!r} "
            f"({', '.join(model.param_names)}); the file is from another model")
    for var in ("tau", "theta"):
        if var not in post:
            raise BayesfootError(f"{p}: run file has no posterior {var!r}")
    available = [str(x) for x in post["posture"].values] if "posture" in post.dims else []
    chosen = _choose_posture(str(attrs.get("posture", "")), posture, str(p), available)
    if chosen not in POSTURES:
        raise BayesfootError(f"{p}: unknown posture {chosen!r} in the run file")
    diag = checked_diagnostics(idata, str(p), accept_failed_run)
    try:
        band = tuple(float(x) for x in json.loads(attrs["band_hz"]))
    except (KeyError, ValueError, TypeError):
        raise BayesfootError(f"{p}: run file has no readable band_hz attribute") from None
    if "constant_data" not in idata.groups() or "body_mass_kg" not in idata.constant_data:
        raise BayesfootError(f"{p}: run file has no constant_data body_mass_kg")
    mass = np.asarray(idata.constant_data["body_mass_kg"].values, dtype=float)
    mu, tau, theta = (_flat(post[v], chosen) for v in ("mu", "tau", "theta"))
    if "omega" in post:  # posture_deviation: a new subject in one posture also deviates from its shared effect
        tau = new_subject_spread(tau, _flat(post["omega"], chosen))
    toe = "toe_fr_hz" in post
    if toe:  # two more log-parameters: the population's, with each subject's own and their spread if fitted
        extra = np.log(np.stack([_flat(post[v], chosen) for v in TOE_SITES], axis=-1))
        spread = (np.stack([_flat(post[v], chosen) for v in TOE_SPREAD_SITES], axis=-1)
                  if TOE_SPREAD_SITES[0] in post else np.zeros_like(extra))
        own = (np.log(np.stack([_flat(post[v], chosen) for v in TOE_OWN_SITES], axis=-1))
               if TOE_OWN_SITES[0] in post else np.broadcast_to(extra[:, None, :], theta.shape[:2] + (2,)))
        mu, tau = np.concatenate([mu, extra], axis=1), np.concatenate([tau, spread], axis=1)
        theta = np.concatenate([theta, own], axis=2)
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(tau)) and np.all(np.isfinite(theta))):
        raise BayesfootError(f"{p}: posterior mu, tau or theta has non-finite values")
    return RunPosterior(
        path=str(p), model=model_name, posture=chosen, band_hz=(band[0], band[1]), param_names=names,
        subjects=tuple(str(s) for s in post["subject"].values), mu=mu, tau=tau, theta=theta,
        body_mass_kg=mass, synthetic=bool(int(attrs.get("synthetic", 0))), toe_resonance=toe,
        diagnostics=None if diag is None else diagnostics_dict(diag),
    )


#: posterior sites of the toes' soft-tissue factor, in the order of the two extra columns: the population's,
#: their spread over subjects and each subject's own (the last two with ``toe_resonance_per_subject``)
TOE_SITES = tuple(TOE_SUBJECT_SITES)
TOE_SPREAD_SITES = tuple(sd for sd, _ in TOE_SUBJECT_SITES.values())
TOE_OWN_SITES = tuple(own for _, own in TOE_SUBJECT_SITES.values())


def design_response_function(run: RunPosterior) -> Callable:
    """The response function fn(θ, mass, freqs, insole) the design evaluates for ``run``'s draws.

    Without a toe resonance it is the model's. With one, θ carries log f_r and log ζ after
    the model's parameters, and the toes' output is multiplied by the soft-tissue factor.
    The factor describes tissue between the toe bone and the marker, above the sole pad,
    so an insole under the pad leaves it unchanged (an assumption, docs/insole.md).
    """
    if not run.toe_resonance:
        return get_model(run.model).response_function(run.posture)
    return _with_toe_factor(run.model, run.posture)


@lru_cache(maxsize=16)
def _with_toe_factor(model_name: str, posture: str) -> Callable:
    """Cached, so jitted design code that keys on the function is compiled once per model and posture."""
    m = get_model(model_name)
    base, toe, n = m.response_function(posture), m.outputs.index("toes"), m.n_params

    def fn(theta, body_mass, freqs, insole=None):
        t, am = base(theta[:n], body_mass, freqs, insole)
        return with_soft_tissue(t, freqs, toe, jnp.exp(theta[n]), jnp.exp(theta[n + 1])), am

    return fn


def draw_indices(n_available: int, n: int) -> np.ndarray:
    """``n`` posterior draws spread evenly over the flattened chains (with repeats if n > available)."""
    return np.floor(np.linspace(0, n_available, n, endpoint=False)).astype(int) % n_available


def new_subject_thetas(run: RunPosterior, n: int, seed: int) -> np.ndarray:
    """θ = μ + τ⊙z for ``n`` posterior draws, z ~ N(0, I): log-parameters of new subjects (n, P).

    Fixed by ``seed`` (common random numbers: the same draws for every design).
    """
    if n < 1:
        raise BayesfootError(f"number of posterior draws must be at least 1, got {n}")
    idx = draw_indices(run.n_draws, n)
    n_model = len(run.param_names)  # the model's parameters; a toe resonance's columns follow, with τ = 0
    z = np.random.default_rng(seed).standard_normal((n, n_model))  # the same z with or without toe columns
    return run.mu[idx] + run.tau[idx] * np.pad(z, ((0, 0), (0, run.mu.shape[1] - n_model)))
