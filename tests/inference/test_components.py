"""The per-data-set choice of the optional components (inference.components) on SYNTHETIC generated cohorts."""

import json

import numpy as np
import pytest

from bayesfoot.data.generators import CohortSpec, simulate
from bayesfoot.inference import RunConfig
from bayesfoot.inference.calibration import with_chosen_components
from bayesfoot.inference.components import ATTR, BIC_THRESHOLD

#: six subjects on a 2 Hz grid: enough for each component's evidence, a few seconds of least squares
SMALL = dict(n_subjects=6, freq_hz=(10.0, 160.0, 2.0))


def choose_with_fits(spec: CohortSpec, cfg: RunConfig | None = None):
    ds, _ = simulate(spec, seed=4)
    return ds, *with_chosen_components(ds, cfg or RunConfig(posture="backward"), spec.name, lambda line: None)


def choose(spec: CohortSpec, cfg: RunConfig | None = None):
    return choose_with_fits(spec, cfg)[1:3]


@pytest.mark.integration
@pytest.mark.parametrize("user", [{}, {"toe_resonance": True}])
def test_the_choice_fits_are_the_sampler_start_under_the_chosen_configuration(user):
    """The fits the choice ends on are what prepare_sampler fits for the chosen configuration, so the sampler
    starts from them instead of fitting again."""
    from bayesfoot.inference.run import prepare_sampler

    ds, cfg, choice, fits = choose_with_fits(CohortSpec("toes", toe_resonance=True, **SMALL),
                                             RunConfig(posture="backward", **user))
    assert choice is not None and len(fits) == 1 and cfg.toe_resonance
    fresh = prepare_sampler(ds, cfg, source="toes", log=lambda line: None)
    for a, b in zip(fits[0].subjects, fresh.lsq.subjects, strict=True):
        np.testing.assert_array_equal(a.theta, b.theta)
        np.testing.assert_array_equal(a.toe, b.toe)
        np.testing.assert_array_equal(a.epsilon, b.epsilon)
    lines = []
    reused = prepare_sampler(ds, cfg, source="toes", log=lines.append, lsq_start=fits[0])
    assert reused.lsq is fits[0] and any("the component choice's fits" in line for line in lines)
    for k, v in fresh.init.items():
        np.testing.assert_array_equal(reused.init[k], v, err_msg=k)


@pytest.mark.parametrize("toes", [False, True])
def test_toe_factor_is_chosen_where_the_toes_resonate(toes):
    cfg, choice = choose(CohortSpec("toes", toe_resonance=toes, **SMALL),
                         RunConfig(posture="backward", am_discrepancy=False))
    assert choice.chosen == {"toe_resonance": toes} and cfg.toe_resonance is toes
    assert cfg.toe_resonance_per_subject is toes  # the option that follows it is resolved again
    assert bool(choice.toe_delta_bic > BIC_THRESHOLD) is toes


@pytest.mark.parametrize("am", ["model", "independent"])
def test_am_discrepancy_is_chosen_for_an_independent_apparent_mass(am):
    """21 subjects: with six, the least-squares fits' compromise with the cohort-mean curve alone can pass the
    threshold (ΔBIC 17-50 seen)."""
    cfg, choice = choose(CohortSpec("am", apparent_mass=am, n_subjects=21, freq_hz=(10.0, 160.0, 2.0)),
                         RunConfig(posture="backward", toe_resonance=False))
    assert choice.chosen["am_discrepancy"] is (am == "independent") is cfg.am_discrepancy


def test_options_the_user_sets_are_kept():
    spec = CohortSpec("toes", toe_resonance=True, apparent_mass="independent", **SMALL)
    cfg, choice = choose(spec, RunConfig(posture="backward", toe_resonance=False, am_discrepancy=False))
    assert choice is None and not cfg.toe_resonance and not cfg.am_discrepancy
    cfg, choice = choose(spec, RunConfig(posture="backward", am_discrepancy=False))
    assert set(choice.chosen) == {"toe_resonance"} and cfg.toe_resonance and not cfg.am_discrepancy
    assert np.isnan(choice.am_delta_bic)
    # the apparent mass is judged on the fits of the user's transmissibility model: here with the toe factor
    toes_only = CohortSpec("am", toe_resonance=True, n_subjects=21, freq_hz=(10.0, 160.0, 2.0))
    cfg, choice = choose(toes_only, RunConfig(posture="backward", toe_resonance=True))
    assert set(choice.chosen) == {"am_discrepancy"} and cfg.toe_resonance and not cfg.am_discrepancy


def test_chosen_config_round_trips_and_chooses_afresh_per_job():
    cfg = RunConfig(posture="backward").with_components({"toe_resonance": True, "am_discrepancy": False})
    assert cfg.toe_resonance and cfg.toe_resonance_per_subject and not cfg.am_discrepancy
    assert {"toe_resonance", "am_discrepancy"} <= set(cfg.defaulted)
    assert RunConfig.from_json(cfg.to_json()) == cfg
    job = cfg.for_job("forward", (10.0, 100.0))
    assert not job.toe_resonance and "toe_resonance" in job.defaulted  # chosen again for that job's data
    assert RunConfig(posture="backward").with_components({}) == RunConfig(posture="backward")


def test_run_file_stores_the_choice_and_the_summary_prints_it(tiny_run_file):
    from shared_runs import read_with_config

    from bayesfoot.inference import diagnose
    from bayesfoot.inference.components import stored_choice
    from bayesfoot.inference.summary import format_summary

    idata, cfg = read_with_config(tiny_run_file)
    stored = json.loads(idata.posterior.attrs[ATTR])
    assert stored["threshold"] == BIC_THRESHOLD and set(stored["chosen"]) == {"toe_resonance", "am_discrepancy"}
    assert stored_choice(idata.posterior.attrs).chosen == stored["chosen"]
    assert cfg.toe_resonance == stored["chosen"]["toe_resonance"]  # the stored configuration is the one sampled
    assert "optional components, chosen by the least-squares fits" in format_summary(idata, diagnose(idata, cfg))


@pytest.mark.integration
def test_joint_model_sums_the_postures_and_needs_its_deviations():
    from shared_runs import joint_dataset

    ds, _ = joint_dataset()  # SYNTHETIC, from fas8 itself: no toe tissue, the model's apparent mass
    quiet = lambda line: None  # noqa: E731
    cfg, choice, fits = with_chosen_components(ds, RunConfig(posture="all"), "joint", quiet)
    assert set(choice.chosen) == {"toe_resonance", "am_discrepancy"} and not cfg.toe_resonance
    assert np.isfinite(choice.toe_delta_bic) and np.isfinite(choice.am_delta_bic)
    assert len(fits) == len(set(ds["posture"].values.tolist()))  # one start per posture
    cfg, choice, fits = with_chosen_components(ds, RunConfig(posture="all", posture_deviation=False), "joint",
                                               quiet)
    assert choice is None and fits is None and not cfg.toe_resonance and not cfg.am_discrepancy
