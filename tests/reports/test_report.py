"""``bayesfoot report``: every figure and table present, well-formed self-contained HTML, banner, coverage.

The run is tiny (far from converged); these tests check the report machinery and
that its numbers are computed correctly, not the quality of the fit.
"""

import base64
import json
import re
from html.parser import HTMLParser

import arviz as az
import numpy as np
import pandas as pd
import pytest

from bayesfoot.cli import main
from bayesfoot.errors import BayesfootError
from bayesfoot.models import get_model
from bayesfoot.reports import figures, tables
from bayesfoot.reports.report import REPORT_HTML, build_report
from bayesfoot.reports.runfile import posture_view

pytestmark = pytest.mark.timeout(900)  # stall guard; a loaded 2-core machine needs minutes for the fixture run

SINGLE_FIGURES = ["fig_areas.png", "fig_subjects_magnitude.png", "fig_subjects_phase.png", "fig_apparent_mass.png",
                  "fig_correlations.png", "fig_prior_posterior.png", "fig_diagnostics.png"]
SINGLE_TABLES = ["table_coverage.csv", "table_epsilon.csv", "table_parameters.csv", "table_noise.csv",
                 "table_correlations.csv", "table_diagnostics.csv", "table_sampler.csv", "table_run.csv"]
#: tables on the page: the checks and the population values first, the parameters, and the diagnostics in two each
N_PAGE_TABLES = len(SINGLE_TABLES) + 4
VOID = {"meta", "img", "br", "hr", "input", "link", "col", "area", "base", "wbr", "source"}


class StrictParser(HTMLParser):
    """Collects tags and checks that every non-void element is closed in order."""

    def __init__(self):
        super().__init__()
        self.stack, self.errors, self.tags, self.imgs, self.text = [], [], [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        if tag == "img":
            self.imgs.append(dict(attrs))
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unexpected </{tag}>, open: {self.stack[-3:]}")
        else:
            self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def parse(path):
    p = StrictParser()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


@pytest.fixture(scope="module")
def report_dir(run_file, tmp_path_factory):
    return build_report(run_file, tmp_path_factory.mktemp("rep") / "report", log=lambda s: None)


def test_every_figure_and_table_present(report_dir):
    for name in SINGLE_FIGURES:
        data = (report_dir / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    for name in SINGLE_TABLES:
        df = pd.read_csv(report_dir / name)
        assert len(df) > 0, name
    listed = json.loads((report_dir / "run.json").read_text())["files"]
    assert sorted(listed) == sorted(SINGLE_FIGURES + SINGLE_TABLES + [REPORT_HTML])
    assert not list(report_dir.parent.glob(".*tmp*"))  # no temporary directory left behind


def test_html_well_formed_self_contained_with_banner(report_dir):
    p = parse(report_dir / REPORT_HTML)
    assert not p.errors and not p.stack
    assert [t for t, _ in p.tags[:2]] == ["html", "head"]
    # every figure embedded (the same bytes as the PNG file), nothing loaded from elsewhere
    assert len(p.imgs) == len(SINGLE_FIGURES)
    for img in p.imgs:
        assert img["src"].startswith("data:image/png;base64,")
        assert base64.b64decode(img["src"].split(",", 1)[1]) == (report_dir / img["alt"]).read_bytes()
    assert not any(t in ("script", "link", "iframe") for t, _ in p.tags)
    assert not any(v.startswith(("http:", "https:", "//")) for _, a in p.tags for v in a.values() if v)
    text = " ".join(p.text)
    assert "SYNTHETIC DATA: results describe a file marked synthetic" in text  # the tests' own cohort, named
    assert sum(1 for t, a in p.tags if t == "div" and a.get("class") == "banner") == 1
    # every table is shown, with its CSV linked
    n_tables = sum(1 for t, _ in p.tags if t == "table")
    assert n_tables == N_PAGE_TABLES
    linked = {a["href"] for t, a in p.tags if t == "a" and not a.get("href", "#").startswith("#")}
    assert linked == set(SINGLE_TABLES)
    assert "CONVERGENCE CHECKS FAILED" in text  # a 25-draw run cannot pass, and the report says so


def test_coverage_numbers(report_dir, run_file):
    cov = pd.read_csv(report_dir / "table_coverage.csv")
    assert list(cov["area"]) == ["heel", "ankle", "midfoot", "forefoot", "toes", "all areas"]
    for col in ("coverage 50%", "coverage 90%"):
        assert cov[col].between(0, 1).all()
    assert (cov["coverage 90%"] >= cov["coverage 50%"]).all()
    obs = az.from_netcdf(run_file).observed_data
    n_points = 2 * obs.sizes["subject"] * obs.sizes["frequency"]
    assert (cov["points"].iloc[:5] == n_points).all() and cov["points"].iloc[5] == 5 * n_points


def test_coverage_function_known_answers():
    rng = np.random.default_rng(1)
    rep = rng.standard_normal((2000, 4000))
    same = rng.standard_normal(4000)
    assert tables.coverage(same, rep, 0.9).mean() == pytest.approx(0.9, abs=0.02)
    assert tables.coverage(same, rep, 0.5).mean() == pytest.approx(0.5, abs=0.03)
    assert tables.coverage(same + 10.0, rep, 0.9).mean() == 0.0
    assert tables.coverage(0.1 * same, rep, 0.9).mean() == 1.0


def test_epsilon_against_direct_computation(run_file):
    idata = az.from_netcdf(run_file)
    view = posture_view(idata, "backward")
    eps = tables.epsilon_table(view).set_index("area")
    pp, obs = idata.posterior_predictive, idata.observed_data
    t_obs = (obs["transmissibility_re"] + 1j * obs["transmissibility_im"]).transpose("subject", "frequency", "area")
    model = (pp["t_cohort_mean_re"] + 1j * pp["t_cohort_mean_im"]).astype(complex)
    model = model.sel(frequency_full=obs["frequency"].values).mean(("chain", "draw")).transpose("frequency_full",
                                                                                             "area")
    direct = np.sqrt(np.mean(np.abs(model.values - t_obs.values.mean(0)) ** 2, axis=0))
    np.testing.assert_allclose(eps["cohort: eps of posterior mean"].iloc[:5], direct, rtol=1e-10)
    assert (eps["cohort: eps 5%"] <= eps["cohort: eps 95%"]).all()
    assert "apparent mass" in eps.index


def test_population_table_against_thesis_values(report_dir):
    pop = pd.read_csv(report_dir / "table_parameters.csv")
    m = get_model("fas8")
    assert list(pop["parameter"]) == list(m.param_names)
    k, c = m.default_params("backward")  # thesis Table 17, the prior centres
    np.testing.assert_allclose(pop["thesis V0"], np.concatenate([k, c]), rtol=1e-5)
    assert (pop["5%"] <= pop["median"]).all() and (pop["median"] <= pop["95%"]).all()
    assert (pop["contraction mu"] <= 1).all()
    pooled = pop["subject effect"] == "pooled"
    assert pop.loc[pooled, "tau median"].isna().all() and pop.loc[~pooled, "tau median"].gt(0).all()
    assert set(pop["data inform mu"]) <= {"yes", "no"}


def test_diagnostics_figure_labels_match_arviz(run_file):
    idata = az.from_netcdf(run_file)
    dt = tables.diagnostics_table(idata)
    for label in dt["quantity"].head(6):
        x = figures.quantity_draws(idata.posterior, label)
        assert x.shape == (idata.posterior.sizes["chain"], idata.posterior.sizes["draw"])
        # bulk ESS, not R-hat: with an odd number of draws ArviZ's az.rhat and az.summary fold the tail R-hat about
        # different medians (one drops the middle draw first), so their R-hats can differ for the same draws
        assert np.isclose(float(az.ess(x, method="bulk")), dt.set_index("quantity").loc[label, "ESS bulk"], rtol=1e-6)


def test_joint_posture_report(joint_run_file, tmp_path):
    out = build_report(joint_run_file, tmp_path / "joint", log=lambda s: None)
    for p in ("neutral", "forward", "backward"):
        for name in SINGLE_FIGURES[:5] + SINGLE_TABLES[:5]:
            stem, ext = name.rsplit(".", 1)
            assert (out / f"{stem}_{p}.{ext}").exists(), f"{stem}_{p}.{ext}"
    assert (out / "fig_posture_change.png").exists()
    ch = pd.read_csv(out / "table_posture_change.csv")
    assert set(ch["contrast"]) == {"forward vs neutral", "backward vs neutral"}
    assert ch["P(change > 0)"].between(0, 1).all()
    # the hand-built joint run shifts forward by +0.15 and backward by -0.1 (log) in both μ and the prior centre
    fwd = ch[ch["contrast"] == "forward vs neutral"]
    np.testing.assert_allclose(fwd["median %"], 100 * np.expm1(0.15), rtol=1e-5)
    np.testing.assert_allclose(fwd["thesis %"], 100 * np.expm1(0.15), rtol=1e-5)
    assert (fwd["P(change > 0)"] == 1.0).all()
    p = parse(out / REPORT_HTML)
    assert not p.errors and not p.stack
    assert len(p.imgs) == 3 * 5 + 3  # per posture 5 figures; prior/posterior, posture change, diagnostics


def test_cli_report_and_replacement_without_banner(run_file, tmp_path, capsys):
    out = tmp_path / "cli_report"
    assert main(["report", str(run_file), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SYNTHETIC" in text and str(out / REPORT_HTML) in text
    assert (out / REPORT_HTML).exists()
    # a second report into the same directory replaces the first whole; made from (nominally) measured
    # data it carries no banner
    idata = az.from_netcdf(run_file)
    for g in idata.groups():
        idata[g].attrs["synthetic"] = 0
    real = tmp_path / "real.nc"
    idata.to_netcdf(str(real))
    (out / "stale.png").write_bytes(b"x")
    assert main(["report", str(real), "--out", str(out)]) == 0
    assert "SYNTHETIC" not in capsys.readouterr().out
    assert not (out / "stale.png").exists() and (out / REPORT_HTML).exists()
    html_text = (out / REPORT_HTML).read_text()
    assert "SYNTHETIC DATA" not in html_text and 'class="banner"' not in html_text


@pytest.mark.parametrize("make_bad, message", [
    (lambda d: d / "missing.nc", "run file not found"),
    (lambda d: (d / "junk.nc").write_bytes(b"not netcdf") and d / "junk.nc", "cannot be read"),
])
def test_cli_report_bad_run_file(tmp_path, capsys, make_bad, message):
    bad = make_bad(tmp_path)
    assert main(["report", str(bad), "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_refuses_foreign_output_directory(run_file, tmp_path):
    foreign = tmp_path / "mydata"
    foreign.mkdir()
    (foreign / "precious.txt").write_text("keep")
    with pytest.raises(BayesfootError, match="not a bayesfoot output"):
        build_report(run_file, foreign, log=lambda s: None)
    assert [f.name for f in foreign.iterdir()] == ["precious.txt"]


def test_failure_leaves_earlier_report_untouched(run_file, tmp_path, monkeypatch, report_dir):
    out = tmp_path / "rep"
    out.mkdir()
    (out / REPORT_HTML).write_text("<html>earlier</html>")

    def boom(*a, **k):
        raise RuntimeError("figure failed")

    monkeypatch.setattr(figures, "correlation_figure", boom)
    with pytest.raises(RuntimeError, match="figure failed"):
        build_report(run_file, out, log=lambda s: None)
    assert (out / REPORT_HTML).read_text() == "<html>earlier</html>"
    assert [f.name for f in tmp_path.iterdir()] == ["rep"]  # no temporary directory left


def test_report_missing_group_is_one_line_error(run_file, tmp_path):
    idata = az.from_netcdf(run_file)
    del idata.posterior_predictive
    bad = tmp_path / "nopp.nc"
    idata.to_netcdf(str(bad))
    with pytest.raises(BayesfootError, match=re.escape("missing group(s) posterior_predictive")):
        build_report(bad, tmp_path / "r", log=lambda s: None)


def test_population_table_shows_omega_of_a_posture_deviation_run(joint_cli_run_file, run_file):
    """The shared joint run has ``--posture-deviation``: each posture's table gives ω's median and 90 % interval
    for the random-effect parameters, and none for the pooled ones."""
    from bayesfoot.inference.run_file import read_run

    idata = read_run(joint_cli_run_file)
    pop = tables.population_table(posture_view(idata, "forward"), "fas8")
    omega = idata.posterior["omega"].stack(s=("chain", "draw")).values  # (P, n)
    random = (pop["subject effect"] == "random").values
    assert random.any() and not random.all()
    np.testing.assert_allclose(pop.loc[random, "omega median"], np.median(omega[random], axis=1))
    np.testing.assert_allclose(pop.loc[random, "omega 95%"], np.quantile(omega[random], 0.95, axis=1))
    assert pop.loc[~random, ["omega 5%", "omega median", "omega 95%"]].isna().all().all()
    assert "omega median" not in tables.population_table(posture_view(az.from_netcdf(run_file), "backward"), "fas8")
