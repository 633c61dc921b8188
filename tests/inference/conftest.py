"""Small synthetic datasets for fast inference tests (labelled SYNTHETIC)."""

import pytest
from shared_runs import make_dataset


@pytest.fixture(scope="session")
def dataset_factory():
    return make_dataset


@pytest.fixture(scope="session")
def small_dataset():
    return make_dataset()


@pytest.fixture(scope="session")
def small_data_file(tmp_path_factory, small_dataset):
    from bayesfoot.data import save_measurements

    path = tmp_path_factory.mktemp("data") / "small.nc"
    save_measurements(small_dataset[0], path)
    return path
