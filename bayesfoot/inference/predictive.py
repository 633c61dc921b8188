"""Posterior predictive curves of a run: each subject's, the cohort mean's, a new subject's, and replicated
data."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from bayesfoot.inference import am_discrepancy
from bayesfoot.inference.hierarchical import TOE_SUBJECT_SITES
from bayesfoot.inference.likelihood import through_estimator, white_complex_noise
from bayesfoot.inference.observations import (
    Observations,
)
from bayesfoot.inference.run_file import complex_parts
from bayesfoot.models import get_model
from bayesfoot.models.soft_tissue import with_soft_tissue

PREDICTIVE_KEYS = ("t_subject", "t_cohort_mean", "t_new_subject", "t_rep", "t_expected", "am_subject",
                   "am_cohort_mean", "am_new_subject")


def toe_predictive_values(samples: dict, take, n: int, n_sub: int):
    """Per kept draw: the subjects' toe f_r and ζ (n, S) each, and (f_r, ζ, their log-spreads) (n, 4).

    Without per-subject values every subject has the population's and the spreads are 0;
    without a toe resonance all are ones and zeros (unused).
    """
    if "toe_fr_hz" not in samples:
        return jnp.ones((n, n_sub)), jnp.ones((n, n_sub)), jnp.concatenate([jnp.ones((n, 2)), jnp.zeros((n, 2))], 1)
    pop = [take(k) for k in TOE_SUBJECT_SITES]
    per_subject = [take(v) if v in samples else jnp.broadcast_to(p[:, None], (n, n_sub))
                   for p, (_, v) in zip(pop, TOE_SUBJECT_SITES.values())]
    spread = [take(sd) if sd in samples else jnp.zeros(n) for sd, _ in TOE_SUBJECT_SITES.values()]
    return per_subject[0], per_subject[1], jnp.stack(pop + spread, axis=1)


def posterior_predictive(
    model: str, posture: str, samples: dict, obs: Observations, freqs_full: np.ndarray,
    n_keep: int, seed: int, use_am: bool,
    estimator: tuple[np.ndarray, np.ndarray | None] | None = None,
) -> xr.Dataset:
    """Thinned posterior predictive, stored as float32 real/imaginary parts.

    Per kept draw: replicated observations (model + white noise of sd σ_t per real or imaginary part) in the
    band, about what the H1 estimator measures
    of the subject's model where the run models it (``estimator``: hierarchical.estimator_nodes's nodes and
    stencil; that expectation is also stored, as ``t_expected``), else about the model itself; noise-free
    model curves per subject, their cohort mean, and a new subject drawn from the
    population (cohort-mean body mass) on the data's full frequency grid and on
    the apparent-mass grid. With ``toe_fr_hz`` in the draws (``toe_resonance``) the
    toes' curves include the soft-tissue factor (``toe_resonance_per_subject``: each
    subject's own; a new subject's drawn from the subjects' spread); with ``am_delta`` (``am_discrepancy``)
    the apparent-mass curves include the fitted discrepancy factor 1 + δ(f).
    """
    fn = jax.vmap(get_model(model).response_function(posture), in_axes=(0, 0, None))
    n_chain, n_draw = samples["mu"].shape[:2]
    step = max(1, int(np.ceil(n_chain * n_draw / n_keep)))
    draw_idx = np.arange(0, n_draw, step)
    freqs_am = obs.freqs_am if use_am else np.zeros(0)
    stencil = None if estimator is None else estimator[1]
    nodes = np.zeros(0) if stencil is None else np.asarray(estimator[0])
    f_all = jnp.asarray(np.concatenate([freqs_full, nodes, freqs_am]))
    n_full = len(freqs_full)
    n_t = n_full + len(nodes)  # the transmissibility's frequencies in f_all: the full grid, then the nodes
    band_idx = jnp.asarray(np.searchsorted(freqs_full, obs.freqs))
    mass = jnp.asarray(obs.body_mass)
    mean_mass = jnp.full((1,), float(obs.body_mass.mean()))

    toe = obs.areas.index("toes") if "toe_fr_hz" in samples else -1
    with_delta = use_am and am_discrepancy.SITE in samples
    basis = jnp.asarray(am_discrepancy.spline_basis(freqs_am, samples[am_discrepancy.SITE].shape[-2])
                        if with_delta else np.zeros((len(freqs_am), 1)))

    def one(args):
        theta, mu, tau, sigma_t, toe_fr, toe_zeta, toe_new, delta_w, key = args
        k1, k2, k3 = jax.random.split(key, 3)
        t, am = fn(theta, mass, f_all)
        t_new, am_new = fn((mu + tau * jax.random.normal(k1, mu.shape))[None], mean_mass, f_all)
        if toe >= 0:  # the subjects' own f_r and ζ (S,); a new subject's drawn about the population's
            fr_new, zeta_new = toe_new[:2] * jnp.exp(toe_new[2:] * jax.random.normal(k3, (2,)))
            t = with_soft_tissue(t, f_all, toe, toe_fr[:, None], toe_zeta[:, None])
            t_new = with_soft_tissue(t_new, f_all, toe, fr_new, zeta_new)
        shape = (theta.shape[0], band_idx.shape[0], t.shape[-1])
        noise = white_complex_noise(k2, shape, sigma_t)
        am_factor = am_discrepancy.factor(basis, delta_w) if with_delta else 1.0
        t_full, am_sub, am_new = t[:, :n_full], am[:, n_t:] * am_factor, am_new[0, n_t:] * am_factor
        t_band = (t_full[:, band_idx] if stencil is None
                  else through_estimator(jnp.asarray(stencil), t[:, n_full:n_t]))
        return (t_full, t_full.mean(0), t_new[0, :n_full], t_band + noise, t_band,
                am_sub, am_sub.mean(0), am_new)

    def take(name):
        return jnp.asarray(samples[name][:, draw_idx]).reshape((-1,) + samples[name].shape[2:])

    keys = jax.random.split(jax.random.PRNGKey(seed + 1), n_chain * len(draw_idx))
    toe_fr, toe_zeta, toe_new = toe_predictive_values(samples, take, len(keys), len(obs.subjects))
    delta_w = take(am_discrepancy.SITE) if with_delta else jnp.zeros((len(keys), 1, 2))
    res = jax.jit(lambda a: jax.lax.map(one, a))(
        (take("theta"), take("mu"), take("tau"), take("sigma_t"), toe_fr, toe_zeta, toe_new, delta_w, keys))
    arr = {k: np.asarray(v).reshape((n_chain, len(draw_idx)) + v.shape[1:]) for k, v in zip(PREDICTIVE_KEYS, res)}
    coords = {
        "chain": np.arange(n_chain), "draw": draw_idx, "subject": list(obs.subjects), "area": list(obs.areas),
        "frequency_full": freqs_full, "frequency": obs.freqs, "frequency_am": freqs_am,
    }
    cd = ["chain", "draw"]
    layout = {
        "transmissibility": ("t_rep", cd + ["subject", "frequency", "area"]),
        "t_subject": ("t_subject", cd + ["subject", "frequency_full", "area"]),
        "t_cohort_mean": ("t_cohort_mean", cd + ["frequency_full", "area"]),
        "t_new_subject": ("t_new_subject", cd + ["frequency_full", "area"]),
    }
    if stencil is not None:
        layout["t_expected"] = ("t_expected", cd + ["subject", "frequency", "area"])
    if use_am:
        layout |= {
            "am_subject": ("am_subject", cd + ["subject", "frequency_am"]),
            "am_cohort_mean": ("am_cohort_mean", cd + ["frequency_am"]),
            "am_new_subject": ("am_new_subject", cd + ["frequency_am"]),
        }
    out = {}
    for name, (key, dims) in layout.items():
        out |= complex_parts(name, arr[key], dims, coords)
    return xr.Dataset(out)
