"""How well NUTS's warm-up adapted the mass matrix: the adapted blocks against the draws' own covariance.

Runs the sampler of ``bayesfoot sample`` (in this process, float64) with the given
``sample`` options, then for every block of the adapted inverse mass matrix M (a dense
block per subject with ``--dense-mass subjects``, a diagonal one for the rest) and
every chain, takes the draws' covariance C of the same unconstrained coordinates and
the eigenvalues of M⁻¹C. Were the adaptation perfect they would all be 1. The
smallest one is the narrowest direction in the sampler's own units: the leapfrog step
shrinks with its square root. The largest is the widest, which a trajectory must cross.
Per block kind (the subjects' dense blocks pooled), it prints the median and the
extreme of the smallest and largest eigenvalue over blocks and chains, with the
blocks' sizes and the final step sizes.

``--no-regularize`` (the same as ``sample``'s ``--no-mass-regularization``) turns off
NumPyro's Stan-style regularisation of the adapted covariance, (n/(n+5))·C + 10⁻³·(5/(n+5))·I,
which for a window of n = 200 draws puts a floor of about 2.4·10⁻⁵ under every variance (an sd of 0.005): parameters
whose posterior sd is far below it get a mass far too light for them, and the step
shrinks to fit them. It also prints R-hat and bulk ESS of μ and τ (numpyro.diagnostics).

Usage: python benchmarks/mass_adaptation.py [--no-regularize] [SAMPLE OPTIONS ...]
e.g.   python benchmarks/mass_adaptation.py --posture backward --toe-resonance-per-subject --dense-mass subjects
"""

from __future__ import annotations

import sys

import numpy as np
import scipy.linalg

from bayesfoot.inference.hierarchical import SUBJECT_SITE_PREFIX
from bayesfoot.inference.sampling import configure_host_devices, model_trace


def generalised_spectrum(inverse_mass: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Eigenvalues of M⁻¹C for one block: ``inverse_mass`` (d, d) or its diagonal (d,), ``cov`` (d, d)."""
    m = np.diag(inverse_mass) if inverse_mass.ndim == 1 else inverse_mass
    return scipy.linalg.eigh(cov, m, eigvals_only=True)


def site_supports(model_fn) -> dict:
    """Each sample site's support, from one trace of the model (``sampling.model_trace``)."""
    return {name: site["fn"].support for name, site in model_trace(model_fn).items() if site["type"] == "sample"}


def unconstrained_draws(supports: dict, samples: dict, names: tuple[str, ...]) -> np.ndarray:
    """(chains, draws, d): the block's sites mapped to the sampler's unconstrained space, raveled in order."""
    from numpyro.distributions.transforms import biject_to

    cols = []
    for name in names:
        v = np.asarray(biject_to(supports[name]).inv(samples[name]))
        cols.append(v.reshape(v.shape[0], v.shape[1], -1))
    return np.concatenate(cols, axis=-1)


def main(argv: list[str]) -> int:
    from bayesfoot.cli import build_parser

    argv = ["--no-mass-regularization" if a == "--no-regularize" else a for a in argv]
    args = build_parser().parse_args(["sample", *argv])
    configure_host_devices(args.chains)  # before JAX's backend starts
    import jax

    jax.config.update("jax_enable_x64", True)
    from bayesfoot.cli.sample_cmd import run_config_from_args
    from bayesfoot.data import load_default_cohort, load_measurements
    from bayesfoot.inference.run import prepare_sampler
    from bayesfoot.inference.sampling import run_nuts

    cfg = run_config_from_args(args, args.posture, args.band)
    ds = load_measurements(args.data) if args.data else load_default_cohort()
    setup = prepare_sampler(ds, cfg, log=print)
    mcmc = run_nuts(setup.model_fn, cfg, init_values=setup.init, inverse_mass=setup.inverse_mass, progress=False)
    samples = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    state = mcmc.last_state.adapt_state
    steps = np.asarray(mcmc.get_extra_fields(group_by_chain=True)["num_steps"])
    print(f"regularised mass matrix: {cfg.regularize_mass}; "
          f"final step sizes {np.round(np.asarray(state.step_size), 4)}, "
          f"mean steps per draw {steps.mean():.1f}, at the maximum depth "
          f"{np.mean(steps >= 2**cfg.max_tree_depth - 1):.1%}")
    from numpyro.diagnostics import summary

    for site in ("mu", "tau_re"):
        stats = summary(samples[site], group_by_chain=True)["Param:0"]
        moving = np.asarray(stats["std"]).ravel() > 0
        print(f"{site}: max R-hat {np.nanmax(np.asarray(stats['r_hat']).ravel()[moving]):.3f}, "
              f"min bulk ESS {np.nanmin(np.asarray(stats['n_eff']).ravel()[moving]):.0f}")
    sds = np.concatenate([np.std(v, axis=(0, 1)).ravel() for k, v in samples.items()
                          if k.startswith(SUBJECT_SITE_PREFIX)])
    print(f"subject sites' coordinates: posterior sd median {np.median(sds):.4f}, smallest {sds.min():.5f}")
    kinds: dict[str, list[tuple[float, float, int]]] = {}
    supports = site_supports(setup.model_fn)
    for names, inv_mass in state.inverse_mass_matrix.items():
        x = unconstrained_draws(supports, samples, names)
        kind = "subject block" if names[0].startswith(SUBJECT_SITE_PREFIX) else \
            "population (" + ", ".join(names[:3]) + (", ..." if len(names) > 3 else "") + ")"
        for c in range(x.shape[0]):
            w = generalised_spectrum(np.asarray(inv_mass[c]), np.atleast_2d(np.cov(x[c], rowvar=False)))
            kinds.setdefault(kind, []).append((w[0], w[-1], x.shape[-1]))
    print(f"{'block':50s} {'n':>4s} {'dim':>4s} {'min eig: median':>15s} {'lowest':>9s} "
          f"{'max eig: median':>15s} {'highest':>8s}")
    for kind, rows in kinds.items():
        lo, hi, dim = np.array(rows).T
        print(f"{kind[:50]:50s} {len(rows) // args.chains:4d} {int(dim[0]):4d} {np.median(lo):15.2e} {lo.min():9.2e} "
              f"{np.median(hi):15.3f} {hi.max():8.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
