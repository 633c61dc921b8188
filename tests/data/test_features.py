"""Simulated area averages vs the published peak features (thesis §2.4.3, neutral posture).

The features are measured on the shipped synthetic cohort (the H1 estimates
from the simulated sweeps, not the noise-free truth): the mean over subjects
of |area-averaged transmissibility|, its peak over 10-160 Hz. The table
printed here is the one in docs/data.md. Five of the seven published
features are met. The ankle is not: with the Matsumoto-Griffin body chain
kept (k_a, c_a, k_h, c_h within a factor 1.6 of Table 17) the fas8 ankle
resonance sits at 14-15 Hz with a peak magnitude near 1.1, not 16-33 Hz and
1.29-1.91. If a change of the truth moves any feature in or out of its
range, this test fails, so the documentation has to follow.
"""

import pytest

from bayesfoot.data import load_default_cohort
from bayesfoot.data.features import check_features, cohort_area_magnitude, format_table

EXPECTED_MET = {
    ("toes", "peak_hz"), ("toes", "peak_mag"), ("midfoot", "peak_hz"),
    ("midfoot", "peak_mag"), ("heel", "peak_hz"),
}
#: The features the model cannot meet, and the largest miss accepted (documented).
EXPECTED_MISS = {("ankle", "peak_hz"): -2.0, ("ankle", "peak_mag"): -0.25}


@pytest.fixture(scope="module")
def rows():
    ds = load_default_cohort()
    return check_features(ds["frequency"].values, cohort_area_magnitude(ds, "neutral"))


def test_feature_table_states_what_is_met(rows, capsys):
    with capsys.disabled():
        print("\nsynthetic cohort (neutral) vs published features:\n" + format_table(rows))
    met = {(r.area, r.quantity) for r in rows if r.met}
    assert met == EXPECTED_MET
    assert {(r.area, r.quantity) for r in rows} == EXPECTED_MET | set(EXPECTED_MISS)


@pytest.mark.parametrize("key", sorted(EXPECTED_MISS))
def test_unmet_features_miss_by_no_more_than_documented(rows, key):
    r = next(r for r in rows if (r.area, r.quantity) == key)
    assert EXPECTED_MISS[key] <= r.miss < 0, r


def test_met_features_are_inside_with_margin(rows):
    """Not just on the edge: inside the range by a tenth of its width or more."""
    for r in rows:
        if (r.area, r.quantity) in EXPECTED_MET:
            margin = 0.1 * (r.high - r.low)
            assert r.low + margin <= r.achieved <= r.high - margin, r
