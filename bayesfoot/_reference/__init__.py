"""Numbers quoted from the seed thesis and the papers it cites.

``thesis.toml`` is a copy of the project's shared reference file; every table it
holds is cited there (thesis section and table numbers).
"""

import tomllib
from functools import cache
from importlib import resources
from typing import Any


@cache
def thesis() -> dict[str, Any]:
    """Return the parsed thesis reference values (read once, then cached)."""
    text = resources.files(__package__).joinpath("thesis.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)
