"""Hand-built SYNTHETIC run files (the layout of ``bayesfoot sample`` output) for fast design tests.

The posterior is made up around the model's default parameters (thesis Table 17):
it is not a fit, only a posterior-shaped input with the real model's parameter names.
"""

import json

import arviz as az
import numpy as np
import xarray as xr

from bayesfoot.models import get_model

VARYING = ("k_a", "k_b", "k_e", "k_f", "k_h", "c_a", "c_b", "c_e", "c_h")  # as in a real run of the cohort


def make_idata(model="fas8", posture="backward", n_chain=2, n_draw=20, n_sub=3, seed=0, band=(10.0, 100.0),
               attr_model=None, spread=0.15, all_postures=False, toe_resonance=None):
    """``toe_resonance=(f_r [Hz], ζ)`` adds a --toe-resonance run's sites (constant draws; single posture)."""
    rng = np.random.default_rng(seed)
    m = get_model(model)
    names = list(m.param_names)
    postures = ["neutral", "forward", "backward"] if all_postures else [posture]
    base = np.stack([m.default_log_params(p) for p in postures])  # (Q, P)
    mu = base[None, None] + 0.03 * rng.standard_normal((n_chain, n_draw, len(postures), len(names)))
    varying = np.array([n in VARYING for n in names])
    tau = np.where(varying, spread * np.exp(0.1 * rng.standard_normal((n_chain, n_draw, len(names)))), 0.0)
    z = rng.standard_normal((n_chain, n_draw, 1, n_sub, len(names)))
    theta = mu[:, :, :, None, :] + tau[:, :, None, None, :] * z
    subjects = [f"S{i + 1:02d}" for i in range(n_sub)]
    if not all_postures:
        mu, theta = mu[:, :, 0], theta[:, :, 0]
        dims = {"mu": ["parameter"], "theta": ["subject", "parameter"]}
    else:
        dims = {"mu": ["posture", "parameter"], "theta": ["posture", "subject", "parameter"]}
    extra = {}
    if toe_resonance is not None:
        extra = {k: np.full((n_chain, n_draw), float(v)) for k, v in zip(("toe_fr_hz", "toe_zeta"), toe_resonance)}
    idata = az.from_dict(
        posterior={"mu": mu, "tau": tau, "theta": theta, "sigma_t": np.full((n_chain, n_draw, 5), 0.02)} | extra,
        coords={"parameter": names, "subject": subjects, "posture": postures, "area": list(m.outputs)},
        dims=dims | {"tau": ["parameter"], "sigma_t": ["area"]},
    )
    mass = 70.0 + 8.0 * rng.standard_normal(n_sub)
    idata.add_groups(constant_data=xr.Dataset(
        {"body_mass_kg": xr.DataArray(mass, dims=["subject"], coords={"subject": subjects})}))
    attrs = {"model": attr_model or model, "posture": "all" if all_postures else posture,
             "band_hz": json.dumps(list(band)), "synthetic": 1, "data_title": "SYNTHETIC hand-built test posterior"}
    for g in idata.groups():
        idata[g].attrs.update(attrs)
    return idata


def write_idata(idata, path):
    idata.to_netcdf(str(path))
    return path


def make_identify_case(n_sub=3, n_chain=2, n_draw=20, posture="backward", seed=1, noise=0.01,
                       insole_k=(6.0e4, 5.0e4, 3.0e4), insole_c=(150.0, 80.0, 20.0), post_sd=0.02):
    """SYNTHETIC barefoot posterior (per-subject draws around a truth) and insole data simulated on that truth.

    Returns (idata, dataset, truth_theta (S, P), (k, c) of the simulated insole).
    """
    from bayesfoot.data.schema import AREAS, build_dataset
    from bayesfoot.models import Insole

    rng = np.random.default_rng(seed)
    m = get_model("fas8")
    names = list(m.param_names)
    varying = np.array([n in VARYING for n in names])
    truth = m.default_log_params(posture) + np.where(varying, 0.15, 0.0) * rng.standard_normal((n_sub, len(names)))
    theta = truth[None, None] + post_sd * rng.standard_normal((n_chain, n_draw, n_sub, len(names)))
    mu = theta.mean(axis=2)
    tau = np.broadcast_to(np.where(varying, 0.15, 0.0), (n_chain, n_draw, len(names)))
    subjects = [f"S{i + 1:02d}" for i in range(n_sub)]
    idata = az.from_dict(
        posterior={"mu": mu, "tau": tau, "theta": theta},
        coords={"parameter": names, "subject": subjects},
        dims={"mu": ["parameter"], "tau": ["parameter"], "theta": ["subject", "parameter"]},
    )
    mass = 70.0 + 8.0 * rng.standard_normal(n_sub)
    idata.add_groups(constant_data=xr.Dataset(
        {"body_mass_kg": xr.DataArray(mass, dims=["subject"], coords={"subject": subjects})}))
    for g in idata.groups():
        idata[g].attrs.update({"model": "fas8", "posture": posture, "band_hz": json.dumps([10.0, 100.0]),
                               "synthetic": 1})
    f = np.arange(10.0, 101.0, 5.0)
    ins = Insole.viscous(np.array(insole_k), np.array(insole_c))
    fn = m.response_function(posture)
    t = np.zeros((n_sub, 1, len(AREAS), len(f)), complex)
    for s in range(n_sub):
        t[s, 0] = np.asarray(fn(truth[s], mass[s], f, ins)[0]).T
    t += noise * (rng.standard_normal(t.shape) + 1j * rng.standard_normal(t.shape))
    ds = build_dataset(
        transmissibility=t, coherence=np.full(t.shape, 0.99), frequency=f, subjects=subjects,
        postures=[posture], locations=list(AREAS), anthropometry={"body_mass_kg": mass},
        attrs={"synthetic": 1, "title": "SYNTHETIC insole measurements (simulated known insole)"},
    )
    return idata, ds, truth, (np.array(insole_k), np.array(insole_c))
