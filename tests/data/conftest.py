import sys
from pathlib import Path

import pytest

# the helpers beside this file import as ``data_factories`` whether or not tests/ is a package
sys.path.insert(0, str(Path(__file__).resolve().parent))
from data_factories import make_dataset  # noqa: E402


@pytest.fixture
def small_ds():
    return make_dataset()
