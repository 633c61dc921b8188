"""The pooled-against-per-chain benchmark's driver (benchmarks/mass_pooling.py): the switch it flips, its table."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import mass_pooling as bench  # noqa: E402

import bayesfoot.inference.sampling as sampling  # noqa: E402

DIAG = {"max_rhat": 1.0312, "min_ess_bulk": 161.4, "worst": "mu[k_g]", "divergences": 97,
        "tree_depth_saturation": 0.9525}


class FakeStats(dict):
    attrs = {"diagnostics": json.dumps(DIAG)}


@pytest.mark.parametrize("pool", [True, False])
def test_fit_runs_the_sampler_pooled_or_not_and_puts_it_back(monkeypatch, pool):
    original = sampling.run_chunked
    seen = []

    def calibrate(ds, cfg, progress, log):
        seen.append(sampling.run_chunked.keywords["pool"])
        return SimpleNamespace(sample_stats=FakeStats(n_steps=SimpleNamespace(mean=lambda: 248.0)),
                               posterior=SimpleNamespace(attrs={"sampling_seconds": 297.2}))

    monkeypatch.setattr(bench, "calibrate", calibrate)
    r = bench.fit(None, "fas8", "backward", 0, pool=pool)
    assert seen == [pool] and sampling.run_chunked is original
    assert bench.row("bundled/0", "pooled", r) == (
        "| bundled/0 | pooled | 297 | 1.03 | 161 (mu[k_g]) | 97 | 95.2 % | 248 |")


def test_an_unknown_variant_is_refused(capsys):
    with pytest.raises(SystemExit) as err:
        bench.main(["no_such_variant", "0"])
    assert err.value.code == 2 and "unknown variant 'no_such_variant'" in capsys.readouterr().err
