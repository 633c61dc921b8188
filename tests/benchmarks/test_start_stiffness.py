"""benchmarks/start_stiffness.py: the starting inverse mass laid out on the flat vector of flat_potential."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import start_stiffness  # noqa: E402


def test_blocks_land_at_their_sites_and_a_site_in_no_block_gets_the_identity():
    index = {"a": np.arange(2), "b": np.array(2), "c": np.arange(3, 5)}  # as flat_potential gives them
    dense = np.array([[2.0, 0.5, 0.1], [0.5, 3.0, 0.2], [0.1, 0.2, 4.0]])
    out = start_stiffness.dense_inverse_mass({("a", "b"): dense}, index, 5)
    np.testing.assert_array_equal(out[:3, :3], dense)
    np.testing.assert_array_equal(out[3:, 3:], np.eye(2))
    assert not out[:3, 3:].any() and not out[3:, :3].any()
    diag = start_stiffness.dense_inverse_mass({("c",): np.array([5.0, 6.0])}, index, 5)
    np.testing.assert_array_equal(np.diag(diag), [1.0, 1.0, 1.0, 5.0, 6.0])
