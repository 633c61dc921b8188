"""Matsumoto & Griffin (2003) model 2a: closed form vs a 2-DOF numpy solve."""

import numpy as np
import numpy_reference as R
import pytest

from bayesfoot._reference import thesis
from bayesfoot.models import mg2a_apparent_mass

FREQS = np.geomspace(0.1, 100.0, 60)  # [Hz]


def test_default_matches_two_dof_solve_with_table8_values():
    am = np.asarray(mg2a_apparent_mass(FREQS))
    assert am.shape == FREQS.shape and np.iscomplexobj(am)
    np.testing.assert_allclose(am, R.mg2a_reference(FREQS), rtol=1e-11)


def test_default_values_are_thesis_table8():
    mg = thesis()["mg2a"]
    explicit = mg2a_apparent_mass(
        FREQS,
        k1=mg["k1_N_per_m_kg"],
        c1=mg["c1_Ns_per_m_kg"],
        m1=mg["m1_kg_per_kg"],
        k2=mg["k2_N_per_m_kg"],
        c2=mg["c2_Ns_per_m_kg"],
        m2=mg["m2_kg_per_kg"],
    )
    np.testing.assert_allclose(np.asarray(explicit), np.asarray(mg2a_apparent_mass(FREQS)), rtol=1e-15)


@pytest.mark.parametrize(
    "override",
    [
        dict(k1=2000.0),
        dict(c1=80.0),
        dict(m1=0.3),
        dict(k2=1500.0),
        dict(c2=3.0),
        dict(m2=0.7),
        dict(k1=8000.0, c1=20.0, m1=0.8, k2=300.0, c2=30.0, m2=0.15),
    ],
)
def test_keyword_overrides_match_two_dof_solve(override):
    am = np.asarray(mg2a_apparent_mass(FREQS, **override))
    np.testing.assert_allclose(am, R.mg2a_reference(FREQS, **override), rtol=1e-11)
    # an override must actually change the result
    assert np.abs(am - np.asarray(mg2a_apparent_mass(FREQS))).max() > 1e-4


def test_limits_and_passivity():
    am = np.asarray(mg2a_apparent_mass(np.array([1e-3, 1e3])))
    np.testing.assert_allclose(am[0], 0.574 + 0.394, rtol=1e-6)  # static: total mass
    assert abs(am[1]) < 0.1  # high frequency: the masses decouple from the base
    am = np.asarray(mg2a_apparent_mass(FREQS))
    assert np.all(am.imag <= 0)
    # resonance near the 5.5 Hz of Matsumoto & Griffin (thesis Table 8 note)
    f = np.linspace(2.0, 10.0, 801)
    f_peak = f[np.argmax(np.abs(np.asarray(mg2a_apparent_mass(f))))]
    assert 4.5 < f_peak < 6.5
