"""The report's first section (verdict, population values, fit per area), its run table generated from the stored
configuration, and labels people read. Runs are the shared tiny SYNTHETIC run, or copies of it whose stored
configuration says other components were on or off."""

import dataclasses
import json
import re
from html import escape
from html.parser import HTMLParser
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.labels import readable_label, readable_labels, readable_text, resolution_decimals
from bayesfoot.inference.run_file import read_run, write_run
from bayesfoot.reports import settings, tables, verdict
from bayesfoot.reports.report import REPORT_HTML, build_report
from bayesfoot.reports.runfile import posture_view

pytestmark = pytest.mark.timeout(900)  # the fixture run takes minutes on a loaded 2-core machine


class Sections(HTMLParser):
    """Per <section id>: its tag names in order, table header rows, image alts and class attributes."""

    def __init__(self):
        super().__init__()
        self.order, self.current, self.info = [], None, {}
        self._in_th = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.current = a["id"]
            self.order.append(self.current)
            self.info[self.current] = {"tags": [], "headers": [], "imgs": [], "classes": []}
        if self.current is None:
            return
        info = self.info[self.current]
        info["tags"].append(tag)
        if tag == "table":
            info["headers"].append([])
        if tag == "th":
            self._in_th = True
        if tag == "img":
            info["imgs"].append(a["alt"])
        if "class" in a:
            info["classes"].append(a["class"])

    def handle_endtag(self, tag):
        if tag == "th":
            self._in_th = False
        if tag == "section":
            self.current = None

    def handle_data(self, data):
        if self._in_th and self.current is not None:
            self.info[self.current]["headers"][-1].append(data)


@pytest.fixture(scope="module")
def report(run_file, tmp_path_factory):
    return build_report(run_file, tmp_path_factory.mktemp("first") / "report", log=lambda s: None)


def _sections(out) -> Sections:
    p = Sections()
    p.feed((out / REPORT_HTML).read_text(encoding="utf-8"))
    return p


def test_first_section_is_verdict_population_and_area_figure(report):
    p = _sections(report)
    first = p.info[p.order[0]]
    assert p.order[0] == "answer"
    # a 25-draw run fails its checks: the first block says so
    assert first["classes"][:2] == ["cols", "fail verdict"]
    checks, population = first["headers"][:2]
    assert checks == ["check", "value", "limit", "result"]
    assert population[:4] == ["parameter", "units", "median", "90 % interval"]
    assert first["imgs"] == ["fig_areas.png"]
    # the per-area figure appears once, and the settings come after the results
    assert sum(info["imgs"].count("fig_areas.png") for info in p.info.values()) == 1
    assert p.order.index("run") > p.order.index("diagnostics") > p.order.index("parameters")


def test_population_values_on_first_screen_match_parameter_table(report, run_file):
    html = (report / REPORT_HTML).read_text(encoding="utf-8")
    pop = tables.population_table(posture_view(read_run(run_file), "backward"), "fas8")
    answer = tables.answer_table({"backward": pop})
    assert len(answer) == len(pop) == 16
    first = html.split('<section id="answer">', 1)[1].split("</section>", 1)[0]
    for _, row in answer.iterrows():
        assert f"<td class=\"t\">{row['90 % interval']}</td>" in first
    assert tables.readable_number(164636.2) == "164\u2009600"
    assert tables.readable_number(0.0925) == "0.09250" and tables.readable_number(2.5e-5) == "2.500e-05"


def test_page_tables_fit_the_page(report):
    """No table on the page has more than 12 columns (the parameter table is split; the CSV keeps all)."""
    p = _sections(report)
    widths = [len(h) for info in p.info.values() for h in info["headers"]]
    assert max(widths) <= 12
    assert len(pd.read_csv(report / "table_parameters.csv").columns) > 12


def _variant(run_file, tmp_path, **config) -> tuple:
    """A copy of the run whose stored configuration is RunConfig(**config) (draws and groups unchanged)."""
    idata = read_run(run_file)
    cfg = RunConfig(**config)
    for g in idata.groups():
        idata[g].attrs["run_config"] = cfg.to_json()
    return write_run(idata, tmp_path / "variant.nc"), cfg


def _table(cfg: RunConfig, **attrs) -> dict:
    t = settings.run_settings_table({"run_config": cfg.to_json(), "synthetic": 1, **attrs})
    assert t["setting"].is_unique
    return dict(zip(t["setting"], t["value"]))


def test_every_config_field_has_a_row():
    shown = {f for row in settings.CONFIG_ROWS for f in row[2]}
    assert shown | set(settings.NOT_SHOWN) == {f.name for f in dataclasses.fields(RunConfig)}


def test_report_run_table_is_the_stored_configuration(run_file, tmp_path):
    """Everything off that the default turns on: the report's run table says so, from the stored config."""
    path, cfg = _variant(run_file, tmp_path, posture="backward", toe_resonance=False, am_discrepancy=False,
                         shear=False, discrepancy="none", frequency_stride=1, frf_correction=False,
                         dense_mass=False, seed=11, target_accept=0.9, max_tree_depth=6, chains=3,
                         warmup=40, draws=30, likelihood="normal")
    out = build_report(path, tmp_path / "rep", log=lambda s: None)
    csv = pd.read_csv(out / "table_run.csv", keep_default_na=False)
    rows = dict(zip(csv["setting"], csv["value"]))
    assert rows["toe resonance"] == "off" and rows["apparent-mass discrepancy"] == "off"
    assert rows["shear of the subject coordinates"] == "off"
    assert rows["residual discrepancy"].startswith("none")
    assert rows["frequency stride"] == "every bin" and rows["FRF correction"] == "off"
    assert "precision" not in rows and rows["mass matrix"].startswith("diagonal")
    assert rows["seed"] == "11" and rows["target acceptance"] == "0.9" and rows["max tree depth"] == "6"
    assert rows["chains × (warm-up + draws)"] == "3 × (40 + 30), up to 90 draws while the checks fail"
    assert rows["apparent mass"] == "fitted"
    page = (out / REPORT_HTML).read_text(encoding="utf-8")
    run = page.split('<section id="run">', 1)[1].split("</section>", 1)[0]
    for setting, value in rows.items():
        assert f"<td class=\"t\">{escape(setting)}</td><td class=\"t\">{escape(value)}</td>" in run, setting
    assert "True" not in run and "False" not in run


def test_default_run_table_shows_the_default_model(run_file):
    rows = _table(RunConfig.from_json(read_run(run_file).posterior.attrs["run_config"]))
    assert rows["apparent-mass discrepancy"] == "off" and rows["toe resonance"] == "off"
    assert rows["residual discrepancy"].startswith("gain")
    assert rows["random effects"] == "every parameter varies between subjects"
    assert rows["shear of the subject coordinates"] == "off"
    assert rows["frequency stride"] == "every 2nd bin" and rows["FRF correction"].startswith("on")
    assert rows["mass matrix"].startswith("dense block per subject")
    assert rows["apparent mass"] == "fitted" and rows["seed"] == "0"
    assert "posture deviation" not in rows  # a joint-model option, not shown for one posture


@pytest.mark.parametrize("config, expected, absent", [
    (dict(use_apparent_mass=False), {"apparent mass": "not fitted", "apparent-mass discrepancy": "off"}, []),
    (dict(toe_resonance=True, toe_resonance_per_subject=False), {"toe resonance": "on, one f_r and ζ for the cohort"},
     []),
    (dict(toe_resonance=True), {"toe resonance": "on, each subject's own f_r and ζ"}, []),
    (dict(am_discrepancy=True), {"apparent-mass discrepancy": "on: model × (1 + δ(f)), 10 cubic splines, weight "
                                                               "prior sd 0.25, shared by the subjects"}, []),
    (dict(pooled=("k_c", "c_f")), {"random effects": "every parameter varies between subjects except k_c, c_f "
                                                     "(pooled)", "shear of the subject coordinates": "on"}, []),
    (dict(exclude_areas=("toes",)), {"toe resonance": "off",
                                     "areas fitted": "all but toes (predicted, not fitted)"}, []),
    (dict(discrepancy="none"), {"residual discrepancy": "none (independent noise)"}, []),
    (dict(likelihood="student", student_df=5.0), {"likelihood": "Student-t, ν = 5"}, []),
    (dict(posture="all"), {"posture": "all postures, fitted jointly",
                           "posture deviation": "on: each subject's own deviation per posture",
                           "posture effect prior sd": "0.5 (log)"}, []),
    (dict(posture="all", posture_deviation=False), {"posture deviation": "off", "toe resonance": "off",
                                                    "shear of the subject coordinates": "off"}, []),
])
def test_run_table_follows_the_configuration(config, expected, absent):
    rows = _table(RunConfig(**config))
    for k, v in expected.items():
        assert rows[k] == v, k
    for k in absent:
        assert k not in rows


def test_data_named_without_its_directory():
    site = "/usr/lib/python3.11/site-packages/bayesfoot/data/cohort/synthetic_cohort_v1.nc"
    assert settings.data_name(site) == "bundled SYNTHETIC cohort (synthetic_cohort_v1.nc)"
    assert settings.data_name("/home/me/lab/run3.nc") == "run3.nc"
    assert settings.data_name("copy.nc", "abc", "abc").startswith("bundled SYNTHETIC cohort")
    assert settings.data_name("") == "not recorded"
    rows = _table(RunConfig(), data_source=site, data_sha256="f00")
    assert "site-packages" not in " ".join(rows.values()) and rows["sha256"] == "f00"


def test_unreadable_stored_configuration_is_one_line_error():
    with pytest.raises(settings.BayesfootError, match="stored run configuration cannot be read"):
        settings.stored_config({"run_config": json.dumps({"no_such_option": 1})})


def _posterior_with_am_delta(centres):
    return xr.Dataset({"am_delta": (("chain", "draw", "am_basis_hz", "part"), np.zeros((1, 2, len(centres), 2)))},
                      coords={"am_basis_hz": centres, "part": ["re", "im"]})


def test_frequency_labels_rounded_to_the_data_grid():
    assert resolution_decimals(np.arange(0.5, 20.01, 0.25)) == 1
    assert resolution_decimals(np.arange(10.0, 121.0, 5.0)) == 0
    assert resolution_decimals([1.0, 1.01, 1.02]) == 2
    post = _posterior_with_am_delta([1.0, 19.071428571428573])
    assert readable_label("am_delta[19.071428571428573, re]", post, 1) == "am_delta[19.1 Hz, re]"
    assert readable_label("mu[k_a]", post, 1) == "mu[k_a]"
    assert readable_label("sigma_am", post, 1) == "sigma_am"
    grid = xr.Dataset(coords={"frequency_am": np.arange(0.5, 20.01, 0.25)})
    idata = SimpleNamespace(posterior=post, observed_data=grid)
    text = "R-hat 1.200 > 1.01 (am_delta[19.071428571428573, im]); 3 divergent transitions"
    assert readable_text(text, idata) == "R-hat 1.200 > 1.01 (am_delta[19.1 Hz, im]); 3 divergent transitions"
    # rounding that would make two quantities one label keeps more decimals
    close = SimpleNamespace(posterior=_posterior_with_am_delta([19.03, 19.04]), observed_data=grid)
    assert readable_labels(["am_delta[19.03, re]", "am_delta[19.04, re]"], close) == [
        "am_delta[19.03 Hz, re]", "am_delta[19.04 Hz, re]"]


def test_diagnostics_labels_are_readable_and_grouped(report):
    dt = pd.read_csv(report / "table_diagnostics.csv")
    gain = dt[dt["site"] == "gain_sd"]  # the default's gain discrepancy, one sd per area
    assert len(gain) == 5
    assert all(re.fullmatch(r"gain_sd\[(heel|ankle|midfoot|forefoot|toes)\]", s) for s in gain["label"])
    by_site = tables.diagnostics_by_site(dt)
    assert by_site["site"].is_unique and by_site["quantities"].sum() == len(dt)
    assert by_site["worst R-hat"].is_monotonic_decreasing


def test_stored_diagnostics_preferred(run_file):
    """The verdict is the stored JSON where the run has it (here one that disagrees with the draws), else the
    diagnostics recomputed from the draws."""
    from bayesfoot.inference.verdict import stamp_diagnostics

    idata = read_run(run_file)
    first, source = verdict.run_diagnostics(idata)
    assert source == "stored" and not first.ok  # calibrate() stored the tiny run's (failed) verdict
    for group in idata.groups():
        idata[group].attrs.pop(verdict.DIAGNOSTICS_ATTR, None)  # as a run file written before verdicts were stored
    recomputed, source = verdict.run_diagnostics(idata)
    assert source == "recomputed" and recomputed.failures == first.failures
    stored = recomputed._replace(failures=("2 divergent transitions",), divergences=2)
    stamp_diagnostics(idata, stored)
    got, source = verdict.run_diagnostics(idata)
    assert source == "stored" and got.failures == ("2 divergent transitions",)
    assert verdict.verdict_text(got, idata).startswith("CONVERGENCE CHECKS FAILED: 2 divergent transitions.")
    table = verdict.checks_table(got, 5).set_index("check")
    assert table.loc["divergent transitions", "result"] == "FAIL"
    assert table.loc["draws at max tree depth 5", "value"].endswith("%")
    assert verdict.checks_table(got._replace(divergences=0), 5).set_index("check").loc[
        "divergent transitions", "result"] == "pass"
