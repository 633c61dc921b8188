"""Posterior-based insole design on a hand-built SYNTHETIC posterior (few draws; fast)."""

import json

import numpy as np
import pytest

from bayesfoot.design import DesignConfig, design_insole, load_run_posterior, new_subject_thetas, write_design
from bayesfoot.design.objective import band_grid
from bayesfoot.design.optimise import evaluate_design, thickness_tradeoff
from bayesfoot.design.weighting import weighting_magnitude
from bayesfoot.errors import BayesfootError
from bayesfoot.models import get_model, response

FAST = dict(n_draws=16, n_eval=64)
QUIET = dict(log=lambda s: None)


@pytest.fixture(scope="module")
def toes_design(run_file):
    return design_insole(run_file, DesignConfig(target="toes", band_hz=(30.0, 40.0), **FAST), **QUIET)


def test_design_lowers_toe_transmissibility_with_stated_probability(toes_design):
    res = toes_design
    toes = {a.area: a for a in res.areas}["toes"]
    assert res.objective_insole < res.objective_barefoot
    assert toes.reduction_median_pct > 5.0
    assert toes.p_helps >= 0.9  # on draws independent of those optimised
    assert toes.reduction_q05_pct <= toes.reduction_median_pct <= toes.reduction_q95_pct
    assert res.run.synthetic


def test_design_respects_compression_strain_and_thickness(toes_design):
    res, cfg = toes_design, toes_design.config
    assert np.all(res.compression_mm <= cfg.max_compression_mm + 1e-6)
    assert np.all(res.strain <= cfg.max_strain + 1e-6)
    h = np.array(res.design["thickness_mm"])
    assert np.all(h >= cfg.thickness_mm[0] - 1e-9) and np.all(h <= cfg.thickness_mm[1] + 1e-9)
    e = np.array(res.design["storage_modulus_MPa"]) * 1e6
    lo, hi = (1e6 * v for v in (0.2, 5.0))  # PU class range
    assert np.all(e >= lo * (1 - 1e-9)) and np.all(e <= hi * (1 + 1e-9))


def test_reported_metric_matches_validated_response(toes_design, run_file):
    """The band r.m.s. of one evaluation draw, recomputed through models.response, equals the reported one."""
    res = toes_design
    run = load_run_posterior(run_file)
    theta = new_subject_thetas(run, res.config.n_eval, res.config.seed + 1)[3]
    f = band_grid(res.config.band_hz, run.band_hz)
    ins = res.space.to_insole(res.x)
    t_bare, _ = response("fas8", theta, posture="backward", body_mass=run.mean_body_mass_kg, freqs=f)
    t_ins, _ = response("fas8", theta, posture="backward", body_mass=run.mean_body_mass_kg, freqs=f, insole=ins)
    rms = lambda t: np.sqrt(np.mean(np.abs(t[:, 4]) ** 2))  # noqa: E731 - toes column, unweighted
    np.testing.assert_allclose(1 - rms(t_ins) / rms(t_bare), res.reduction_draws[3, 4], rtol=1e-8)


def test_tighter_compression_limit_binds_and_costs_reduction(toes_design, run_file):
    tight = design_insole(run_file, toes_design.config._replace(max_compression_mm=0.3), **QUIET)
    assert tight.compression_mm.max() <= 0.3 + 1e-6
    assert tight.compression_mm.max() > 0.29  # the limit is active
    assert tight.objective_insole > toes_design.objective_insole


def test_wh_weighting_changes_the_metric(toes_design, run_file):
    f = band_grid((30.0, 40.0), (10.0, 100.0))
    assert weighting_magnitude(f, "Wh").std() > 0.01
    ev = evaluate_design(load_run_posterior(run_file), toes_design.config._replace(weighting="Wh"),
                         toes_design.space, toes_design.x, f)
    assert ev.objective_barefoot != pytest.approx(toes_design.objective_barefoot, rel=1e-6)


def test_infeasible_risk_constraint_is_reported(run_file):
    """Toes stay above 1 at 10-15 Hz for (almost) every new subject, so P(|T|>1) <= 1 % is unreachable."""
    cfg = DesignConfig(target="toes", band_hz=(10.0, 15.0), risk_alpha=0.01, **FAST)
    with pytest.raises(BayesfootError, match="constraints"):
        design_insole(run_file, cfg, **QUIET)


def test_tradeoff_and_outputs(toes_design, tmp_path):
    rows = thickness_tradeoff(toes_design, [4.0, 12.0], **QUIET)
    assert [r["max_thickness_mm"] for r in rows] == [4.0, 12.0]
    assert all(max(r["thickness_mm"]) <= r["max_thickness_mm"] + 1e-6 for r in rows)
    assert rows[1]["toes_reduction_median_pct"] >= rows[0]["toes_reduction_median_pct"] - 1.0
    paths = write_design(toes_design, tmp_path / "out", rows)
    names = {p.name for p in paths}
    assert names == {"design.json", "reduction.csv", "tradeoff.csv", "bands.png", "tradeoff.png"}
    rec = json.loads((tmp_path / "out" / "design.json").read_text())
    assert rec["synthetic"] is True and rec["target"] == "toes"
    assert len(rec["posterior"]["reduction_per_area"]) == len(get_model("fas8").outputs)
    assert all((tmp_path / "out" / n).stat().st_size > 0 for n in names)


@pytest.mark.parametrize("change, match", [
    (dict(band_hz=(5.0, 40.0)), "outside the model's calibrated range"),
    (dict(band_hz=(90.0, 150.0)), "outside the model's calibrated range"),
    (dict(thickness_mm=(0.0, 10.0)), "thickness"),
    (dict(modulus_range_pa=(-1e6, 1e6)), "storage modulus"),
    (dict(target="knee"), "target area"),
    (dict(material="cork"), "material class"),
    (dict(max_compression_mm=-1.0), "compression"),
])
def test_bad_design_inputs_are_rejected(run_file, change, match):
    with pytest.raises(BayesfootError, match=match) as err:
        design_insole(run_file, DesignConfig(**FAST)._replace(**change), **QUIET)
    assert "\n" not in str(err.value)


def test_toe_resonance_runs_carry_the_soft_tissue_factor(run_factory):
    """A --toe-resonance run: design draws carry log f_r, log ζ; the toes get the factor, other areas do not,
    and a resonance far above the band leaves the design's evaluation as without it."""
    from bayesfoot.design.population import design_response_function
    from bayesfoot.models.soft_tissue import soft_tissue_factor

    plain = load_run_posterior(run_factory(seed=4))
    toe = load_run_posterior(run_factory(seed=4, toe_resonance=(120.0, 0.2)))
    assert toe.toe_resonance and toe.mu.shape == (40, 18) and toe.theta.shape == (40, 3, 18)
    np.testing.assert_allclose(toe.mu[:, 16:], np.log([120.0, 0.2]) * np.ones((40, 2)))
    assert not toe.tau[:, 16:].any()
    th = new_subject_thetas(toe, 8, seed=1)
    np.testing.assert_array_equal(th[:, :16], new_subject_thetas(plain, 8, seed=1))
    f = np.linspace(20.0, 100.0, 9)
    t_toe = np.asarray(design_response_function(toe)(th[0], 70.0, f)[0])
    t_plain = np.asarray(design_response_function(plain)(th[0, :16], 70.0, f)[0])
    toes = get_model("fas8").outputs.index("toes")
    np.testing.assert_allclose(t_toe[:, toes], t_plain[:, toes] * soft_tissue_factor(f, 120.0, 0.2), rtol=1e-12)
    np.testing.assert_allclose(np.delete(t_toe, toes, 1), np.delete(t_plain, toes, 1), rtol=1e-12)
    far = load_run_posterior(run_factory(seed=4, toe_resonance=(1.0e6, 0.2)))
    cfg = DesignConfig(target="toes", band_hz=(30.0, 40.0), **FAST)
    res = design_insole(plain, cfg, **QUIET)
    space = res.space
    a = evaluate_design(plain, cfg, space, res.x, band_grid(cfg.band_hz, plain.band_hz, cfg.step_hz))
    b = evaluate_design(far, cfg, space, res.x, band_grid(cfg.band_hz, far.band_hz, cfg.step_hz))
    assert b.objective_insole == pytest.approx(a.objective_insole, rel=1e-6)
    c = evaluate_design(toe, cfg, space, res.x, band_grid(cfg.band_hz, toe.band_hz, cfg.step_hz))
    assert c.objective_barefoot > a.objective_barefoot  # the factor amplifies the toes below its resonance
