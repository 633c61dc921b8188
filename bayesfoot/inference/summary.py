"""Console summary of a run: population medians with 90 % intervals next to the thesis values."""

from __future__ import annotations

import arviz as az
import numpy as np

from bayesfoot.inference.sampling import Diagnostics
from bayesfoot.models import get_model


def population_table(idata: az.InferenceData) -> list[dict]:
    """Per parameter: posterior median and 90 % interval of exp(μ), thesis value, τ, contraction."""
    post = idata.posterior
    model = get_model(post.attrs["model"])
    prior_loc = idata.constant_data["prior_mu_loc"].values
    prior_sd = idata.constant_data["prior_mu_scale"].values
    mu = post["mu"].stack(sample=("chain", "draw")).values  # (P, n)
    tau = post["tau"].stack(sample=("chain", "draw")).values
    rows = []
    for j, p in enumerate(model.parameters):
        q5, q50, q95 = np.exp(np.quantile(mu[j], [0.05, 0.5, 0.95]))
        rows.append({
            "parameter": p.name, "alias": p.alias, "units": p.units,
            "median": q50, "q05": q5, "q95": q95, "thesis": float(np.exp(prior_loc[j])),
            "tau_median": float(np.median(tau[j])),
            "contraction": float(1 - np.var(mu[j]) / prior_sd[j] ** 2),
        })
    return rows


def format_summary(idata: az.InferenceData, diag: Diagnostics) -> str:
    post = idata.posterior
    lines = []
    if int(post.attrs.get("synthetic", 0)):
        lines.append("*** SYNTHETIC DATA: results describe the bundled synthetic cohort, not real subjects ***")
    lines.append(f"model {post.attrs['model']}, posture {post.attrs['posture']}, band {post.attrs['band_hz']} Hz")
    lines.append(f"{'param':6s} {'median':>11s} {'90% interval':>25s} {'thesis V0':>11s} {'units':10s} "
                 f"{'tau':>6s} {'contr.':>6s}")
    for r in population_table(idata):
        tau = f"{r['tau_median']:6.3f}" if r["tau_median"] > 0 else "pooled"
        lines.append(f"{r['parameter']:6s} {r['median']:11.4g} [{r['q05']:11.4g}, {r['q95']:11.4g}] "
                     f"{r['thesis']:11.4g} {r['units']:10s} {tau:>6s} {r['contraction']:6.2f}")
    sig = post["sigma_t"].median(("chain", "draw")).values
    areas = [str(a) for a in post["area"].values]
    lines.append("noise scale (median) per area: " + ", ".join(f"{a} {s:.4f}" for a, s in zip(areas, sig)))
    if "sigma_am" in post:
        lines.append(f"noise scale apparent mass: {float(post['sigma_am'].median()):.4f}")
    lines.append(
        f"diagnostics: max R-hat {diag.max_rhat:.3f}, min bulk ESS {diag.min_ess_bulk:.0f} ({diag.worst}), "
        f"min tail ESS {diag.min_ess_tail:.0f}, divergences {diag.divergences}, "
        f"tree-depth saturation {100 * diag.tree_depth_saturation:.1f}%, min E-BFMI {diag.min_ebfmi:.2f}"
    )
    if diag.ok:
        lines.append("convergence checks passed (R-hat <= 1.01, bulk ESS >= 400, no divergences)")
    else:
        lines.append("!!! CONVERGENCE CHECKS FAILED: " + "; ".join(diag.failures))
        lines.append("!!! do not use these results before rerunning with more --warmup/--draws or checking the model")
    return "\n".join(lines)
