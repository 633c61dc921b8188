"""Physical units of lab signals: a unit string -> (quantity, factor to SI).

A signal in unit ``u`` times ``factor`` is in the quantity's SI unit:
velocity in m/s, acceleration in m/s^2 (``g`` is the standard gravity
9.80665 m/s^2). Spaces are ignored and ``m/s²``, ``m/s2``, ``m/s/s`` and
``m s^-2`` all read as m/s^2; prefixes are case-sensitive (``mm`` is milli).
"""

from __future__ import annotations

from typing import NamedTuple

from bayesfoot.errors import BayesfootError

QUANTITIES = ("velocity", "acceleration")
STANDARD_GRAVITY = 9.80665  # [m/s^2]

_LENGTH = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "cm": 1e-2, "in": 0.0254}


class Unit(NamedTuple):
    """A parsed unit: its quantity and the factor that converts it to SI."""

    text: str  # as written
    quantity: str  # "velocity" or "acceleration"
    factor: float  # value [unit] * factor = value [SI]


def _normalise(text: str) -> str:
    u = text.strip().replace(" ", "").replace("²", "^2").replace("**", "^")
    for old, new in (("/s/s", "/s^2"), ("s^-2", "/s^2"), ("s^-1", "/s"), ("/s2", "/s^2"), ("/sec", "/s")):
        u = u.replace(old, new)
    return u.replace("//", "/")


def parse_unit(text: str) -> Unit:
    """Parse a velocity or acceleration unit; anything else raises BayesfootError."""
    u = _normalise(text)
    if u in ("g", "g0", "gn"):
        return Unit(text, "acceleration", STANDARD_GRAVITY)
    if u.endswith("/s^2") and u[:-4] in _LENGTH:
        return Unit(text, "acceleration", _LENGTH[u[:-4]])
    if u.endswith("/s") and u[:-2] in _LENGTH:
        return Unit(text, "velocity", _LENGTH[u[:-2]])
    raise BayesfootError(
        f"unit {text!r} is not a velocity (m/s, mm/s, um/s, in/s) or acceleration (m/s^2, mm/s^2, g)")


def si_unit(quantity: str) -> str:
    """The SI unit of a quantity ("velocity" -> "m/s", "acceleration" -> "m/s^2")."""
    if quantity not in QUANTITIES:
        raise BayesfootError(f"quantity {quantity!r} is not one of {', '.join(QUANTITIES)}")
    return "m/s" if quantity == "velocity" else "m/s^2"
