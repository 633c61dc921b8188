"""``--dense-mass``: dense blocks per subject and over the population sites, started from the LSQ information."""

import numpy as np
import pytest

from bayesfoot.inference import RunConfig
from bayesfoot.inference.run import prepare_sampler
from bayesfoot.inference.sampling import mass_blocks, run_nuts


def test_default_is_diagonal():
    assert RunConfig().dense_mass is False


@pytest.mark.timeout(600)
def test_dense_blocks_match_the_sites_and_sample(small_dataset):
    ds, _ = small_dataset
    cfg = RunConfig(dense_mass=True, chains=1, warmup=10, draws=5, max_tree_depth=4)
    setup = prepare_sampler(ds, cfg, source="test", log=lambda s: None)
    blocks = mass_blocks(setup.model_fn, cfg)
    assert set(setup.inverse_mass) == {tuple(b) for b in blocks}
    for key, cov in setup.inverse_mass.items():
        cov = np.atleast_2d(cov) if cov.ndim == 2 else np.diag(cov)
        np.testing.assert_allclose(cov, cov.T, rtol=1e-12, atol=1e-15)
        assert np.all(np.linalg.eigvalsh(cov) > 0), key
    n_sub = len(setup.obs.subjects)
    assert sum(k[0].startswith("theta_tilde_") for k in setup.inverse_mass) == n_sub
    mcmc = run_nuts(setup.model_fn, cfg, init_values=setup.init, inverse_mass=setup.inverse_mass, progress=False)
    assert mcmc.get_samples()["mu"].shape == (5, 16)
