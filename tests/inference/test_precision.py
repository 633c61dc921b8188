"""``--precision float32``: NUTS in a float32 process of its own, derived quantities back in float64.

The run here is tiny (plumbing, not convergence); the accuracy of float32 sampling at full size is measured
in benchmarks (BENCHMARKS.md §5).
"""

import numpy as np
import pytest
from numpyro import handlers
from numpyro.infer.util import log_density

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig, diagnose
from bayesfoot.inference.hierarchical import make_numpyro_model
from bayesfoot.inference.precision import host_arrays, with_float64_derived
from bayesfoot.inference.run import prepare_sampler, read_run
from bayesfoot.inference.sampling import LOGLIK_ERROR, LOGLIK_ERROR_MAX
from bayesfoot.models import get_model

TINY = dict(chains=2, warmup=15, draws=10, predictive_draws=4, max_tree_depth=5)


def representable_in_float32(x: np.ndarray) -> bool:
    return bool(np.all(np.asarray(x, dtype=np.float32).astype(np.float64) == x))


@pytest.fixture(scope="module")
def float32_run(cli_run_file):
    """The shared command-line run (tests/shared_runs.py): --precision float32, 2 chains x 10 draws."""
    return read_run(cli_run_file)


def test_float32_run_samples_in_float32_and_derives_in_float64(float32_run):
    """The sampled sites are float32 values (the child ran with x64 off); θ, recomputed here from them in
    float64, is not (its varying entries are μ + τ·z products, rounded in float64)."""
    post = float32_run.posterior
    assert post["mu"].dtype == np.float64
    assert representable_in_float32(post["mu"].values) and representable_in_float32(post["sigma_t"].values)
    varying = float32_run.constant_data["random_effect"].values.astype(bool)
    assert not representable_in_float32(post["theta"].values[..., varying])
    assert np.all(np.isfinite(float32_run.log_likelihood["log_lik"].values))
    assert float32_run.sample_stats["step_size"].shape == (2, 10)
    assert float32_run.posterior.attrs["run_config"].count('"precision": "float32"') == 1


@pytest.fixture(scope="module")
def default_setup(small_dataset):
    """The single-posture setup of the tiny cohort with two parameters pooled (least-squares start, shear along
    them), float64."""
    ds, _ = small_dataset
    cfg = RunConfig(posture="backward", pooled=("k_c", "c_f"), **TINY)
    return prepare_sampler(ds, cfg, source="test", log=lambda s: None), cfg


def sites_at(model_fn, values: dict) -> dict:
    """Every site's value (sampled and deterministic) of the model at ``values``, as one (1, 1) "draw"."""
    tr = handlers.trace(handlers.substitute(handlers.seed(model_fn, 0), data=values)).get_trace()
    return {k: np.asarray(v["value"])[None, None] for k, v in tr.items()
            if v["type"] == "deterministic" or (v["type"] == "sample" and not v.get("is_observed", False))}


def test_the_float32_process_rebuilds_the_same_model(default_setup):
    """What the child process receives (host arrays of the prior and the sheared inputs) makes the parent's model:
    the same log density at the start, in float64."""
    setup, cfg = default_setup
    assert setup.inputs.shear is not None  # pooled parameters shear: the rebuilt model must carry the slopes
    prior, inputs = host_arrays((setup.prior, setup.inputs))
    rebuilt = make_numpyro_model(get_model(cfg.model).response_function(cfg.posture), prior, inputs, cfg)
    here, there = (log_density(fn, (), {}, setup.init)[0] for fn in (setup.model_fn, rebuilt))
    assert float(here) == pytest.approx(float(there), rel=1e-12)


def test_derived_sites_are_recomputed_from_the_sampled_ones(default_setup):
    """``with_float64_derived`` replaces every deterministic value by the float64 model's at the same draw."""
    setup, _ = default_setup
    exact = sites_at(setup.model_fn, setup.init)
    spoiled = {k: v.astype(np.float32) for k, v in exact.items()}
    spoiled["theta"] = np.zeros_like(spoiled["theta"])
    spoiled["log_lik_subject"] = np.zeros_like(spoiled["log_lik_subject"])
    out = with_float64_derived(setup.model_fn, spoiled)
    assert set(out) == set(exact)
    for k in ("theta", "tau", "log_lik_subject"):
        assert out[k].dtype == np.float64
        # the sampled sites went through float32 on the way: agreement to float32 rounding of the inputs
        np.testing.assert_allclose(out[k], exact[k], rtol=1e-4, atol=1e-4 * np.abs(exact[k]).max(), err_msg=k)


def test_float32_log_likelihood_is_checked_against_float64(float32_run):
    """Per draw the sampler's float32 log-likelihood is compared with the float64 one; a large gap fails the run."""
    err = float32_run.sample_stats[LOGLIK_ERROR]
    assert err.shape == (2, 10) and np.all(np.isfinite(err.values))
    assert float(err.max()) < LOGLIK_ERROR_MAX  # on this small, well-fitted cohort float32 is close
    cfg = RunConfig.from_json(float32_run.posterior.attrs["run_config"])
    assert cfg.precision == "float32"
    assert not any("float32" in f for f in diagnose(float32_run, cfg).failures)
    spoiled = float32_run.copy()
    spoiled.sample_stats[LOGLIK_ERROR][0, 3] = 50.0
    failures = diagnose(spoiled, cfg).failures
    assert any("float32 log-likelihood off the float64 one by up to 50 nats at 1 draws" in f for f in failures)


def test_host_arrays_leaves_no_jax_array():
    import jax
    import jax.numpy as jnp

    tree = {"a": jnp.ones(3), "b": (np.zeros(2), None, 4)}
    out = host_arrays(tree)
    assert not any(isinstance(x, jax.Array) for x in jax.tree_util.tree_leaves(out))
    assert out["b"][1] is None and out["b"][2] == 4


def test_precision_is_checked():
    with pytest.raises(BayesfootError, match="precision must be one of"):
        RunConfig(precision="float16")
    with pytest.raises(BayesfootError, match="one posture"):
        RunConfig(posture="all", precision="float32")
    # a run file written before the option existed was sampled in float64
    assert RunConfig.from_json('{"posture": "backward"}').precision == "float64"


def test_cli_precision_option():
    import argparse

    from bayesfoot.cli.sample_cmd import add_model_args, add_sampler_args, run_config_from_args

    p = argparse.ArgumentParser()
    add_model_args(p)
    add_sampler_args(p)
    assert run_config_from_args(p.parse_args([]), "backward", (10.0, 100.0)).precision == "float64"
    assert run_config_from_args(p.parse_args([]), "all", (10.0, 100.0)).precision == "float64"
    cfg = run_config_from_args(p.parse_args(["--precision", "float32"]), "backward", (10.0, 100.0))
    assert cfg.precision == "float32" and not cfg.dense_mass  # float32 keeps the diagonal mass
