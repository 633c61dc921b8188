"""How much the shear (``--shear``) straightens a run's posterior, measured on its own draws.

For a single-posture run with pooled parameters, this rebuilds the run's model
(from its stored configuration and data file), computes the shear's slopes
(``bayesfoot.inference.shear``) at the posterior mode given τ and, for contrast,
at the least-squares start without optimising, and maps the run's draws of the
subject parameters into each set of coordinates u_s = θ_s − h_s(φ): the shear's
h_s(φ) = B_s (e^(φ − φ₀) − 1) and, for contrast, the linear B_s (φ − φ₀). It
prints, per coordinate system:
- the largest |correlation| between a pooled μ and any subject's coordinate;
- the condition number of the posterior correlation matrix of all sampled
  coordinates (μ, log τ, the subject sites, the noise and other population sites),
  which is what a diagonal mass matrix leaves for NUTS to cope with.
The model is the same in every coordinate system; only the geometry changes.
(Centred random effects only: there θ̃_s = θ_s.)

Usage: python benchmarks/shear_geometry.py RUN.nc
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
from recovery_replicates import run_data_path

import bayesfoot  # noqa: F401
from bayesfoot.data import load_measurements
from bayesfoot.inference import RunConfig
from bayesfoot.inference.hierarchical import shear_shift
from bayesfoot.inference.run import prepare_sampler
from bayesfoot.inference.shear import shear_slopes

LOG_SCALE = ("tau", "sigma_t", "sigma_am", "toe_fr_hz", "toe_zeta")


def linear_shift(slopes: np.ndarray, pooled_mu: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """B_s (φ − φ₀): the shear's first-order part, for contrast with its exponential form."""
    return jnp.einsum("svq,q->sv", slopes, pooled_mu - reference)


def sampled_coordinates(post, varying: np.ndarray, slopes: np.ndarray | None, reference: np.ndarray | None,
                        pooled: np.ndarray, shift=shear_shift) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(all sampled coordinates (N, D), μ of the pooled parameters (N, Q), subject coordinates (N, S, V))."""
    n = post.sizes["chain"] * post.sizes["draw"]
    mu = post["mu"].values.reshape(n, -1)
    u = post["theta"].values.reshape(n, post.sizes["subject"], -1)[:, :, varying]
    if slopes is not None:
        u = u - np.asarray(jax.vmap(lambda m: shift(slopes, m, reference))(mu[:, pooled]))
    cols = [mu, u.reshape(n, -1)]
    for name in LOG_SCALE + ("am_delta",):
        if name in post:
            x = post[name].values.reshape(n, -1)
            if name == "tau":
                x = x[:, varying]
            cols.append(np.log(x) if name in LOG_SCALE else x)
    return np.concatenate(cols, axis=1), mu[:, pooled], u


def geometry(x: np.ndarray, phi: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """(largest |corr(pooled μ, subject coordinate)|, condition number of the correlation matrix)."""
    keep = x.std(axis=0) > 0
    corr = np.corrcoef(x[:, keep].T)
    ev = np.linalg.eigvalsh(corr)
    flat = u.reshape(len(u), -1)
    cross = np.corrcoef(np.concatenate([phi, flat], axis=1).T)[: phi.shape[1], phi.shape[1]:]
    return float(np.nanmax(np.abs(cross))), float(ev[-1] / ev[0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    args = ap.parse_args()
    idata = az.from_netcdf(args.run)
    post = idata.posterior
    cfg = RunConfig.from_json(post.attrs["run_config"])
    if cfg.posture == "all":
        raise SystemExit(f"{args.run}: a joint run; this benchmark takes single-posture runs")
    data = load_measurements(run_data_path(args.run, post.attrs["data_source"]))
    setup = prepare_sampler(data, dataclasses.replace(cfg, shear=False),
                            log=lambda _: None)
    varying = setup.varying
    if len(varying) == len(setup.informed) or not setup.informed[varying].all():
        raise SystemExit(f"{args.run}: needs pooled parameters and centred random effects")
    n_par, n_sub = len(setup.informed), post.sizes["subject"]
    pooled = np.setdiff1d(np.arange(n_par), varying)
    print(f"run {args.run}: {len(varying)} random-effect parameters, pooled: "
          f"{', '.join(str(p) for p in post['parameter'].values[pooled])}")
    at_mode, at_start = (shear_slopes(setup.model_fn, setup.init, varying, n_par, n_sub, max_iter=iters)
                         for iters in (5000, 0))
    rows = [("plain (no shear)", None, shear_shift),
            ("shear, slopes at the mode given tau", at_mode, shear_shift),
            ("  the same, linear in phi", at_mode, linear_shift),
            ("shear, slopes at the start", at_start, shear_shift)]
    print(f"{'coordinates':40s} {'max |corr(pooled mu, subject)|':>31s} {'condition number':>17s}")
    for label, sh, shift in rows:
        x, phi, u = sampled_coordinates(post, varying, None if sh is None else sh.slopes,
                                        None if sh is None else sh.reference, pooled, shift)
        worst, cond = geometry(x, phi, u)
        print(f"{label:40s} {worst:31.2f} {cond:17.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
