"""The convergence verdict of a run, stored once in the run file and read back by every consumer.

:func:`~bayesfoot.inference.calibrate` (and ``calibrate_joint``) compute
:func:`~bayesfoot.inference.sampling.diagnose` and store it on every group as the attribute
``diagnostics``: a JSON object with the fields of :class:`~bayesfoot.inference.sampling.Diagnostics`
(non-finite numbers as null), ``failures`` as a list, and ``ok``. :func:`stored_diagnostics` is the
one reader. Older run files hold ``str(dict)`` there, or nothing: their verdict is recomputed from the
posterior and sampler statistics in the file (the same :func:`diagnose`, with the run's
``max_tree_depth``); a file with no sampler statistics (made by hand, not sampled) has no verdict.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence

import arviz as az

from bayesfoot.errors import BayesfootError
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.sampling import Diagnostics, diagnose

DIAGNOSTICS_ATTR = "diagnostics"
#: the command-line flag that lets a command use a run that failed its convergence checks
ACCEPT_FLAG = "--accept-failed-run"
#: ``max_tree_depth`` when the run's configuration does not say (RunConfig's default)
DEFAULT_MAX_TREE_DEPTH = RunConfig.max_tree_depth


def diagnostics_dict(diag: Diagnostics) -> dict:
    """JSON-ready diagnostics: the fields (NaN, ±∞ → None), ``failures`` as a list, and ``ok``."""
    d = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in diag._asdict().items()}
    return d | {"failures": list(diag.failures), "ok": diag.ok}


def stamp_diagnostics(idata: az.InferenceData, diag: Diagnostics) -> Diagnostics:
    """Store ``diag`` as JSON in the ``diagnostics`` attribute of every group of ``idata``; returns it."""
    text = json.dumps(diagnostics_dict(diag), allow_nan=False)
    for group in idata.groups():
        idata[group].attrs[DIAGNOSTICS_ATTR] = text
    return diag


def parse_stored_diagnostics(text: str) -> Diagnostics | None:
    """Diagnostics from the stored JSON, or None when ``text`` is not that (the older ``str(dict)`` form)."""
    try:
        d = json.loads(text)
    except (json.JSONDecodeError, TypeError):
        return None
    if not isinstance(d, dict) or not set(Diagnostics._fields) <= set(d):
        return None
    values = {k: (math.nan if d[k] is None else d[k]) for k in Diagnostics._fields}
    return Diagnostics(**(values | {"failures": tuple(str(f) for f in d["failures"]),
                                    "divergences": int(values["divergences"]), "worst": str(values["worst"])}))


def _max_tree_depth(idata: az.InferenceData) -> int:
    try:
        cfg = json.loads(idata.posterior.attrs.get("run_config", "{}"))
    except json.JSONDecodeError:
        cfg = {}
    return int(cfg.get("max_tree_depth") or DEFAULT_MAX_TREE_DEPTH)


def stored_diagnostics(idata: az.InferenceData, name: str = "run file", missing_ok: bool = False
                       ) -> Diagnostics | None:
    """The run's convergence diagnostics: as stored, else recomputed from its draws (see the module doc).

    A run with neither (no sampler statistics) raises a one-line :class:`BayesfootError` beginning with ``name``,
    or with ``missing_ok`` gives None.
    """
    text = idata.posterior.attrs.get(DIAGNOSTICS_ATTR, "") if "posterior" in idata.groups() else ""
    stored = parse_stored_diagnostics(text)
    if stored is not None:
        return stored
    stats = idata.sample_stats if "sample_stats" in idata.groups() else None
    if stats is None or not {"diverging", "n_steps", "energy"} <= set(stats.data_vars):
        if missing_ok:
            return None
        raise BayesfootError(f"{name}: no convergence diagnostics stored and no sampler statistics to compute them "
                             "from (not written by 'bayesfoot sample'?)")
    from types import SimpleNamespace

    return diagnose(idata, SimpleNamespace(max_tree_depth=_max_tree_depth(idata)))


def verdict_words(ok: bool | None, failures: Sequence[str] = ()) -> str:
    """``passed its convergence checks``, ``FAILED its convergence checks: R-hat …; 26 divergent …``, or (``ok``
    None) that it has none."""
    if ok is None:
        return "has no convergence diagnostics (not checked)"
    if ok:
        return "passed its convergence checks"
    return "FAILED its convergence checks: " + "; ".join(failures)


def verdict_line(diag: Diagnostics | None) -> str:
    """:func:`verdict_words` of ``diag`` (None: a run without diagnostics)."""
    return verdict_words(None) if diag is None else verdict_words(diag.ok, diag.failures)


def refusal_message(name: str, diag: Diagnostics, purpose: str = "use it") -> str:
    """One line refusing a run that failed its checks, naming them and the override flag."""
    return f"{name} failed its convergence checks: {'; '.join(diag.failures)}; use {ACCEPT_FLAG} to {purpose} anyway"


def checked_diagnostics(idata: az.InferenceData, name: str, accept_failed_run: bool = False,
                        purpose: str = "use it") -> Diagnostics | None:
    """The run's diagnostics (None where it has none); a :class:`BayesfootError` (:func:`refusal_message`) when
    it failed them, unless ``accept_failed_run``."""
    diag = stored_diagnostics(idata, name, missing_ok=True)
    if diag is not None and not diag.ok and not accept_failed_run:
        raise BayesfootError(refusal_message(name, diag, purpose))
    return diag
