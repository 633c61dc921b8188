"""Which directions limit NUTS's step at the sampler's start: eigen-analysis of the potential's Hessian H at the
start values, in the metric of the starting inverse mass M⁻¹ (SYNTHETIC bundled cohort unless --data).

A leapfrog step is stable below about 2/√λ_max, λ the eigenvalues of Lᵀ H L with M⁻¹ = L Lᵀ; an eigenvalue far
above 1 is a direction whose start variance is far above the posterior's. Prints the largest eigenvalues, the
sites that make up their eigenvectors, and the sites of largest H_ii·M⁻¹_ii.

Usage:
    python benchmarks/start_stiffness.py [--posture backward] [--data FILE] [--config FILE.toml]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bayesfoot._jax import use_float64

use_float64()  # the physics in float64 (bayesfoot._jax)

import jax  # noqa: E402

from bayesfoot.data import load_default_cohort, load_measurements  # noqa: E402
from bayesfoot.data.schema import POSTURES  # noqa: E402
from bayesfoot.inference.calibration import with_chosen_components  # noqa: E402
from bayesfoot.inference.config import RunConfig, read_config_file  # noqa: E402
from bayesfoot.inference.potential import flat_potential  # noqa: E402
from bayesfoot.inference.run import prepare_sampler  # noqa: E402


def dense_inverse_mass(inverse_mass: dict, index: dict[str, np.ndarray], n: int) -> np.ndarray:
    """(n, n) starting inverse mass on the flat vector of :func:`~bayesfoot.inference.potential.flat_potential`
    (``index``: each site's positions) from blocks of sites; a site in no block: 1."""
    out = np.zeros((n, n))
    for block, mat in inverse_mass.items():
        idx = np.concatenate([index[k].ravel() for k in block])
        mat = np.asarray(mat)
        out[np.ix_(idx, idx)] = mat if mat.ndim == 2 else np.diag(mat)
    for idx in index.values():
        idx = idx.ravel()
        if not out[idx].any():
            out[np.ix_(idx, idx)] = np.eye(idx.size)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--posture", default="backward", choices=POSTURES, help="one posture (not the joint model)")
    ap.add_argument("--data", help="measurements file (default: the bundled SYNTHETIC cohort)")
    ap.add_argument("--config", help="TOML file of [model]/[sampler] options, as bayesfoot sample --config")
    args = ap.parse_args()
    ds = load_measurements(args.data) if args.data else load_default_cohort()
    options = read_config_file(args.config) if args.config else {}
    cfg = RunConfig(posture=args.posture, **options)
    cfg, _, lsq = with_chosen_components(ds, cfg, source="data", log=print)
    setup = prepare_sampler(ds, cfg, log=print, lsq_start=lsq[0] if lsq else None)
    potential, x0, index = flat_potential(setup.model_fn, setup.init)
    names = np.empty(x0.size, dtype=object)
    for k, idx in index.items():
        names[idx.ravel()] = [f"{k}[{q}]" for q in range(idx.size)]
    minv = dense_inverse_mass(setup.inverse_mass or {}, index, x0.size)
    t0 = time.perf_counter()
    hess = np.asarray(jax.jit(jax.hessian(potential))(x0))
    print(f"{x0.size} unconstrained coordinates; Hessian in {time.perf_counter() - t0:.0f} s")
    chol = np.linalg.cholesky(0.5 * (minv + minv.T))
    lam, vec = np.linalg.eigh(chol.T @ (0.5 * (hess + hess.T)) @ chol)
    print(f"largest eigenvalues of L'HL: {np.round(lam[-8:][::-1], 1)}; stable step below about "
          f"{2 / np.sqrt(lam[-1]):.3g}")
    for r in range(1, 6):
        top = np.argsort(-np.abs(vec[:, -r]))[:5]
        print(f"  {lam[-r]:10.1f}: " + ", ".join(f"{names[q]} {vec[q, -r]:+.2f}" for q in top))
    ratio = np.diag(hess) * np.diag(minv)
    print("largest H_ii * Minv_ii:")
    for q in np.argsort(-ratio)[:10]:
        print(f"  {ratio[q]:10.1f}  {names[q]}  (posterior sd about {1 / np.sqrt(max(hess[q, q], 1e-300)):.3g}, "
              f"start sd {np.sqrt(minv[q, q]):.3g})")


if __name__ == "__main__":
    main()
