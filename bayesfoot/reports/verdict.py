"""The report's verdict: the run's convergence diagnostics (as stored in the run file, else recomputed from its
draws: :func:`bayesfoot.inference.verdict.stored_diagnostics`) and a table of the checks they passed or failed."""

from __future__ import annotations

import pandas as pd

from bayesfoot.inference.labels import readable_text
from bayesfoot.inference.sampling import DEPTH_SHARE_MAX, EBFMI_MIN, ESS_MIN, RHAT_MAX, Diagnostics
from bayesfoot.inference.verdict import DIAGNOSTICS_ATTR, parse_stored_diagnostics, stored_diagnostics


def is_stored(idata) -> bool:
    """True when the run file holds its diagnostics as the JSON that :mod:`bayesfoot.inference.verdict` writes
    (older files hold none, or ``str(dict)``, and their verdict is recomputed from the draws)."""
    return parse_stored_diagnostics(str(idata.posterior.attrs.get(DIAGNOSTICS_ATTR, ""))) is not None


def run_diagnostics(idata) -> tuple[Diagnostics, str]:
    """(diagnostics, where they come from: "stored" or "recomputed") by the one reader,
    :func:`bayesfoot.inference.verdict.stored_diagnostics`."""
    return stored_diagnostics(idata), "stored" if is_stored(idata) else "recomputed"


def _result(ok: bool) -> str:
    return "pass" if ok else "FAIL"


def checks_table(diag: Diagnostics, max_tree_depth: int | None) -> pd.DataFrame:
    """One row per convergence check: what it measures, the run's value, the limit, pass or FAIL."""
    depth = f"at max tree depth {max_tree_depth}" if max_tree_depth else "at max tree depth"
    rows = [
        ("R-hat, worst", f"{diag.max_rhat:.3f}", f"≤ {RHAT_MAX}", _result(diag.max_rhat <= RHAT_MAX)),
        ("bulk ESS, lowest", f"{diag.min_ess_bulk:.0f}", f"≥ {ESS_MIN:.0f}", _result(diag.min_ess_bulk >= ESS_MIN)),
        ("divergent transitions", f"{diag.divergences}", "0", _result(diag.divergences == 0)),
        (f"draws {depth}", f"{100 * diag.tree_depth_saturation:.1f} %", f"≤ {100 * DEPTH_SHARE_MAX:.0f} %",
         _result(diag.tree_depth_saturation <= DEPTH_SHARE_MAX)),
        ("E-BFMI, lowest", f"{diag.min_ebfmi:.2f}", f"≥ {EBFMI_MIN}", _result(diag.min_ebfmi >= EBFMI_MIN)),
    ]
    return pd.DataFrame(rows, columns=["check", "value", "limit", "result"])


def verdict_text(diag: Diagnostics, idata) -> str:
    """One line: converged, or which checks failed (labels as people read them)."""
    if diag.ok:
        return (f"CONVERGED: every check passed (R-hat ≤ {RHAT_MAX}, bulk ESS ≥ {ESS_MIN:.0f}, no divergent "
                f"transitions, ≤ {100 * DEPTH_SHARE_MAX:.0f} % of draws at the maximum tree depth, "
                f"E-BFMI ≥ {EBFMI_MIN}).")
    failed = "; ".join(readable_text(f, idata) for f in diag.failures)
    return f"CONVERGENCE CHECKS FAILED: {failed}. Do not interpret these results."
