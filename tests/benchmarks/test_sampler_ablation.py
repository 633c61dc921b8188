"""The sampler ablation benchmark's driver (benchmarks/sampler_ablation.py): the switches it flips, its table."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import sampler_ablation as bench  # noqa: E402

import bayesfoot.inference.layout as layout  # noqa: E402
import bayesfoot.inference.sampling as sampling  # noqa: E402

DIAG = {"max_rhat": 1.0312, "min_ess_bulk": 161.4, "worst": "mu[k_g]", "divergences": 97,
        "tree_depth_saturation": 0.9525}


class FakeStats(dict):
    attrs = {"diagnostics": json.dumps(DIAG)}


@pytest.mark.parametrize("mode", ["default", "per-chain", "no-pairs"])
def test_fit_removes_one_part_and_puts_it_back(monkeypatch, mode):
    original_chunked, original_pairs = sampling.run_chunked, layout.additive_pairs
    seen = []

    def calibrate(ds, cfg, progress, log):
        pooled = getattr(sampling.run_chunked, "keywords", {}).get("pool", True)
        paired = layout.additive_pairs(np.array([[1.0, 0.5], [0.0, 0.1]]), np.zeros(2), ("k_a", "k_b")) != ()
        seen.append((pooled, paired))
        return SimpleNamespace(sample_stats=FakeStats(n_steps=SimpleNamespace(mean=lambda: 248.0)),
                               posterior=SimpleNamespace(attrs={"sampling_seconds": 297.2}))

    monkeypatch.setattr(bench, "calibrate", calibrate)
    r = bench.fit(None, "fas8", "backward", 0, mode)
    assert seen == [(mode != "per-chain", mode != "no-pairs")]
    assert sampling.run_chunked is original_chunked and layout.additive_pairs is original_pairs
    assert bench.row("bundled/0", mode, r) == (
        f"| bundled/0 | {mode} | 297 | 1.03 | 161 (mu[k_g]) | 97 | 95.2 % | 248 |")


def test_an_unknown_variant_is_refused(capsys):
    with pytest.raises(SystemExit) as err:
        bench.main(["no_such_variant", "0"])
    assert err.value.code == 2 and "unknown variant 'no_such_variant'" in capsys.readouterr().err
