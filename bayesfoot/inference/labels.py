"""Labels a person reads for the quantities ArviZ names ``var[coord, coord]``.

ArviZ writes every coordinate in full, so a frequency coordinate reads ``am_delta[19.071428571428573, re]``.
:func:`readable_label` writes frequencies to the precision the data's frequency grid resolves, with their unit
(``am_delta[19.1 Hz, re]``); :func:`readable_text` does the same for every such label inside a sentence (the
failure lines of :func:`bayesfoot.inference.sampling.diagnose`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable

import numpy as np
import xarray as xr

SAMPLE_DIMS = ("chain", "draw")
#: an ArviZ label: a variable name, optionally followed by its coordinates in brackets
LABEL = re.compile(r"\b([A-Za-z_][A-Za-z0-9_]*)\[([^\[\]]*)\]")
#: decimals never exceed this, however fine the grid
MAX_DECIMALS = 6


def is_frequency_dim(dim: str) -> bool:
    """True for a coordinate in Hz: ``frequency*`` or ``*_hz`` (e.g. ``am_basis_hz``)."""
    return dim.startswith("frequency") or dim.endswith("_hz")


def resolution_decimals(grid_hz: Iterable[float]) -> int:
    """Decimals that resolve the grid's smallest spacing Δf: ceil(−log10 Δf), at least 0.

    Δf = 1 Hz gives 0 (``19 Hz``), 0.25 Hz gives 1 (``19.1 Hz``), 0.01 Hz gives 2; a grid of fewer than two
    distinct points gives 1.
    """
    f = np.unique(np.asarray(list(grid_hz), dtype=float))
    if f.size < 2:
        return 1
    step = float(np.min(np.diff(f)))
    return int(min(MAX_DECIMALS, max(0, math.ceil(-math.log10(step) - 1e-9))))


def data_decimals(idata) -> int:
    """Decimals the run's data grids resolve: the finest of the observed frequency grids (transmissibility and
    apparent mass); 1 without any."""
    obs = getattr(idata, "observed_data", None)
    grids = [obs[c].values for c in ("frequency", "frequency_am") if obs is not None and c in obs.coords]
    return max((resolution_decimals(g) for g in grids if np.size(g) > 1), default=1)


def format_coordinate(value: str, frequency: bool, decimals: int) -> str:
    """One coordinate as written in a label: a frequency rounded to ``decimals`` with its unit, else as is."""
    if not frequency:
        return value
    try:
        return f"{float(value):.{decimals}f} Hz"
    except ValueError:
        return value


def _split(label: str) -> tuple[str, list[str]] | None:
    m = LABEL.fullmatch(label.strip())
    if m is None:
        return None
    return m.group(1), [k.strip() for k in m.group(2).split(",")]


def _frequency_flags(posterior: xr.Dataset | None, name: str, n: int) -> list[bool]:
    if posterior is not None and name in posterior:
        dims = [d for d in posterior[name].dims if d not in SAMPLE_DIMS]
        if len(dims) == n:
            return [is_frequency_dim(d) for d in dims]
    return [False] * n


def readable_label(label: str, posterior: xr.Dataset | None = None, decimals: int = 1) -> str:
    """``label`` with its frequency coordinates (dims of ``posterior[var]`` named as :func:`is_frequency_dim`)
    rounded to ``decimals`` and given in Hz; other labels unchanged."""
    parts = _split(label)
    if parts is None:
        return label
    name, keys = parts
    flags = _frequency_flags(posterior, name, len(keys))
    return f"{name}[{', '.join(format_coordinate(k, f, decimals) for k, f in zip(keys, flags))}]"


def readable_labels(labels: Iterable[str], idata) -> list[str]:
    """:func:`readable_label` of each label at the run's data resolution (:func:`data_decimals`), with more
    decimals where rounding would give two different quantities the same label."""
    labels = list(labels)
    post = getattr(idata, "posterior", None)
    decimals = data_decimals(idata)
    while True:
        out = [readable_label(s, post, decimals) for s in labels]
        if len(set(out)) == len(set(labels)) or decimals >= MAX_DECIMALS:
            return out
        decimals += 1


def readable_text(text: str, idata) -> str:
    """``text`` with every ArviZ label in it written as :func:`readable_label` at the run's data resolution."""
    post = getattr(idata, "posterior", None)
    decimals = data_decimals(idata)
    return LABEL.sub(lambda m: readable_label(m.group(0), post, decimals), text)
