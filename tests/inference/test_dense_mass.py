"""``--dense-mass``: dense blocks per subject and over the population sites, started from the LSQ information."""

import numpy as np
import pytest
from shared_runs import sample_config

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig
from bayesfoot.inference.config import FULL_WARMUP
from bayesfoot.inference.hierarchical import subject_site, toe_subject_site
from bayesfoot.inference.run import prepare_sampler
from bayesfoot.inference.sampling import mass_blocks, run_nuts, subject_block


def test_default_is_dense_subject_blocks_for_one_posture():
    cfg = RunConfig()
    assert cfg.dense_mass and not cfg.dense_population
    assert not cfg.regularize_mass  # the measured setting: 500 warm-up iterations, unregularised
    assert not RunConfig(warmup=FULL_WARMUP).regularize_mass and RunConfig(warmup=FULL_WARMUP - 1).regularize_mass
    assert RunConfig(warmup=100).regularize_mass  # too few draws per window to estimate a block on its own
    joint = RunConfig(posture="all")  # its posture deviations' blocks (3 V values) need the regularisation
    assert joint.dense_mass and not joint.dense_population and joint.regularize_mass
    assert RunConfig(dense_mass=True).dense_population  # dense_mass = true alone: the population block too
    assert not RunConfig(dense_mass=False).dense_population
    with pytest.raises(BayesfootError, match="dense_population needs dense_mass = true"):
        RunConfig(dense_mass=False, dense_population=True)


@pytest.mark.parametrize("flag, toml, expected", [([], "", False), ([], "[sampler]\nregularize_mass = true", True),
                                                  ([], "[sampler]\nregularize_mass = false", False),
                                                  (["--warmup", "100"], "", True),
                                                  ([], "[sampler]\ndense_mass = false", True)])
def test_mass_regularization_reaches_the_kernel(monkeypatch, flag, toml, expected):
    """``regularize_mass`` (command line and configuration file) -> ``RunConfig.regularize_mass`` ->
    ``NUTS(regularize_mass_matrix=)``."""
    import inspect

    import numpyro.infer

    cfg = sample_config(*flag, toml=toml)
    seen = _kernel_arguments(monkeypatch, cfg)
    assert cfg.regularize_mass is expected and seen["regularize_mass_matrix"] is expected
    assert "regularize_mass_matrix" in inspect.signature(numpyro.infer.NUTS).parameters
    assert RunConfig.from_json(cfg.to_json()) == cfg


def _kernel_arguments(monkeypatch, cfg: RunConfig, **run_options) -> dict:
    """The keyword arguments ``run_nuts`` gives NumPyro's NUTS (which is stopped there)."""
    import bayesfoot.inference.sampling as sampling

    seen = {}

    class Built(Exception):
        pass

    def kernel(model_fn, **kwargs):
        seen.update(kwargs)
        raise Built

    monkeypatch.setattr(sampling, "NUTS", kernel)
    with pytest.raises(Built):
        run_nuts(lambda: None, cfg, **run_options)
    return seen


def test_a_diagonal_mass_starts_at_the_start_blocks_diagonals(monkeypatch):
    """With a diagonal mass (``--dense-mass diagonal``), a start by blocks reaches NUTS as each block's diagonal,
    with a list of dense blocks (empty) so that NumPyro reads it by blocks; with dense blocks they stay whole."""
    import bayesfoot.inference.sampling as sampling

    block = ("theta_tilde_0", "toe_log_subject_0")
    start = {block: np.array([[2.0, 0.5], [0.5, 3.0]]), ("mu", "tau_re", "sigma_t"): np.ones(3)}
    seen = _kernel_arguments(monkeypatch, RunConfig(posture="all", dense_mass=False), inverse_mass=start)
    assert seen["dense_mass"] == []
    np.testing.assert_array_equal(seen["inverse_mass_matrix"][block], [2.0, 3.0])
    np.testing.assert_array_equal(seen["inverse_mass_matrix"][("mu", "tau_re", "sigma_t")], np.ones(3))
    assert sampling.diagonal_outside(start, [block])[block] is start[block]


@pytest.mark.integration
@pytest.mark.timeout(600)
@pytest.mark.parametrize("toe_per_subject", [False, True])
def test_dense_blocks_match_the_sites_and_sample(small_dataset, toe_per_subject):
    """One block over the population sites and one per subject; with ``--toe-resonance-per-subject`` a
    subject's block also holds that subject's toe log-values (and the population block none of them).
    NUTS runs once, with the larger blocks (a minute of compilation each)."""
    ds, _ = small_dataset
    cfg = RunConfig(dense_mass=True, chains=1, warmup=10, draws=5, max_tree_depth=4,
                    toe_resonance=True, toe_resonance_per_subject=toe_per_subject)
    setup = prepare_sampler(ds, cfg, source="test", log=lambda s: None)
    blocks = mass_blocks(setup.model_fn, cfg)
    assert set(setup.inverse_mass) == {tuple(b) for b in blocks}
    for key, cov in setup.inverse_mass.items():
        cov = np.atleast_2d(cov) if cov.ndim == 2 else np.diag(cov)
        np.testing.assert_allclose(cov, cov.T, rtol=1e-12, atol=1e-15)
        assert np.all(np.linalg.eigvalsh(cov) > 0), key
    n_sub = len(setup.obs.subjects)
    assert sum(k[0].startswith("theta_tilde_") for k in setup.inverse_mass) == n_sub
    n_var = len(setup.varying)
    for s in range(n_sub):
        block = subject_block(s, setup.init)
        assert block == ((subject_site(s), toe_subject_site(s)) if toe_per_subject else (subject_site(s),))
        assert setup.inverse_mass[block].shape == (n_var + 2 * toe_per_subject,) * 2
    assert not any(k.startswith("toe_log") for k in blocks[0])
    if not toe_per_subject:
        return
    mcmc = run_nuts(setup.model_fn, cfg, init_values=setup.init, inverse_mass=setup.inverse_mass, progress=False)
    assert mcmc.get_samples()["mu"].shape == (5, 16)


@pytest.mark.parametrize("toml, dense, population", [
    ("", True, False), ("dense_mass = true", True, True),
    ("dense_mass = true\ndense_population = true", True, True),
    ("dense_mass = true\ndense_population = false", True, False), ("dense_mass = false", False, False)])
def test_dense_mass_option(toml, dense, population):
    cfg = sample_config(toml=f"[sampler]\n{toml}" if toml else "")
    assert (cfg.dense_mass, cfg.dense_population) == (dense, population)


def test_subject_blocks_only_leave_the_population_sites_diagonal(small_dataset):
    """``--dense-mass subjects``: one dense block per subject and none over the population sites, which
    NumPyro then treats as one diagonal block (the start's population entry is a vector)."""
    ds, _ = small_dataset
    cfg = RunConfig(dense_mass=True, dense_population=False, chains=1, warmup=10, draws=5, max_tree_depth=4)
    setup = prepare_sampler(ds, cfg, source="test", log=lambda s: None)
    blocks = mass_blocks(setup.model_fn, cfg)
    n_sub = len(setup.obs.subjects)
    assert blocks == [subject_block(s, setup.init) for s in range(n_sub)]
    population = [k for k in setup.inverse_mass if k not in blocks]
    assert len(population) == 1 and "mu" in population[0] and setup.inverse_mass[population[0]].ndim == 1


def test_unregularised_blocks_larger_than_the_shortest_window_are_refused():
    """500 warm-up iterations: the shortest mass window has 25 draws, so a block of 25 values is singular."""
    from bayesfoot.errors import BayesfootError
    from bayesfoot.inference.sampling import check_mass_windows

    check_mass_windows([(("mu",), 16), (("theta_tilde_0",), 24)], 500)
    with pytest.raises(BayesfootError, match="theta_tilde_0 holds 25 values, but the warm-up's shortest mass "
                                             "window has 25 draws"):
        check_mass_windows([(("theta_tilde_0",), 25)], 500)
    check_mass_windows([(("theta_tilde_0",), 48)], 10)  # no slow window: the mass is not adapted


@pytest.mark.integration
def test_a_posture_deviation_run_with_unregularised_blocks_is_refused_before_sampling(dataset_factory):
    """--posture-deviation's subject blocks hold V values per posture: 32 with every parameter varying in two."""
    from bayesfoot.errors import BayesfootError
    from bayesfoot.inference.joint import prepare_joint_sampler

    ds, _ = dataset_factory(n_subjects=2, postures=["neutral", "backward"])
    cfg = RunConfig(posture="all", posture_deviation=True, dense_mass=True,
                    dense_population=False, regularize_mass=False, init="prior", chains=1, toe_resonance=False)
    setup = prepare_joint_sampler(ds, cfg, source="test", log=lambda s: None)[0]
    with pytest.raises(BayesfootError, match="holds 32 values"):
        run_nuts(setup.model_fn, cfg, init_values=setup.init, inverse_mass=setup.inverse_mass, progress=False)
