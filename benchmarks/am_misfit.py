"""How far the synthetic cohort's apparent mass is from the apparent mass of its own fas8 truth.

The cohort's transmissibilities come from fas8 with the stored subject parameters;
its apparent mass comes from Matsumoto–Griffin model 2a with parameters of its own
(DATA.md). This prints, per frequency, the median over subjects of
|m_fas8(truth) − m_data| / |m_data|: the misfit that remains when the foot model
has exactly the true parameters, which no parameter value can remove.

Usage: python benchmarks/am_misfit.py [--posture backward] [--data COHORT.nc]
"""

from __future__ import annotations

import argparse
import sys

import jax
import numpy as np

import bayesfoot._jax  # noqa: F401  (float64 in JAX)
from bayesfoot.data import apparent_mass, default_cohort_path, load_measurements, read_truth
from bayesfoot.models import get_model


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--posture", default="backward")
    ap.add_argument("--data", default=None)
    args = ap.parse_args()
    ds = load_measurements(args.data or default_cohort_path())
    truth = read_truth(ds)
    m = get_model(truth["model"])
    theta = np.asarray(truth["subject_log_params"])[:, truth["postures"].index(args.posture), :]
    mass = np.asarray(truth["body_mass_kg"])
    f_am = ds["frequency_am"].values
    _, am_truth = jax.vmap(m.response_function(args.posture), in_axes=(0, 0, None))(theta, mass, f_am)
    am_data = apparent_mass(ds).sel(posture=args.posture).transpose("subject", "frequency_am").values
    rel = np.abs(np.asarray(am_truth) - am_data) / np.abs(am_data)
    print(f"SYNTHETIC cohort, {args.posture}: apparent mass of the fas8 truth vs the data (median over "
          f"{len(mass)} subjects)")
    print(f"{'f [Hz]':>7s} {'|data|':>7s} {'|fas8 truth|':>12s} {'rel. misfit':>11s}")
    for f in (1, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20):
        k = int(np.argmin(np.abs(f_am - f)))
        print(f"{f_am[k]:7.2f} {np.median(np.abs(am_data[:, k])):7.3f} {np.median(np.abs(am_truth[:, k])):12.3f} "
              f"{np.median(rel[:, k]):11.3f}")
    print(f"over 0.5-20 Hz: median {np.median(rel):.3f}, 90th percentile {np.quantile(rel, 0.9):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
