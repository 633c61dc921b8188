"""Which population medians do the data inform? Profile likelihood of a shift shared by every subject.

On a SYNTHETIC cohort the truth is known. For one log-parameter, every subject's true value is shifted by the
same d, and each subject's other log-parameters are refitted (bounded least squares, ±4 log units about the
truth), so that the change in the cohort's log-likelihood is what the data say about the population median
when everything else may follow. A flat profile means the data do not inform it; a profile flat on one side
gives a bound only.

Blocks (``--blocks``): ``four``: the heel, ankle, midfoot and forefoot, where fas8 at the truth *is* the
noise-free synthetic response, so nothing but noise is misfitted; ``toes``: those and the toes, with each
subject's own toe soft-tissue factor (f_r, ζ) refitted (the synthetic toes differ marker by marker);
``am``: those and the apparent mass, which the synthetic cohort makes with another body model (model 2a,
DATA.md); ``all``: every area (the toes with their factor) and the apparent mass, the blocks the sampler
fits. Each area is weighted by its noise at the truth (the r.m.s. of the data minus the noise-free area
response); the apparent mass by the r.m.s. of its misfit at the truth, as the sampler's noise scales would
weight them.

Usage: python benchmarks/profile_shift.py [--params k_c,k_d] [--blocks four toes am all] [--data COHORT.nc]
       [--shifts -3,-2,-1,0,1]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np
from scipy.optimize import least_squares

import bayesfoot._jax  # noqa: F401  (float64 in JAX)
from bayesfoot.data import default_cohort_path, load_measurements, read_truth
from bayesfoot.data.synthetic import true_transmissibility
from bayesfoot.inference.lsq import _residual_builder, toe_factor_bounds
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.models import get_model

SHIFTS = (-3.0, -2.0, -1.0, 0.0, 1.0)  # log units, shared by every subject
FREE_RANGE = 4.0  # the refitted log-parameters may move this far from the truth
POSTURE, BAND = "backward", (10.0, 100.0)


def true_area_response(ds, outputs: tuple[str, ...], posture: str = POSTURE, band: tuple[float, float] = BAND,
                       stride: int = 1) -> np.ndarray:
    """(S, F, A) noise-free area responses of the synthetic truth (toe resonances included), in the band: the
    truth's marker responses put in place of the data's and area-averaged as the observations are."""
    t = true_transmissibility(ds)
    clean = ds.assign(transmissibility_re=t.real, transmissibility_im=t.imag)
    return observations_from_dataset(clean, posture, band, outputs, stride=stride).t


def rms_part(r: np.ndarray, axis) -> np.ndarray:
    """r.m.s. per real or imaginary part."""
    return np.sqrt(np.mean(r.real**2 + r.imag**2, axis=axis) / 2)


def profile_cost(resid, jac, start: np.ndarray, j: int, shift: float, extra: tuple) -> float:
    """One subject's least-squares cost ½Σr² (−log-likelihood + const) with log-parameter j fixed at
    start[j] + shift and the others refitted within ±FREE_RANGE of ``start``; ``extra``: the residuals' data."""
    free = np.delete(np.arange(start.size), j)
    base = start.copy()
    base[j] += shift

    def full(x):
        th = base.copy()
        th[free] = x
        return th

    sol = least_squares(lambda x: np.asarray(resid(full(x), *extra)), start[free], method="trf", x_scale="jac",
                        jac=lambda x: np.asarray(jac(full(x), *extra))[:, free], max_nfev=200,
                        bounds=(start[free] - FREE_RANGE, start[free] + FREE_RANGE))
    return float(sol.cost)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="k_c,k_d")
    ap.add_argument("--blocks", nargs="+", choices=("four", "toes", "am", "all"),
                    default=["four", "toes", "am", "all"])
    ap.add_argument("--data", default=None)
    ap.add_argument("--shifts", default=",".join(f"{d:g}" for d in SHIFTS),
                    help="comma-separated shifts in log units; 0 is added if missing")
    args = ap.parse_args()
    shifts = sorted({0.0, *(float(d) for d in args.shifts.split(","))})
    jax.config.update("jax_enable_x64", True)
    path = args.data or default_cohort_path()
    ds = load_measurements(path)
    truth = read_truth(ds)
    m = get_model("fas8")
    names = list(m.param_names)
    obs = observations_from_dataset(ds, POSTURE, BAND, m.outputs)
    order = [truth["param_names"].index(n) for n in names]
    theta_true = np.asarray(truth["subject_log_params"])[:, truth["postures"].index(POSTURE)][:, order]
    sigma = rms_part(obs.t - true_area_response(ds, m.outputs), axis=(0, 1))
    print(f"SYNTHETIC cohort {path}, posture {POSTURE}; noise at the truth per area "
          + ", ".join(f"{a} {s:.4f}" for a, s in zip(obs.areas, sigma)))
    for blocks in args.blocks:
        toes, with_am = blocks in ("toes", "all"), blocks in ("am", "all")
        mask = np.array([1.0, 1.0, 1.0, 1.0, 1.0 if toes else 0.0])
        f_am = obs.freqs_am if with_am else np.zeros(0)
        resid, jac, fn = _residual_builder("fas8", POSTURE, obs.freqs, f_am, mask, obs.areas.index("toes") if toes
                                           else -1)
        start = (np.hstack([theta_true, np.tile(toe_factor_bounds()[0], (len(theta_true), 1))]) if toes
                 else theta_true)
        am = obs.am if obs.am_per_subject else np.broadcast_to(obs.am, (len(theta_true),) + obs.am.shape)
        w_am = 0.0
        if with_am:
            am_true = np.array([np.asarray(fn(th, mb, np.concatenate([obs.freqs, f_am]))[1])[len(obs.freqs):]
                                for th, mb in zip(theta_true, obs.body_mass)])
            w_am = 1.0 / float(rms_part(am - am_true, axis=None))
        w_area = 1.0 / sigma[mask > 0]
        t0 = time.perf_counter()
        print(f"blocks {blocks}" + (f" (apparent-mass misfit at the truth {1 / w_am:.4f})" if w_am else ""))
        for p in args.params.split(","):
            j = names.index(p)
            cost = {}
            for d in shifts:
                cost[d] = np.array([
                    profile_cost(resid, jac, start[s], j, d, (obs.body_mass[s], obs.t[s],
                                                              am[s] if with_am else np.zeros(0, complex),
                                                              w_area, w_am))
                    for s in range(len(start))])
            for d in shifts:
                dll = -(cost[d] - cost[0.0])
                print(f"  {p} shift {d:+g}: change in log-likelihood {dll.sum():+9.2f} (subjects: "
                      f"{dll.min():+.2f} to {dll.max():+.2f})", flush=True)
        print(f"  ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
