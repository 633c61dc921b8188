"""The calibration bench's driver (benchmarks/calibration_bench.py): scoring, resuming, summary, one tiny fit."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import arviz as az
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import calibration_bench as bench  # noqa: E402

from bayesfoot.data.generators import FAMILY, simulate  # noqa: E402
from bayesfoot.inference.sampling import Diagnostics  # noqa: E402
from bayesfoot.inference.verdict import stamp_diagnostics  # noqa: E402

PARAMS = ["k_a", "k_b", "c_a"]
SUBJECTS = ["GEN01", "GEN02"]
#: the tiny cohort of the runs without a sampler: 3 subjects, coarse grids (the fit's apparent-mass discrepancy
#: needs more than its 10 basis functions' worth of apparent-mass frequencies: the real fit keeps that grid)
TINY_COHORT = ["--n-subjects", "3", "--freq-step", "10", "--freq-am-step", "2.5"]


def hand_truth() -> dict:
    return {"param_names": PARAMS, "subjects": SUBJECTS, "mu": [0.0, 1.0, 2.0], "tau": [0.1, 0.1, 0.1],
            "cohort_mean": [0.05, 1.5, 2.0], "theta": [[0.0, 1.0, 2.0], [3.0, 1.0, 2.0]]}


def hand_idata(chains=2, draws=500, seed=0, diag: Diagnostics | None = None, random_effect=(1, 1, 0)):
    """Posterior μ_j ~ N(j, 0.1²) (so μ = (0, 1, 2) is inside every 90 % interval, 1.5 is not); θ_sj ~ N(j, 0.1²)
    for both subjects (so subject 2's θ of k_a = 3 is outside); τ ~ |N(0.1, 0.02²)| (τ of c_a ≡ 0: pooled)."""
    rng = np.random.default_rng(seed)
    centre = np.arange(3.0)
    mu = centre + 0.1 * rng.standard_normal((chains, draws, 3))
    theta = centre + 0.1 * rng.standard_normal((chains, draws, 2, 3))
    tau = np.abs(0.1 + 0.02 * rng.standard_normal((chains, draws, 3))) * np.asarray(random_effect)
    idata = az.from_dict(posterior={"mu": mu, "theta": theta, "tau": tau},
                         coords={"parameter": PARAMS, "subject": SUBJECTS},
                         dims={"mu": ["parameter"], "theta": ["subject", "parameter"], "tau": ["parameter"],
                               "random_effect": ["parameter"]},
                         constant_data={"random_effect": np.asarray(random_effect)})
    if diag is not None:
        stamp_diagnostics(idata, diag)
    return idata


def diagnostics(max_rhat=1.004, ess=812.0, div=0, failures=()):
    return Diagnostics(max_rhat=max_rhat, min_ess_bulk=ess, min_ess_tail=900.0, divergences=div,
                       tree_depth_saturation=0.0, min_ebfmi=0.9, worst="mu[k_a]", failures=tuple(failures))


# --------------------------------------------------------------------------- score


def test_score_coverage_inside_and_outside():
    s = bench.score(hand_idata(diag=diagnostics()), hand_truth())
    assert s["parameters"] == PARAMS
    assert s["population_inside"] == [1, 1, 1] and s["population_coverage"] == 1.0
    assert s["cohort_mean_inside"] == [1, 0, 1] and s["cohort_mean_coverage"] == pytest.approx(2 / 3)
    # subject 2's k_a (3.0) lies far outside its interval; the other five pairs inside
    assert s["subject_coverage"] == pytest.approx(5 / 6)
    assert s["subject_coverage_per_parameter"] == [0.5, 1.0, 1.0]
    assert s["subject_coverage_random_effects"] == pytest.approx(3 / 4)
    assert s["random_effect"] == [1, 1, 0]
    # 90 % interval of N(·, 0.1²): width 2·1.645·0.1
    assert s["mu_width_median"] == pytest.approx(0.329, abs=0.03)
    assert s["theta_width_median"] == pytest.approx(0.329, abs=0.03)
    assert s["converged"] is True and s["passed"] is True and s["diagnostics"]["max_rhat"] == 1.004
    # ranks among 99 thinned draws: the truth at the centre ranks near the middle; pooled τ has none
    assert s["n_rank_draws"] == 99
    assert all(20 < r < 80 for r in s["ranks"]["mu"].values())
    assert s["ranks"]["tau"]["c_a"] is None and 10 < s["ranks"]["tau"]["k_a"] < 90
    json.dumps(s, allow_nan=False)


def test_score_truth_outside_and_not_converged():
    truth = hand_truth() | {"mu": [5.0, -5.0, 2.0], "theta": [[5.0, 1.0, 2.0], [5.0, 1.0, 2.0]]}
    s = bench.score(hand_idata(diag=diagnostics(max_rhat=1.05, failures=("R-hat 1.050 > 1.01 (mu[k_a])",))), truth)
    assert s["population_inside"] == [0, 0, 1] and s["population_coverage"] == pytest.approx(1 / 3)
    assert s["ranks"]["mu"]["k_a"] == 99 and s["ranks"]["mu"]["k_b"] == 0
    assert s["subject_coverage_per_parameter"] == [0.0, 1.0, 1.0]
    assert s["converged"] is False and s["passed"] is False
    # R-hat and ESS within limits but a divergence: not converged either
    assert bench.score(hand_idata(diag=diagnostics(div=1, failures=("1 divergent",))), truth)["converged"] is False


def test_score_aligns_by_name_and_runs_without_diagnostics():
    truth = hand_truth()
    reordered = {"param_names": PARAMS[::-1], "subjects": SUBJECTS[::-1], "mu": truth["mu"][::-1],
                 "tau": truth["tau"][::-1], "cohort_mean": truth["cohort_mean"][::-1],
                 "theta": [row[::-1] for row in truth["theta"][::-1]]}
    a, b = bench.score(hand_idata(), truth), bench.score(hand_idata(), reordered)
    for key in ("population_inside", "cohort_mean_inside", "subject_coverage_per_parameter", "ranks"):
        assert a[key] == b[key]
    assert a["diagnostics"] is None and a["converged"] is None
    # fewer than 99 draws: ranked among all of them
    assert bench.score(hand_idata(chains=1, draws=20), truth)["n_rank_draws"] == 20


def test_fit_row_reads_the_extensions_from_the_fit_log():
    scores = bench.score(hand_idata(diag=diagnostics(div=2, failures=("2 divergent",))), hand_truth())
    doc = {"variant": "n8", "seed": 3, "status": "ok", "scores": scores, "wall_seconds": 61.4,
           "run_config": {"draws": 1000},
           "fit_log": ["stage: compiling the sampler",
                       "stage: after 1000 draws per chain R-hat 1.018, bulk ESS 307 (mu[1]): going on to 1433 (max)",
                       "stage: after 1433 draws per chain R-hat 1.011, bulk ESS 437 (tau[c_a]): going on to 1792 (max)",
                       "stage: predictive (200 thinned draws)"]}
    cells = bench.fit_row(doc).strip("| ").split(" | ")
    assert cells[:3] == ["n8/3", "R-hat 1.018, ESS 307 (μ[k_b])", "1792"]
    assert cells[3] == "1.004 / 812 (μ[k_a]) / 2 / 0.0 %" and cells[4] == "no"
    assert cells[5:7] == ["3/3", f"{100 * 5 / 6:.0f} %"] and cells[-1] == "61"
    # no extension: the first draws passed, and the run ended at its draws
    plain = bench.fit_row(doc | {"fit_log": [], "scores": bench.score(hand_idata(diag=diagnostics()), hand_truth())})
    assert plain.split(" | ")[1:3] == ["passes", "1000"] and "**yes**" in plain
    table = bench.per_fit_table({"n8": [doc | {"seed": 4}, doc], "prior": [doc | {"status": "failed"}]})
    assert table[1] == "## Per fit" and [r.split(" | ")[0] for r in table[5:]] == ["| n8/3", "| n8/4"]
    assert table[3].count("|") == table[4].count("|") == table[5].count("|")
    assert bench.site_label("gain_sd[4]", PARAMS) == "gain_sd[4]"
    bare = bench.fit_row(doc | {"scores": bench.score(hand_idata(), hand_truth())})  # a run file without them
    assert bare.split(" | ")[3:5] == ["no diagnostics stored", "no"]


def test_fit_row_parses_the_line_more_draws_logs():
    from bayesfoot.inference.sampling import more_draws

    rng = np.random.default_rng(0)  # four chains of 100 draws, one shifted: R-hat far above 1.01
    mu = rng.standard_normal((4, 100, 3)) + np.array([0.0, 0.0, 0.0, 3.0])[:, None, None]
    lines: list[str] = []
    extra = more_draws({"mu": mu}, max_draws=300, log=lines.append)
    assert extra > 0 and len(lines) == 1
    doc = {"variant": "n8", "seed": 0, "fit_log": lines, "wall_seconds": 1.0,
           "scores": bench.score(hand_idata(diag=diagnostics()), hand_truth())}
    cells = bench.fit_row(doc).split(" | ")
    assert cells[1].startswith("R-hat ") and cells[1] != "passes" and cells[2] == str(100 + extra)


# --------------------------------------------------------------------------- jobs, resuming, summary


def fake_fit_job(job: dict) -> dict:
    """A job without a sampler: simulate, then score a posterior made of the truth plus a little noise."""
    spec = bench.spec_from_dict(job["spec"])
    ds, truth = simulate(spec, job["seed"])
    rng = np.random.default_rng(job["seed"])
    mu = np.asarray(truth["mu"]) + 0.05 * rng.standard_normal((2, 100, len(truth["mu"])))
    theta = np.asarray(truth["theta"]) + 0.05 * rng.standard_normal((2, 100) + np.shape(truth["theta"]))
    idata = az.from_dict(posterior={"mu": mu, "theta": theta, "tau": np.abs(mu) * 0 + np.asarray(truth["tau"])},
                         coords={"parameter": truth["param_names"], "subject": truth["subjects"]},
                         dims={"mu": ["parameter"], "theta": ["subject", "parameter"], "tau": ["parameter"]})
    stamp_diagnostics(idata, diagnostics())
    doc = {"variant": job["variant"], "seed": job["seed"], "job_hash": job["job_hash"],
           "config_hash": job["config_hash"], "spec": job["spec"],
           "overrides": job["overrides"], "command": job["command"], "status": "ok", "error": None,
           "scores": bench.score(idata, truth), "truth": truth, "wall_seconds": 1.0, "n_markers": ds.sizes["location"]}
    bench.write_json(Path(job["path"]), doc)
    return doc


def test_resume_skips_a_finished_job_and_redoes_stale_or_failed(tmp_path):
    spec = dataclasses.replace(FAMILY["gain_errors"], n_subjects=2, freq_hz=(10.0, 160.0, 30.0))
    jobs = [bench.make_job("gain_errors", k, spec, {"chains": 1}, tmp_path) for k in (0, 1)]
    calls: list[int] = []

    def job_fn(job):
        calls.append(job["seed"])
        doc = {"variant": job["variant"], "seed": job["seed"], "job_hash": job["job_hash"], "status": "ok",
               "wall_seconds": 0.0, "error": None, "scores": None}
        bench.write_json(Path(job["path"]), doc)
        return doc

    lines: list[str] = []
    bench.run_bench(jobs, workers=0, job_fn=job_fn, log=lines.append)
    assert calls == [0, 1] and (tmp_path / "gain_errors" / "seed1.json").is_file()
    assert not list(tmp_path.glob("gain_errors/.*tmp"))  # written atomically, nothing left behind
    calls.clear()
    bench.run_bench(jobs, workers=0, job_fn=job_fn, log=lines.append)
    assert calls == [] and "2 already done, 0 to run" in lines[-1]
    # another configuration (overrides) has another hash: redone; so is a failed job
    other = bench.make_job("gain_errors", 0, spec, {"chains": 2}, tmp_path)
    assert other["job_hash"] != jobs[0]["job_hash"]
    # the seeds of one configuration share its config hash; another configuration has its own
    assert jobs[0]["config_hash"] == jobs[1]["config_hash"] != other["config_hash"]
    assert jobs[0]["job_hash"] != jobs[1]["job_hash"]
    doc1 = json.loads(Path(jobs[1]["path"]).read_text()) | {"status": "failed"}
    Path(jobs[1]["path"]).write_text(json.dumps(doc1))
    bench.run_bench([other, jobs[1]], workers=0, job_fn=job_fn, log=lines.append)
    assert calls == [0, 1]
    # the hash covers the cohort spec too
    assert bench.make_job("gain_errors", 0, dataclasses.replace(spec, n_subjects=3), {"chains": 1},
                          tmp_path)["job_hash"] != jobs[0]["job_hash"]


def test_main_in_process_writes_jsons_and_summary(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["--variants", "well_specified", "toe_resonance", "--seeds", "0", "1", "--out", str(out),
            "--workers", "0", "--chains", "1", *TINY_COHORT]
    assert bench.main(argv, job_fn=fake_fit_job) == 0
    printed = capsys.readouterr().out
    assert printed.count("[bench] ") == 4 and "4/4 done" in printed
    for v in ("well_specified", "toe_resonance"):
        for k in (0, 1):
            doc = json.loads((out / v / f"seed{k}.json").read_text())
            assert doc["status"] == "ok" and doc["overrides"] == {"chains": 1} and doc["n_markers"] == 17
            assert doc["spec"]["n_subjects"] == 3 and doc["spec"]["freq_hz"] == [10.0, 160.0, 10.0]
    text = (out / "summary.md").read_text()
    assert text.splitlines()[2].startswith("Command: `python ") and "--variants well_specified" in text
    row = next(line for line in text.splitlines() if line.startswith("| well_specified |"))
    assert row.split(" | ")[1:4] == ["2", "0", "2/2"]
    assert "| toe_resonance | 2 |" in text and text in printed
    assert "Note: rows of" not in text  # two seeds of one configuration are not a mix
    # a second run skips everything; --summary-only re-reads the JSONs
    assert bench.main(argv, job_fn=fake_fit_job) == 0
    assert "0 to run" in capsys.readouterr().out
    assert bench.main(["--out", str(out), "--summary-only"]) == 0
    again = capsys.readouterr().out
    assert "--summary-only" in again.splitlines()[2] and "| toe_resonance | 2 |" in again


@pytest.mark.integration
def test_main_on_dask_worker(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["--variants", "n8", "--seeds", "3", "--out", str(out), "--workers", "1", *TINY_COHORT]
    assert bench.main(argv, job_fn=fake_fit_job) == 0
    printed = capsys.readouterr().out
    assert "Dask: 1 workers" in printed and "[bench] 1/1 done: n8 seed 3: converged" in printed
    assert json.loads((out / "n8" / "seed3.json").read_text())["status"] == "ok"


def test_prior_variant_rank_uniformity_in_summary(tmp_path):
    rng = np.random.default_rng(1)
    docs = []
    for k in range(40):
        ranks = {"mu": {p: int(rng.integers(0, 100)) for p in PARAMS},
                 "tau": {p: (int(rng.integers(0, 100)) if p != "c_a" else None) for p in PARAMS}}
        scores = bench.score(hand_idata(seed=k, diag=diagnostics()), hand_truth()) | {"ranks": ranks}
        docs.append({"variant": "prior", "seed": k, "job_hash": "h", "spec": FAMILY["prior"].to_dict(),
                     "status": "ok", "scores": scores, "wall_seconds": 2.0})
    ru = bench.rank_uniformity(docs)
    assert ru["n_replications"] == 40 and ru["n_draws"] == 99 and len(ru["tests"]) == 5
    assert ru["threshold"] == pytest.approx(0.01) and ru["uniform"] is True
    text = bench.summary_markdown({"prior": docs}, "cmd")
    assert "## Rank uniformity: prior" in text and "Bonferroni over 5 tests" in text and "| mu[k_a] | 40 |" in text
    # ranks piled at the top fail the test
    for d in docs:
        d["scores"]["ranks"]["mu"]["k_a"] = 99
    assert bench.rank_uniformity(docs)["uniform"] is False
    assert "NOT uniform" in bench.summary_markdown({"prior": docs}, "cmd")
    assert "at least 10 are needed" in bench.summary_markdown({"prior": docs[:3]}, "cmd")


def test_help_and_bad_variant(capsys):
    with pytest.raises(SystemExit) as info:
        bench.main(["--help"])
    assert info.value.code == 0 and "--summary-only" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="unknown variant"):
        bench.main(["--variants", "nope", "--out", "x", "--workers", "0"])
    assert bench.main(["--variants", "n8", "--out", "x", "--workers", "0", "--chains", "0"]) == 2
    assert "chains must be at least 1" in capsys.readouterr().err


# --------------------------------------------------------------------------- one real fit


@pytest.mark.slow  # about 2.5 minutes here (the least-squares start, the shear's mode and compiling NUTS)
def test_one_tiny_fit_end_to_end(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["--variants", "well_specified", "--seeds", "0", "--out", str(out), "--workers", "0", "--chains", "1",
            "--warmup", "20", "--draws", "20", "--predictive-draws", "10", "--n-subjects", "3", "--freq-step", "10"]
    assert bench.main(argv) == 0
    doc = json.loads((out / "well_specified" / "seed0.json").read_text())
    assert doc["status"] == "ok", doc.get("traceback")
    assert doc["run_config"]["chains"] == 1 and doc["run_config"]["warmup"] == 20
    assert doc["run_config"]["band_hz"] == [10.0, 100.0]  # otherwise the default configuration
    s = doc["scores"]
    assert len(s["population_inside"]) == 16 and s["n_subjects"] == 3 and s["n_rank_draws"] == 20
    assert s["diagnostics"] is not None and s["converged"] is False  # 20 draws cannot converge
    assert 0 <= s["population_coverage"] <= 1 and doc["wall_seconds"] > 0
    text = (out / "summary.md").read_text()
    assert any(line.startswith("| well_specified | 1 | 0 | 0/1 |") for line in text.splitlines())
