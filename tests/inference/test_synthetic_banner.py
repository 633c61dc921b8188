"""The console's SYNTHETIC banner names what the data are: the bundled cohort, or a file marked synthetic."""

import pytest
from shared_runs import read_with_config

from bayesfoot.data.default_cohort import shipped_cohort_path
from bayesfoot.inference import diagnose
from bayesfoot.inference.run_file import file_sha256
from bayesfoot.inference.summary import bundled_cohort_sha256, format_summary, synthetic_banner

BUNDLED = "ab" * 32


def test_banner_of_the_bundled_cohort():
    attrs = {"synthetic": 1, "data_sha256": BUNDLED, "data_source": "/x/synthetic_cohort_v1.nc", "data_title": "t"}
    assert synthetic_banner(attrs, BUNDLED) == ("*** SYNTHETIC DATA: results describe the bundled synthetic cohort, "
                                                "not real subjects ***")


def test_banner_of_another_synthetic_file():
    attrs = {"synthetic": 1, "data_sha256": "cd" * 32, "data_source": "sim.nc", "data_title": "SYNTHETIC test data"}
    text = synthetic_banner(attrs, BUNDLED)
    assert "a file marked synthetic, sim.nc ('SYNTHETIC test data')" in text and "bundled" not in text
    assert "bundled" not in synthetic_banner(attrs | {"data_title": ""}, None)
    assert synthetic_banner({"synthetic": 0, "data_sha256": BUNDLED}, BUNDLED) is None


@pytest.mark.skipif(not shipped_cohort_path().is_file(), reason="the package ships no cohort file here")
def test_bundled_sha_is_the_shipped_file():
    assert bundled_cohort_sha256() == file_sha256(shipped_cohort_path())


def test_summary_of_a_test_run_names_its_file(tiny_run_file):
    idata, cfg = read_with_config(tiny_run_file)  # 3 SYNTHETIC subjects of make_dataset, source "test"
    first = format_summary(idata, diagnose(idata, cfg)).splitlines()[0]
    assert first.startswith("*** SYNTHETIC DATA") and "a file marked synthetic, test ('SYNTHETIC test data')" in first
