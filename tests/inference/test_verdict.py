"""The convergence verdict stored in every run file, and its one reader (bayesfoot.inference.verdict)."""

import json
import math

import arviz as az
import numpy as np
import pytest
from shared_runs import read_with_config

from bayesfoot.errors import BayesfootError
from bayesfoot.inference import diagnose
from bayesfoot.inference.sampling import Diagnostics
from bayesfoot.inference.verdict import (
    ACCEPT_FLAG,
    DIAGNOSTICS_ATTR,
    checked_diagnostics,
    diagnostics_dict,
    refusal_message,
    stamp_diagnostics,
    stored_diagnostics,
    verdict_line,
)

FAILED = Diagnostics(max_rhat=1.08, min_ess_bulk=35.0, min_ess_tail=math.nan, divergences=26,
                     tree_depth_saturation=0.0, min_ebfmi=0.9, worst="mu[k_a]",
                     failures=("R-hat 1.080 > 1.01 (mu[k_a])", "26 divergent transitions"))


def _same(a: Diagnostics, b: Diagnostics) -> None:
    for k in Diagnostics._fields:
        va, vb = getattr(a, k), getattr(b, k)
        if isinstance(va, float):
            assert va == pytest.approx(vb, nan_ok=True), k
        else:
            assert va == vb, k


def _hand_made() -> az.InferenceData:
    """A posterior without sampler statistics (not a sampler's output)."""
    return az.from_dict(posterior={"mu": np.zeros((1, 4, 2))}, dims={"mu": ["parameter"]})


def test_calibrate_stores_the_verdict_as_json_on_every_group(tiny_run_file):
    idata, cfg = read_with_config(tiny_run_file)
    text = idata.posterior.attrs[DIAGNOSTICS_ATTR]
    assert all(idata[g].attrs[DIAGNOSTICS_ATTR] == text for g in idata.groups())
    stored = json.loads(text)
    assert stored["ok"] is False and stored["failures"]  # 25 draws cannot pass the ESS check
    _same(stored_diagnostics(idata), diagnose(idata, cfg))


@pytest.mark.parametrize("old", ["legacy", "none"])
def test_older_run_files_are_diagnosed_from_their_draws(tiny_run_file, old):
    idata, cfg = read_with_config(tiny_run_file)
    expected = diagnose(idata, cfg)
    for g in idata.groups():
        if old == "legacy":
            idata[g].attrs[DIAGNOSTICS_ATTR] = str(expected._replace(max_rhat=9.0)._asdict())  # the str(dict) form
        else:
            del idata[g].attrs[DIAGNOSTICS_ATTR]
    _same(stored_diagnostics(idata), expected)  # recomputed, not read from the str(dict)


def test_json_round_trip_keeps_non_finite_values_and_failures():
    idata = _hand_made()
    stamp_diagnostics(idata, FAILED)
    assert json.loads(idata.posterior.attrs[DIAGNOSTICS_ATTR])["min_ess_tail"] is None  # strict JSON: no NaN
    back = stored_diagnostics(idata)
    _same(back, FAILED)
    assert not back.ok and diagnostics_dict(back)["ok"] is False


def test_a_run_without_any_verdict():
    idata = _hand_made()
    with pytest.raises(BayesfootError, match="hand.nc: no convergence diagnostics stored") as err:
        stored_diagnostics(idata, "hand.nc")
    assert "\n" not in str(err.value)
    assert stored_diagnostics(idata, missing_ok=True) is None
    assert checked_diagnostics(idata, "hand.nc") is None
    assert "not checked" in verdict_line(None)


def test_refusal_names_the_checks_and_the_override():
    idata = _hand_made()
    stamp_diagnostics(idata, FAILED)
    with pytest.raises(BayesfootError) as err:
        checked_diagnostics(idata, "run_backward.nc", purpose="design from it")
    msg = str(err.value)
    assert msg == refusal_message("run_backward.nc", FAILED, "design from it")
    assert msg.startswith("run_backward.nc failed its convergence checks: R-hat 1.080 > 1.01 (mu[k_a]); "
                          "26 divergent transitions;") and f"use {ACCEPT_FLAG} to design from it anyway" in msg
    assert checked_diagnostics(idata, "run_backward.nc", accept_failed_run=True).failures == FAILED.failures
    assert verdict_line(FAILED).startswith("FAILED its convergence checks: R-hat 1.080")
    passed = FAILED._replace(failures=())
    stamp_diagnostics(idata, passed)
    assert checked_diagnostics(idata, "x").ok and verdict_line(passed) == "passed its convergence checks"
