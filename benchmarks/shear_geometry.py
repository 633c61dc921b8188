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
(Centred random effects only: there θ̃_s = θ_s. With ``--toe-resonance-per-subject`` each subject's
toe log f_r and log ζ are counted among its coordinates, in its dense block, as the sampler's layout has them.)

With ``--curvature N`` it also takes the Hessian of the sampler's potential, in the
sheared coordinates, at N of the run's draws, and whitens it by the draws' covariance
in three ways: its diagonal (the default diagonal mass), dense blocks per subject with
the population sites diagonal (``--dense-mass subjects``), and the full covariance.
For a Gaussian posterior every whitened eigenvalue would be 1. The largest one limits
the leapfrog step (about 2/√λ_max), and the draws' spread in the whitened coordinates
is 1, so the ratio of the two ends of the spectrum is what the trajectories must span.
It prints, per whitening, the median and the largest of λ_max over the draws, the median
λ_min, and the sites that carry the largest eigenvector most often.

Usage: python benchmarks/shear_geometry.py RUN.nc [--curvature N]
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
from recovery_replicates import run_data_path

import bayesfoot._jax  # noqa: F401  (float64 in JAX)
from bayesfoot.data import load_measurements
from bayesfoot.inference import RunConfig
from bayesfoot.inference.hierarchical import shear_shift, subject_site, toe_subject_site
from bayesfoot.inference.run import prepare_sampler
from bayesfoot.inference.shear import shear_slopes

LOG_SCALE = ("tau", "sigma_t", "sigma_am", "toe_fr_hz", "toe_zeta", "toe_fr_sd", "toe_zeta_sd")
#: With ``--toe-resonance-per-subject``: each subject's (log f_r, log ζ), the sampler's site ``toe_log_subject_S``.
TOE_SUBJECT = ("toe_fr_subject_hz", "toe_zeta_subject")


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
    if TOE_SUBJECT[0] in post:  # (N, S, 2) -> subject-major columns, as column_sites lists them
        cols.append(np.log(np.stack([post[k].values.reshape(n, -1) for k in TOE_SUBJECT], axis=-1)).reshape(n, -1))
    return np.concatenate(cols, axis=1), mu[:, pooled], u


def geometry(x: np.ndarray, phi: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """(largest |corr(pooled μ, subject coordinate)|, condition number of the correlation matrix)."""
    keep = x.std(axis=0) > 0
    corr = np.corrcoef(x[:, keep].T)
    ev = np.linalg.eigvalsh(corr)
    flat = u.reshape(len(u), -1)
    cross = np.corrcoef(np.concatenate([phi, flat], axis=1).T)[: phi.shape[1], phi.shape[1]:]
    return float(np.nanmax(np.abs(cross))), float(ev[-1] / ev[0])


def column_sites(post, n_sub: int, varying: np.ndarray) -> list[tuple[str, list[str]]]:
    """The sampler site behind each run of columns of :func:`sampled_coordinates`, in its order, with a label
    per column (the scales' columns are their unconstrained logs, as the sampler's)."""
    names = [str(p) for p in post["parameter"].values]
    out = [("mu", [f"mu[{n}]" for n in names])]
    out += [(subject_site(s), [f"u[{s}][{names[v]}]" for v in varying]) for s in range(n_sub)]
    for name in LOG_SCALE + ("am_delta",):
        if name not in post:
            continue
        if name == "tau":
            out.append(("tau_re", [f"tau[{names[v]}]" for v in varying]))
        else:
            out.append((name, [f"{name}[{i}]" for i in range(int(np.prod(post[name].shape[2:])))]))
    if TOE_SUBJECT[0] in post:  # labelled as the subject's coordinates, so that its dense block holds them
        out += [(toe_subject_site(s), [f"u[{s}][toe log f_r]", f"u[{s}][toe log zeta]"]) for s in range(n_sub)]
    return out


def _carrier(label: str) -> str:
    """``u[3][k_f]`` -> ``subject's k_f`` (any subject); population labels as they are."""
    return "subject's " + label.split("][")[1].rstrip("]") if label.startswith("u[") else label


def whitenings(cov: np.ndarray, labels: list[str]) -> dict[str, np.ndarray]:
    """Square roots of the three mass matrices built from the draws' covariance (the docstring's list)."""
    diag = np.diag(np.diag(cov))
    blocks = diag.copy()
    for subject in {lab.split("]")[0] for lab in labels if lab.startswith("u[")}:
        ix = [i for i, lab in enumerate(labels) if lab.startswith(subject + "]")]
        blocks[np.ix_(ix, ix)] = cov[np.ix_(ix, ix)]

    def sqrtm(c):
        w, v = np.linalg.eigh(c)
        return v @ np.diag(np.sqrt(np.clip(w, 0.0, None))) @ v.T

    return {"diagonal": np.sqrt(diag), "subject blocks, population diagonal": sqrtm(blocks), "full": sqrtm(cov)}


def curvature_report(post, setup, cfg: RunConfig, shear, varying: np.ndarray, pooled: np.ndarray,
                     n_points: int) -> None:
    """The whitened Hessian's spectrum at ``n_points`` draws, in the shear's coordinates (module docstring)."""
    from collections import Counter

    from bayesfoot.inference.hierarchical import make_numpyro_model, model_inputs
    from bayesfoot.inference.potential import flat_potential
    from bayesfoot.inference.shear import sheared_inputs
    from bayesfoot.models import get_model

    n_sub, n_var = post.sizes["subject"], len(varying)
    inputs = sheared_inputs(model_inputs(setup.obs, cfg, np.ones(n_var), varying), shear)
    model = make_numpyro_model(get_model(cfg.model).response_function(cfg.posture), setup.prior, inputs, cfg)
    x, _, _ = sampled_coordinates(post, varying, shear.slopes, shear.reference, pooled)
    potential, x0, index = flat_potential(model, setup.init)
    sites = column_sites(post, n_sub, varying)
    unmapped = set(index) - {site for site, _ in sites}
    missing = sorted({re.sub(r"_\d+$", "_S", k) for k in unmapped})  # one name for the 21 subject sites
    if missing:
        raise SystemExit(f"--curvature: the run's model has sites this benchmark does not map: {', '.join(missing)}")
    flat = np.concatenate([index[site].ravel() for site, _ in sites])  # each column's place in the flat vector
    hessian = jax.jit(jax.hessian(lambda v: potential(jnp.asarray(x0).at[flat].set(v))))
    labels = [label for _, column_labels in sites for label in column_labels]
    roots = whitenings(np.cov(x, rowvar=False), labels)
    points = np.random.default_rng(0).choice(len(x), n_points, replace=False)
    spectra = {k: [] for k in roots}
    carriers = {k: Counter() for k in roots}
    for i in points:
        h = np.asarray(hessian(jnp.asarray(x[i])))
        for k, r in roots.items():
            w, v = np.linalg.eigh(r @ h @ r)
            spectra[k].append((w[0], w[-1]))
            direction = r @ v[:, -1]
            carriers[k].update(_carrier(labels[j]) for j in np.argsort(-np.abs(direction))[:2])
    print(f"\nwhitened Hessian of the potential at {n_points} draws (sheared coordinates; Gaussian: all 1)")
    print(f"{'mass matrix':40s} {'median max':>10s} {'largest max':>11s} {'median min':>10s}  largest eigenvector")
    for k, sp in spectra.items():
        lo, hi = np.array(sp).T
        top = ", ".join(name for name, _ in carriers[k].most_common(3))
        print(f"{k:40s} {np.median(hi):10.1f} {hi.max():11.1f} {np.median(lo):10.3f}  {top}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--curvature", type=int, default=0, metavar="N",
                    help="also the whitened Hessian's spectrum at N draws (module docstring)")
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
    if args.curvature:
        curvature_report(post, setup, cfg, at_mode, varying, pooled, args.curvature)
    return 0


if __name__ == "__main__":
    sys.exit(main())
