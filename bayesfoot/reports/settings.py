"""The report's run table, generated from the resolved :class:`~bayesfoot.inference.config.RunConfig` stored in
the run file (``run_config``), so that it states what ran.

Every field of RunConfig is read by one row of :data:`CONFIG_ROWS` (a row may leave itself out where the
option does not apply, e.g. the joint model's options on one posture); the data and provenance rows come from
the run's other attributes.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import PurePath

import pandas as pd

from bayesfoot.data.cohort_config import COHORT_FILE
from bayesfoot.errors import BayesfootError
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.summary import bundled_cohort_sha256

#: (section, setting, RunConfig fields read, value from the configuration, or None to leave the row out)
Row = tuple[str, str, tuple[str, ...], Callable[[RunConfig], str | None]]
COLUMNS = ["section", "setting", "value"]


def on_off(flag: bool) -> str:
    return "on" if flag else "off"


def _joint(c: RunConfig) -> bool:
    return c.posture == "all"


def _posture(c: RunConfig) -> str:
    return "all postures, fitted jointly" if _joint(c) else c.posture


def _stride(c: RunConfig) -> str:
    return "every bin" if c.frequency_stride == 1 else f"every {c.frequency_stride}nd bin" if (
        c.frequency_stride == 2) else f"every {c.frequency_stride}th bin"


def _areas(c: RunConfig) -> str:
    if not c.exclude_areas:
        return "all areas"
    return f"all but {', '.join(c.exclude_areas)} (predicted, not fitted)"


def _likelihood(c: RunConfig) -> str:
    return "normal" if c.likelihood == "normal" else f"Student-t, ν = {c.student_df:g}"


def _discrepancy(c: RunConfig) -> str:
    return {"none": "none (independent noise)",
            "gain": "gain: a complex gain error per subject and area"}[c.discrepancy]


def _am_discrepancy(c: RunConfig) -> str:
    if not c.am_discrepancy:
        return "off"
    return (f"on: model × (1 + δ(f)), {c.am_discrepancy_basis} cubic splines, weight prior sd "
            f"{c.am_discrepancy_sd:g}, shared by the subjects" + (" of a posture" if _joint(c) else ""))


def _toes(c: RunConfig) -> str:
    if not c.toe_resonance:
        return "off"
    return "on, each subject's own f_r and ζ" if c.toe_resonance_per_subject else "on, one f_r and ζ for the cohort"


def _random_effects(c: RunConfig) -> str:
    if not c.pooled:
        return "every parameter varies between subjects"
    return f"every parameter varies between subjects except {', '.join(c.pooled)} (pooled)"


def _mass(c: RunConfig) -> str:
    if not c.dense_mass:
        text = "diagonal"
    else:
        text = "dense block per subject, " + ("dense population block" if c.dense_population
                                             else "population sites diagonal")
    return text + (", regularised (NumPyro shrinkage)" if c.regularize_mass else ", not regularised")


def _init(c: RunConfig) -> str:
    if c.init == "prior":
        return "from the prior"
    return "from the noise-weighted least-squares fits"


def _extra(c: RunConfig) -> str | None:
    return ", ".join(f"{k} = {v}" for k, v in sorted(c.extra.items())) if c.extra else None


CONFIG_ROWS: tuple[Row, ...] = (
    ("model", "model", ("model",), lambda c: c.model),
    ("model", "posture", ("posture",), _posture),
    ("model", "band", ("band_hz",), lambda c: f"{c.band_hz[0]:g}–{c.band_hz[1]:g} Hz"),
    ("model", "frequency stride", ("frequency_stride",), _stride),
    ("model", "areas fitted", ("exclude_areas",), _areas),
    ("model", "apparent mass", ("use_apparent_mass",), lambda c: "fitted" if c.use_apparent_mass else "not fitted"),
    ("model", "toe resonance", ("toe_resonance", "toe_resonance_per_subject"), _toes),
    ("model", "apparent-mass discrepancy", ("am_discrepancy", "am_discrepancy_basis", "am_discrepancy_sd"),
     _am_discrepancy),
    ("model", "random effects", ("pooled",), _random_effects),
    ("model", "posture deviation", ("posture_deviation",),
     lambda c: ("on: each subject's own deviation per posture" if c.posture_deviation else "off")
     if _joint(c) else None),
    ("model", "posture effect prior sd", ("posture_effect_scale",),
     lambda c: f"{c.posture_effect_scale:g} (log)" if _joint(c) else None),
    ("likelihood", "likelihood", ("likelihood", "student_df"), _likelihood),
    ("likelihood", "residual discrepancy", ("discrepancy",), _discrepancy),
    ("likelihood", "FRF correction", ("frf_correction",),
     lambda c: "on: E[H1] of the model where the data give the H1 kernel moments" if c.frf_correction else "off"),
    ("priors", "prior bound factor n", ("prior_n",), lambda c: f"{c.prior_n:g} (μ's 95 % interval V0/n … n·V0)"),
    ("priors", "subject spread τ prior", ("tau_scale",), lambda c: f"HalfNormal({c.tau_scale:g}) on log scale"),
    ("priors", "noise prior", ("sigma_scale",), lambda c: f"HalfNormal({c.sigma_scale:g})"),
    ("sampler", "chains × (warm-up + draws)", ("chains", "warmup", "draws", "max_draws"),
     lambda c: f"{c.chains} × ({c.warmup} + {c.draws})"
     + (f", up to {c.max_draws} draws while the checks fail" if c.max_draws > c.draws else "")),
    ("sampler", "target acceptance", ("target_accept",), lambda c: f"{c.target_accept:g}"),
    ("sampler", "max tree depth", ("max_tree_depth",), lambda c: str(c.max_tree_depth)),
    ("sampler", "mass matrix", ("dense_mass", "dense_population", "regularize_mass"), _mass),
    ("sampler", "shear of the subject coordinates", ("shear",), lambda c: on_off(c.shear)),
    ("sampler", "start", ("init",), _init),
    ("sampler", "seed", ("seed",), lambda c: str(c.seed)),
    ("sampler", "predictive draws", ("predictive_draws",), lambda c: str(c.predictive_draws)),
    ("sampler", "other options", ("extra",), _extra),
)
#: RunConfig fields no row shows: which options were left at their defaults (the table shows the resolved values)
NOT_SHOWN = ("defaulted",)


def stored_config(attrs: dict) -> RunConfig:
    """The run's resolved configuration from its ``run_config`` attribute, JSON text or decoded (one-line error when
    absent or unreadable)."""
    stored = attrs.get("run_config")  # the JSON text, or decoded already (runfile.run_attrs)
    if not stored:
        raise BayesfootError("run file: no stored run configuration (attribute 'run_config')")
    try:
        return RunConfig.from_json(json.dumps(stored) if isinstance(stored, dict) else str(stored))
    except (TypeError, ValueError) as exc:
        raise BayesfootError(f"run file: stored run configuration cannot be read ({exc})") from None


def data_name(source: str, sha256: str = "", bundled_sha256: str | None = None) -> str:
    """The data by name: the bundled SYNTHETIC cohort as such (its file name, or its sha256 equal to
    ``bundled_sha256``), else the file's name without its directories."""
    name = PurePath(source.replace("\\", "/")).name if source else ""
    if name == COHORT_FILE or (bundled_sha256 is not None and sha256 == bundled_sha256):
        return f"bundled SYNTHETIC cohort ({name or COHORT_FILE})"
    return name or "not recorded"


def config_rows(cfg: RunConfig) -> list[tuple[str, str, str]]:
    """(section, setting, value) of every configuration row that applies."""
    rows = []
    for section, setting, _, value in CONFIG_ROWS:
        v = value(cfg)
        if v is not None:
            rows.append((section, setting, v))
    return rows


def data_rows(attrs: dict) -> list[tuple[str, str, str]]:
    """(section, setting, value) of the data attributes."""
    synthetic = bool(int(attrs.get("synthetic", 0)))
    sha = str(attrs.get("data_sha256", ""))
    rows = [("data", "data", data_name(str(attrs.get("data_source", "")), sha, bundled_cohort_sha256())),
            ("data", "title", str(attrs.get("data_title", "")) or "–"),
            ("data", "sha256", str(attrs.get("data_sha256", "")) or "not recorded"),
            ("data", "synthetic", "yes: SYNTHETIC data, not measurements of people" if synthetic else "no")]
    return rows


def provenance_rows(attrs: dict) -> list[tuple[str, str, str]]:
    """(section, setting, value) of the version and timings."""
    rows = [("run", "bayesfoot version", str(attrs.get("bayesfoot_version", "")) or "not recorded")]
    for key, label in (("sampling_seconds", "sampling time"), ("total_seconds", "total time")):
        if key in attrs:
            rows.append(("run", label, f"{float(attrs[key]):.0f} s"))
    return rows


def run_settings_table(attrs: dict) -> pd.DataFrame:
    """The run table: data, provenance and every setting of the stored configuration."""
    cfg = stored_config(attrs)
    return pd.DataFrame(data_rows(attrs) + config_rows(cfg) + provenance_rows(attrs), columns=COLUMNS)
