"""``bayesfoot fit`` (the thesis's least-squares baseline) end to end on two subjects of the bundled SYNTHETIC
cohort."""

import numpy as np
import pytest

from bayesfoot.cli import main
from bayesfoot.data import load_default_cohort, save_measurements


@pytest.fixture(scope="module")
def two_subjects(tmp_path_factory):
    ds = load_default_cohort()
    f = ds["frequency"].values
    small = ds.isel(subject=[0, 1]).sel(posture=["backward"], frequency=f[(f >= 10) & (f <= 100)][::4])
    return save_measurements(small, tmp_path_factory.mktemp("cli_fit") / "cohort2.nc")


def _epsilon(out: str) -> dict[str, float]:
    """The mean-of-subject-fits thesis error per area from the printed table."""
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("thesis error epsilon"))
    return {line.split()[0]: float(line.split("|")[1]) for line in lines[start + 1:start + 7]}


def test_fit_prints_the_thesis_table_and_the_noise_weighted_fit_fits_the_transmissibilities_better(two_subjects,
                                                                                                   capsys):
    args = ["fit", "--data", str(two_subjects), "--posture", "backward", "--band", "10", "98"]
    assert main(args) == 0
    equal = capsys.readouterr().out
    assert "SYNTHETIC" in equal and "every residual weighted alike (the thesis)" in equal
    assert sum(line.split()[0] in ("k_a", "c_h") for line in equal.splitlines() if line.strip()) == 2
    assert main([*args, "--residual-weighting", "noise"]) == 0
    noise = capsys.readouterr().out
    assert "weighted by its estimated noise" in noise
    eps_equal, eps_noise = _epsilon(equal), _epsilon(noise)
    areas = ["heel", "ankle", "midfoot", "forefoot", "toes"]
    assert set(eps_equal) == set(areas) | {"app.mass"}
    # the synthetic apparent mass comes from another body model: equal weights trade the areas' fit for it
    assert np.mean([eps_noise[a] for a in areas]) < np.mean([eps_equal[a] for a in areas])
    assert eps_noise["app.mass"] > eps_equal["app.mass"]
