"""How a pooled parameter trades off against every subject's own, read from a run's draws.

For a pooled μ[P] and a random-effect parameter Q this prints:
- the correlation of μ[P] with every other μ, the τ of the random-effect
  parameters and the noise scales (the largest in absolute value);
- the correlation of μ[P] with each subject's θ_s[Q] (smallest and largest);
- the slope of θ_s[Q] on μ[P] within octiles of μ[P] (mean over subjects of the
  within-bin least-squares slope), with the growth e^(Δ median) that two elements
  adding in natural units would give (``bayesfoot.inference.shear``).

Usage: python benchmarks/ridge_slopes.py RUN.nc --pooled k_g --subject k_f
"""

from __future__ import annotations

import argparse
import sys

import arviz as az
import numpy as np


def binned_slopes(x: np.ndarray, y: np.ndarray, n_bins: int = 8) -> list[tuple[float, float]]:
    """(median of x, mean over columns of y of the slope of y on x) per quantile bin of x; y is (N, S)."""
    edges = np.quantile(x, np.linspace(0, 1, n_bins + 1))
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (x >= lo) & (x <= hi)
        out.append((float(np.median(x[m])), float(np.mean([np.polyfit(x[m], y[m, s], 1)[0]
                                                           for s in range(y.shape[1])]))))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--pooled", default="k_g", help="pooled parameter P (default k_g)")
    ap.add_argument("--subject", default="k_f", help="random-effect parameter Q (default k_f)")
    args = ap.parse_args()
    post = az.from_netcdf(args.run).posterior
    if "posture" in post["mu"].dims:
        raise SystemExit(f"{args.run}: a joint run; this benchmark takes single-posture runs")
    names = [str(p) for p in post["parameter"].values]
    for name in (args.pooled, args.subject):
        if name not in names:
            raise SystemExit(f"{args.run}: no parameter {name!r}; the model's are {', '.join(names)}")
    p, q = names.index(args.pooled), names.index(args.subject)
    n = post.sizes["chain"] * post.sizes["draw"]
    mu = post["mu"].values.reshape(n, -1)
    tau = post["tau"].values.reshape(n, -1)
    theta = post["theta"].values.reshape(n, post.sizes["subject"], -1)
    if tau[:, p].max() > 0 or tau[:, q].max() == 0:
        raise SystemExit(f"{args.run}: needs {args.pooled} pooled and {args.subject} with a random effect")
    x = mu[:, p]
    others = {f"mu[{names[j]}]": mu[:, j] for j in range(len(names)) if j != p}
    others |= {f"tau[{names[j]}]": tau[:, j] for j in range(len(names)) if tau[:, j].max() > 0}
    for site in ("sigma_t", "sigma_am"):
        if site in post:
            v = post[site].values.reshape(n, -1)
            others |= {f"{site}[{i}]": v[:, i] for i in range(v.shape[1])}
    corr = {k: float(np.corrcoef(x, v)[0, 1]) for k, v in others.items()}
    worst = max(corr, key=lambda k: abs(corr[k]))
    print(f"run {args.run}: mu[{args.pooled}] (pooled) against subjects' {args.subject}")
    print(f"largest |corr| with another population quantity: {worst} {corr[worst]:+.2f}")
    per_subject = [float(np.corrcoef(x, theta[:, s, q])[0, 1]) for s in range(theta.shape[1])]
    print(f"corr with each subject's theta[{args.subject}]: from {min(per_subject):+.2f} to {max(per_subject):+.2f} "
          f"(median {np.median(per_subject):+.2f})")
    rows = binned_slopes(x, theta[:, :, q])
    print(f"{'bin median of mu':>17s} {'slope':>9s}")
    for med, slope in rows:
        print(f"{med:17.2f} {slope:+9.4f}")
    (m0, s0), (m1, s1) = rows[1], rows[-1]  # the first octile is wide (the prior's tail); start at the second
    print(f"slope growth from the second to the last bin: {s1 / s0:.1f}x, against e^(median change) = "
          f"{np.exp(m1 - m0):.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
