"""End-to-end sampler checks on a tiny configuration (shapes, file, CLI, errors).

These runs are far too short to converge; they check the plumbing. Convergence
and recovery on the full cohort are measured in benchmarks/ (BENCHMARKS.md).
"""

import json

import arviz as az
import numpy as np
import pytest
from shared_runs import TINY as SHARED
from shared_runs import cli_output, read_with_config

from bayesfoot.cli import main
from bayesfoot.errors import BayesfootError
from bayesfoot.inference import RunConfig, diagnose, write_run
from bayesfoot.inference.run_file import read_run
from bayesfoot.models import get_model


@pytest.fixture(scope="module")
def tiny_run(tiny_run_file):
    """The shared tiny run (tests/shared_runs.py: the default model, backward, 2 chains x (25 + 25)), read back."""
    return read_with_config(tiny_run_file)


def test_run_groups_and_names(tiny_run):
    idata, cfg = tiny_run
    for group in ("posterior", "posterior_predictive", "log_likelihood", "sample_stats", "observed_data",
                  "constant_data"):
        assert group in idata.groups()
    post = idata.posterior
    names = list(get_model("fas8").param_names)
    assert post["mu"].dims == ("chain", "draw", "parameter")
    assert post["tau"].dims == ("chain", "draw", "parameter")
    assert post["theta"].dims == ("chain", "draw", "subject", "parameter")
    assert list(post["parameter"].values) == names
    assert post["mu"].shape[0] == 2 and post["mu"].shape[2] == 16
    assert SHARED["draws"] <= post.sizes["draw"] <= 3 * SHARED["draws"]  # more while the checks fail (max_draws)
    assert post["theta"].shape == (2, post.sizes["draw"], 3, 16)
    assert np.all(post["tau"].values >= 0)
    assert idata.log_likelihood["log_lik"].dims == ("chain", "draw", "subject")
    assert json.loads(post.attrs["run_config"])["draws"] == SHARED["draws"]
    assert post.attrs["synthetic"] == 1


def test_every_parameter_varies_with_its_design_centring(tiny_run):
    """The default varies every parameter between subjects (finite standardised effects), records each one's
    design sd and centring c in [0, 1], and samples the gain discrepancy's sds."""
    from bayesfoot.inference.layout import centring_by_design

    idata, cfg = tiny_run
    post, const = idata.posterior, idata.constant_data
    assert const["random_effect"].values.all() and np.all(post["tau"].values > 0)
    z = (post["theta"].values - post["mu"].values[:, :, None, :]) / post["tau"].values[:, :, None, :]
    assert np.all(np.isfinite(z))
    c = const["centring"].values
    np.testing.assert_allclose(c, centring_by_design(const["design_sd"].values, cfg.tau_scale))
    assert np.all((c > 0) & (c < 1)) and c.max() > 0.9 and c.min() < 0.5
    assert post["gain_sd"].dims == ("chain", "draw", "area") and post["gain_slope_sd"].dims == ("chain", "draw", "area")


def test_run_records_what_the_data_inform(tiny_run):
    """The run file holds the least-squares start's judgement of μ (mu_informed) from its Laplace sds, and the
    console summary marks the population medians the data leave free."""
    from bayesfoot.inference.start import POPULATION_INFORMED_RATIO
    from bayesfoot.inference.summary import format_summary

    idata, cfg = tiny_run
    const = idata.constant_data
    sd = const["lsq_laplace_sd"].values
    assert sd.shape == (3, 16) and const["mu_informed"].dims == ("parameter",)
    expected = np.median(sd, axis=0) / np.sqrt(3) < POPULATION_INFORMED_RATIO * const["prior_mu_scale"].values
    np.testing.assert_array_equal(const["mu_informed"].values.astype(bool), expected)
    free = [str(n) for n, i in zip(const["parameter"].values, expected) if not i]
    text = format_summary(idata, diagnose(idata, cfg))
    marked = [line.split()[0] for line in text.splitlines() if line.endswith(" *")]
    assert marked == free
    assert ("the data do not inform this population median" in text) == bool(free)


def test_predictive_is_thinned_float32(tiny_run):
    idata, _ = tiny_run
    pp = idata.posterior_predictive
    assert pp["t_subject_re"].dtype == np.float32
    assert pp.sizes["chain"] * pp.sizes["draw"] <= SHARED["predictive_draws"]
    assert pp["t_subject_re"].dims == ("chain", "draw", "subject", "frequency_full", "area")
    # noise-free cohort mean is the mean of the subject curves
    np.testing.assert_allclose(pp["t_cohort_mean_re"].values, pp["t_subject_re"].mean("subject").values,
                               rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("run", ["tiny_run_file", pytest.param("options_run_file", marks=pytest.mark.integration)])
def test_predictive_matches_physics(run, request):
    """The stored subject curves equal the model response at the stored θ draws: the default's plain model, and
    with the toe resonance (the options run: toes times subject 1's own base-excited SDOF factor)."""
    idata, cfg = read_with_config(request.getfixturevalue(run))
    pp = idata.posterior_predictive
    d = int(pp["draw"].values[0])
    draw = idata.posterior.sel(chain=0, draw=d)
    theta = draw["theta"].values[1]
    mass = float(idata.constant_data["body_mass_kg"].values[1])
    f = pp["frequency_full"].values
    t, _ = get_model("fas8").response_function("backward")(theta, mass, f)
    t = np.asarray(t).copy()
    assert cfg.toe_resonance == (run == "options_run_file") and cfg.toe_resonance_per_subject == cfg.toe_resonance
    if cfg.toe_resonance:
        r, zeta = f / float(draw["toe_fr_subject_hz"][1]), float(draw["toe_zeta_subject"][1])
        toes = list(idata.observed_data["area"].values).index("toes")
        t[:, toes] *= (1 + 2j * zeta * r) / (1 - r**2 + 2j * zeta * r)
    stored = pp["t_subject_re"].sel(chain=0, draw=d).values[1] + 1j * pp["t_subject_im"].sel(chain=0, draw=d).values[1]
    np.testing.assert_allclose(stored, t, rtol=1e-5, atol=1e-6)


def test_diagnostics_flag_a_short_run(tiny_run):
    idata, cfg = tiny_run
    diag = diagnose(idata, cfg)
    assert not diag.ok  # 2 x 25 draws cannot give bulk ESS >= 400
    assert any("ESS" in f for f in diag.failures)


def test_write_and_reload(tiny_run, tmp_path):
    idata, _ = tiny_run
    out = write_run(idata, tmp_path / "run.nc")
    back = az.from_netcdf(out)
    np.testing.assert_array_equal(back.posterior["mu"].values, idata.posterior["mu"].values)
    assert list(tmp_path.iterdir()) == [out]  # no temporary file left behind


def test_cli_sample_end_to_end(cli_run_file):
    """The shared command-line run (tests/shared_runs.py): the gain discrepancy, the toes left out."""
    rc, text = cli_output(cli_run_file)
    assert rc == 3  # a run this short fails the convergence checks, says so, and exits 3
    assert "CONVERGENCE CHECKS FAILED" in text and "SYNTHETIC" in text
    assert "k_e" in text and "thesis" in text
    assert "residual correlation between neighbouring fitted frequencies per area: heel" in text
    assert "note: the band starts at 10 Hz, within 2 bins of the data's lowest frequency" in text
    run = az.from_netcdf(cli_run_file)
    assert run.posterior["gain_sd"].dims == ("chain", "draw", "area")
    config = json.loads(run.posterior.attrs["run_config"])
    assert config["discrepancy"] == "gain" and config["exclude_areas"] == ["toes"] and "precision" not in config


@pytest.mark.parametrize(
    "args, message",
    [
        (["--posture", "forward"], "no data for posture 'forward'"),
        (["--band", "5", "100"], "outside the data's frequencies"),
        (["--band", "10", "500"], "outside the data's frequencies"),
    ],
)
def test_cli_sample_clear_errors(small_data_file, tmp_path, capsys, args, message):
    rc = main(["sample", "--data", str(small_data_file), "--out", str(tmp_path / "x.nc"), "--no-progress", *args])
    err = capsys.readouterr().err
    assert rc == 1
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.nc").exists()


def test_cli_unreadable_data_file(tmp_path, capsys):
    bad = tmp_path / "broken.nc"
    bad.write_bytes(b"not a netcdf file")
    rc = main(["sample", "--data", str(bad), "--out", str(tmp_path / "x.nc"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 1 and "broken.nc" in err


def test_cli_unknown_posture_rejected(capsys):
    with pytest.raises(SystemExit):
        main(["sample", "--posture", "sideways"])
    assert "sideways" in capsys.readouterr().err


def test_config_rejects_bad_values():
    with pytest.raises(BayesfootError, match="band"):
        RunConfig(band_hz=(100.0, 10.0))
    with pytest.raises(BayesfootError, match="bound factor"):
        RunConfig(prior_n=1.0)


def test_options_run_has_the_gain_discrepancy(options_run_file):
    """The shared options run (tests/shared_runs.py) samples the gain discrepancy's sds per area beside its other
    components; a discrepancy needs the normal likelihood."""
    idata = read_run(options_run_file)
    assert json.loads(idata.posterior.attrs["run_config"])["discrepancy"] == "gain"
    gain = idata.posterior["gain_sd"]
    assert gain.dims == ("chain", "draw", "area") and float(gain.min()) > 0
    assert "transmissibility_re" in idata.posterior_predictive
    with pytest.raises(BayesfootError, match="gain discrepancy needs the normal likelihood"):
        RunConfig(discrepancy="gain", likelihood="student")
    with pytest.raises(BayesfootError, match="discrepancy must be one of none, gain"):
        RunConfig(discrepancy="ar1")


