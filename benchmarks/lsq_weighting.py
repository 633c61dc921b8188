"""The least-squares start, weighted alike (the thesis) and by each block's noise, side by side on the same data.

For each weighting: wall time of ``fit_lsq`` (the averaged fit and the 21 subject fits, with the toes' factor as
the sampler's start has it), the median subject Laplace sd per parameter (what the random-effect layout reads),
the r.m.s. error of the subjects' fitted log-parameters against the SYNTHETIC truth, the subjects' mean thesis
error ε per area and of the apparent mass, and how many subject fits end on each bound. The two are timed one
after the other in one process, after one untimed fit that compiles the residuals.

Usage: python benchmarks/lsq_weighting.py [--data COHORT.nc] [--posture backward]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import bayesfoot._jax  # noqa: F401  (float64 in JAX)
from bayesfoot.data import default_cohort_path, load_measurements, read_truth
from bayesfoot.inference.lsq import fit_lsq
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.inference.run import LSQ_NOISE_PASSES
from bayesfoot.models import get_model


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=None)
    ap.add_argument("--posture", default="backward")
    args = ap.parse_args()
    path = args.data or default_cohort_path()
    ds, truth = load_measurements(path), read_truth(path)
    m = get_model("fas8")
    names = list(m.param_names)
    obs = observations_from_dataset(ds, args.posture, (10.0, 100.0), m.outputs)
    order = [truth["param_names"].index(n) for n in names]
    true_theta = np.asarray(truth["subject_log_params"])[:, truth["postures"].index(args.posture)][:, order]
    print(f"SYNTHETIC cohort {path}, posture {args.posture}, {len(obs.subjects)} subjects, n = 10, toes' factor on")
    fit_lsq(obs._replace(t=obs.t[:1], am=obs.am[:1], body_mass=obs.body_mass[:1], subjects=obs.subjects[:1]),
            "fas8", args.posture, bound_factor=10.0, toe_factor=True, noise_passes=1)  # compile, untimed
    rows = {}
    for label, passes in (("equal", 0), ("noise", LSQ_NOISE_PASSES)):
        t0 = time.perf_counter()
        res = fit_lsq(obs, "fas8", args.posture, bound_factor=10.0, toe_factor=True, noise_passes=passes)
        rows[label] = (time.perf_counter() - t0, res)
    print(f"{'':22s}" + "".join(f"{n:>9s}" for n in names))
    for label, (_, res) in rows.items():
        theta = np.array([f.theta for f in res.subjects])
        sd = np.median([f.laplace_sd for f in res.subjects], axis=0)
        rms = np.sqrt(np.mean((theta - true_theta) ** 2, axis=0))
        bound = [sum(n in f.at_bound for f in res.subjects) for n in names]
        print(f"{label + ' median sd':22s}" + "".join(f"{v:9.3g}" for v in sd))
        print(f"{label + ' rms vs truth':22s}" + "".join(f"{v:9.3f}" for v in rms))
        print(f"{label + ' fits on a bound':22s}" + "".join(f"{v:9d}" for v in bound))
    for label, (seconds, res) in rows.items():
        eps = np.mean([f.epsilon for f in res.subjects], axis=0)
        eps_am = np.mean([f.epsilon_am for f in res.subjects])
        print(f"{label}: {seconds:.1f} s; mean subject epsilon "
              + ", ".join(f"{a} {e:.4f}" for a, e in zip(m.outputs, eps)) + f", apparent mass {eps_am:.4f}; "
              f"average fit on a bound: {', '.join(res.average.at_bound) or 'none'}")
    print(f"time ratio equal / noise: {rows['equal'][0] / rows['noise'][0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
