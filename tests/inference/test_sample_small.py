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
from bayesfoot.inference.run import read_run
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
    assert post["mu"].shape == (2, SHARED["draws"], 16)
    assert post["theta"].shape == (2, SHARED["draws"], 3, 16)
    assert np.all(post["tau"].values >= 0)
    assert idata.log_likelihood["log_lik"].dims == ("chain", "draw", "subject")
    assert json.loads(post.attrs["run_config"])["draws"] == SHARED["draws"]
    assert post.attrs["synthetic"] == 1


def test_theta_structure_pooled_and_varying(tiny_run):
    """Pooled parameters (τ ≡ 0) equal μ for every subject; varying ones have finite standardised effects."""
    idata, _ = tiny_run
    post = idata.posterior
    varying = idata.constant_data["random_effect"].values.astype(bool)
    tau = post["tau"].values
    assert np.all(tau[..., ~varying] == 0) and np.all(tau[..., varying] > 0)
    theta, mu = post["theta"].values, post["mu"].values[:, :, None, :]
    np.testing.assert_array_equal(theta[..., ~varying], np.broadcast_to(mu, theta.shape)[..., ~varying])
    z = (theta - mu)[..., varying] / tau[:, :, None, varying]
    assert np.all(np.isfinite(z))


def test_run_records_what_the_data_inform(tiny_run):
    """The run file holds the least-squares start's judgement of μ (mu_informed) from its Laplace sds, and the
    console summary marks the population medians the data leave free."""
    from bayesfoot.inference.run import POPULATION_INFORMED_RATIO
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


def test_predictive_matches_physics(tiny_run, small_dataset):
    """The stored subject curves equal the model response at the stored θ draws (toes times their factor)."""
    idata, cfg = tiny_run
    assert cfg.toe_resonance  # the default
    ds, _ = small_dataset
    pp = idata.posterior_predictive
    d = int(pp["draw"].values[0])
    draw = idata.posterior.sel(chain=0, draw=d)
    theta = draw["theta"].values[1]
    mass = float(idata.constant_data["body_mass_kg"].values[1])
    f = pp["frequency_full"].values
    t, _ = get_model("fas8").response_function("backward")(theta, mass, f)
    assert cfg.toe_resonance_per_subject  # the default: subject 1's own f_r and ζ
    r, zeta = f / float(draw["toe_fr_subject_hz"][1]), float(draw["toe_zeta_subject"][1])  # base-excited SDOF
    toes = list(idata.observed_data["area"].values).index("toes")
    t = np.asarray(t).copy()
    t[:, toes] *= (1 + 2j * zeta * r) / (1 - r**2 + 2j * zeta * r)
    stored = pp["t_subject_re"].sel(chain=0, draw=d).values[1] + 1j * pp["t_subject_im"].sel(chain=0, draw=d).values[1]
    np.testing.assert_allclose(stored, np.asarray(t), rtol=1e-5, atol=1e-6)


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
    """The shared command-line run (tests/shared_runs.py): --precision float32, the gain discrepancy."""
    rc, text = cli_output(cli_run_file)
    assert rc == 3  # a run this short fails the convergence checks, says so, and exits 3
    assert "CONVERGENCE CHECKS FAILED" in text and "SYNTHETIC" in text
    assert "k_e" in text and "thesis" in text
    assert "residual correlation between neighbouring fitted frequencies per area: heel" in text
    assert "note: the band starts at 10 Hz, within 2 bins of the data's lowest frequency" in text
    run = az.from_netcdf(cli_run_file)
    assert run.posterior["gain_sd"].dims == ("chain", "draw", "area")
    config = json.loads(run.posterior.attrs["run_config"])
    assert config["discrepancy"] == "gain" and config["precision"] == "float32"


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


def test_ar1_discrepancy_run(options_run_file):
    """The AR(1) residual model samples its correlations and uses them in the predictive noise (the shared
    options run, tests/shared_runs.py)."""
    idata = read_run(options_run_file)
    assert json.loads(idata.posterior.attrs["run_config"])["discrepancy"] == "ar1"
    rho = idata.posterior["rho_t"]
    assert rho.dims == ("chain", "draw", "area") and float(rho.min()) > 0 and float(rho.max()) < 1
    assert idata.posterior["rho_am"].dims == ("chain", "draw")
    assert "transmissibility_re" in idata.posterior_predictive
    with pytest.raises(BayesfootError, match="ar1 discrepancy needs the normal likelihood"):
        RunConfig(discrepancy="ar1", likelihood="student")


def test_uninformed_tau_scale_only_changes_uninformed_parameters():
    from bayesfoot.inference.priors import population_prior
    from bayesfoot.inference.run import with_uninformed_tau_scale

    prior = population_prior("fas8", "backward", 10.0, 0.5)
    informed = np.zeros(16, dtype=bool)
    informed[:5] = True
    same = with_uninformed_tau_scale(prior, informed, RunConfig())
    np.testing.assert_array_equal(same.tau_scale, prior.tau_scale)
    narrowed = with_uninformed_tau_scale(prior, informed, RunConfig(random_effects="all", tau_scale_uninformed=0.1))
    np.testing.assert_array_equal(narrowed.tau_scale[:5], 0.5)
    np.testing.assert_array_equal(narrowed.tau_scale[5:], 0.1)
    np.testing.assert_array_equal(narrowed.loc, prior.loc)
    with pytest.raises(BayesfootError, match="tau scale of uninformed parameters must be positive"):
        RunConfig(tau_scale_uninformed=0.0)
