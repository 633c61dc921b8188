"""Read a run file (``bayesfoot sample`` output) into what the design and identification need.

Reads the file only (never refits): posterior μ, τ (log scale, ``parameter`` dim)
and θ (``subject``, ``parameter``), the subjects' body masses (constant_data
``body_mass_kg``), and model, posture and band from the attributes. Handles the
single-posture layout and the ``--posture all`` layout (a ``posture`` dim on μ, θ,
…), from which one posture is selected.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bayesfoot.errors import BayesfootError
from bayesfoot.models import POSTURES, get_model, list_models


class RunPosterior(NamedTuple):
    """Posterior of one posture, draws flattened over chains.

    mu, tau: (D, P) log-scale population median and spread; theta: (D, S, P) per subject;
    body_mass_kg: (S,); band_hz: the calibration band (the model's validated range).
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

    @property
    def n_draws(self) -> int:
        return self.mu.shape[0]

    @property
    def mean_body_mass_kg(self) -> float:
        return float(self.body_mass_kg.mean())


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


def load_run_posterior(
    path: str | os.PathLike, posture: str | None = None, expect_model: str | None = None
) -> RunPosterior:
    """Load and check a run file; raise a one-line :class:`BayesfootError` for a bad one."""
    from bayesfoot.inference.run import read_run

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
    if "toe_fr_hz" in post:
        raise BayesfootError(f"{p}: run was made with --toe-resonance, which insole design does not model yet; "
                             "use a run without it")
    available = [str(x) for x in post["posture"].values] if "posture" in post.dims else []
    chosen = _choose_posture(str(attrs.get("posture", "")), posture, str(p), available)
    if chosen not in POSTURES:
        raise BayesfootError(f"{p}: unknown posture {chosen!r} in the run file")
    try:
        band = tuple(float(x) for x in json.loads(attrs["band_hz"]))
    except (KeyError, ValueError, TypeError):
        raise BayesfootError(f"{p}: run file has no readable band_hz attribute") from None
    if "constant_data" not in idata.groups() or "body_mass_kg" not in idata.constant_data:
        raise BayesfootError(f"{p}: run file has no constant_data body_mass_kg")
    mass = np.asarray(idata.constant_data["body_mass_kg"].values, dtype=float)
    mu, tau, theta = (_flat(post[v], chosen) for v in ("mu", "tau", "theta"))
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(tau)) and np.all(np.isfinite(theta))):
        raise BayesfootError(f"{p}: posterior mu, tau or theta has non-finite values")
    return RunPosterior(
        path=str(p), model=model_name, posture=chosen, band_hz=(band[0], band[1]), param_names=names,
        subjects=tuple(str(s) for s in post["subject"].values), mu=mu, tau=tau, theta=theta,
        body_mass_kg=mass, synthetic=bool(int(attrs.get("synthetic", 0))),
    )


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
    z = np.random.default_rng(seed).standard_normal((n, run.mu.shape[1]))
    return run.mu[idx] + run.tau[idx] * z
