"""How correlated are a SYNTHETIC cohort's measurement errors from one frequency to the next?

The truth is known, so the error is the data minus the truth's noise-free area response (toe resonances
included: ``bayesfoot.data.synthetic.true_transmissibility``), area-averaged and cut to the band as the
likelihood sees it. Printed per area: its r.m.s. per real or imaginary part; the lag-k autocorrelation over
frequency (mean over subjects of each part's series, each centred: the estimator of the run's summary); the
variance factor 1 + 2 Σ_k ρ_k over the lags printed (how many times the data's information a white-noise
likelihood counts; each lag's estimate is biased by about −1/n for n frequencies, so this sum by about
−10/n: −0.1 at stride 1, −0.2 at stride 2); and the correlation of the real with the imaginary part.
``--stride N`` keeps every N-th frequency, as ``bayesfoot sample --frequency-stride N`` does.

A second table asks whether the subjects share an error. At each frequency it averages the log gain error
log|data/truth| and the phase error arg(data/truth) over the subjects, and divides by the standard error of that
mean. Printed per area: the mean error at the band's first frequencies, and χ²/dof, the mean of those squared
z over the band and from 15 Hz on. Errors independent between subjects give about 1.1 (z is then a t with
20 degrees of freedom for 21 subjects, whose square has mean 20/18). An error every subject shares does not
average out over subjects, so a pooled parameter, fitted to all of them at once, is biased by it most.

``--estimator`` compares the data with what the H1 estimator measures of the truth (the truth's marker responses
at the stencil's nodes, area-averaged, through ``observations.frf_stencil``, as ``bayesfoot sample`` does by
default) instead of the truth itself: what is left is the measurement noise alone.

Usage: python benchmarks/noise_correlation.py [--data COHORT.nc] [--posture backward] [--stride 1] [--estimator]
"""

from __future__ import annotations

import argparse
import sys

import jax
import numpy as np
import xarray as xr
from profile_shift import rms_part, true_area_response

import bayesfoot._jax  # noqa: F401  (float64 in JAX)
from bayesfoot.data import area_average, default_cohort_path, load_measurements, transmissibility, true_transmissibility
from bayesfoot.inference import RunConfig
from bayesfoot.inference.hierarchical import estimator_nodes, through_estimator
from bayesfoot.inference.observations import observations_from_dataset
from bayesfoot.inference.summary import lag_correlation
from bayesfoot.models import get_model

LAGS = (1, 2, 3, 4, 5)
FIRST = 4  # the band's first frequencies printed in the shared-error table


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=None)
    ap.add_argument("--posture", default="backward")
    ap.add_argument("--band", nargs=2, type=float, default=(10.0, 100.0))
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--estimator", action="store_true",
                    help="compare with what the H1 estimator measures of the truth, not the truth itself")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    path = args.data or default_cohort_path()
    ds = load_measurements(path)
    outputs = get_model("fas8").outputs
    band = tuple(args.band)
    obs = observations_from_dataset(ds, args.posture, band, outputs, stride=args.stride)
    truth = (estimated_area_response(ds, obs, args.posture) if args.estimator
             else true_area_response(ds, outputs, args.posture, band, args.stride))
    err = obs.t - truth  # (S, F, A)
    print(f"SYNTHETIC cohort {path}: posture {args.posture}, band {band[0]:g}-{band[1]:g} Hz, stride {args.stride} "
          f"({len(obs.freqs)} frequencies, {obs.freqs[1] - obs.freqs[0]:g} Hz apart); frf_welch: "
          f"{ds.attrs.get('frf_welch', 'not recorded')}; compared with "
          + ("what the H1 estimator measures of the truth" if args.estimator else "the truth's FRF"))
    print(f"{'area':9s} {'r.m.s.':>7s} " + " ".join(f"{'lag ' + str(k):>6s}" for k in LAGS)
          + f" {'1+2Σρ':>6s} {'re-im':>6s}")
    for a, name in enumerate(obs.areas):
        x = np.concatenate([err[:, :, a].real, err[:, :, a].imag])
        rho = [lag_correlation(x, k) for k in LAGS]
        re_im = float(np.mean(err[:, :, a].real * err[:, :, a].imag) / np.mean(np.abs(err[:, :, a]) ** 2 / 2))
        print(f"{name:9s} {rms_part(err[:, :, a], axis=None):7.4f} " + " ".join(f"{r:+6.2f}" for r in rho)
              + f" {1 + 2 * sum(rho):6.2f} {re_im:+6.2f}")
    shared_error_table(obs.t / truth, obs.freqs, obs.areas)
    return 0


def estimated_area_response(ds, obs, posture: str) -> np.ndarray:
    """(S, F, A) what the H1 estimator measures of the truth's area responses at ``obs.freqs`` (the stencil of the
    run's likelihood on the truth's marker responses, each area the complex mean of its markers)."""
    nodes, weights = estimator_nodes(obs, RunConfig(frf_correction=True))
    if weights is None:
        raise SystemExit(f"{ds.attrs.get('title', 'data')}: no H1 kernel moments for --estimator")
    t = true_transmissibility(ds, freqs=nodes)
    clean = xr.Dataset({"transmissibility_re": t.real, "transmissibility_im": t.imag,
                        "coherence": xr.ones_like(t.real)})
    areas = area_average(clean).sel(posture=posture, location=list(obs.areas))
    t_areas = transmissibility(areas).transpose("subject", "frequency", "location").values  # (S, E, A)
    return np.asarray(through_estimator(weights, t_areas))


def shared_error_table(ratio: np.ndarray, freqs: np.ndarray, areas) -> None:
    """Subjects' mean gain and phase error per frequency (data/truth, (S, F, A)), and its χ²/dof."""
    late = freqs >= 15.0
    print("error shared by the subjects: mean over subjects of the log gain and phase error at "
          + ", ".join(f"{f:g}" for f in freqs[:FIRST]) + " Hz; chi2/dof of its z over the band (from 15 Hz)")
    for a, name in enumerate(areas):
        cells = []
        for part, x in (("gain", np.log(np.abs(ratio[:, :, a]))), ("phase", np.angle(ratio[:, :, a]))):
            m = x.mean(axis=0)
            z = m / (x.std(axis=0, ddof=1) / np.sqrt(x.shape[0]))
            cells.append(f"{part} " + " ".join(f"{v:+.4f}" for v in m[:FIRST])
                         + f"  chi2/dof {np.mean(z**2):4.2f} ({np.mean(z[late] ** 2):4.2f})")
        print(f"{name:9s} " + " | ".join(cells))


if __name__ == "__main__":
    sys.exit(main())
