"""Element table and thesis defaults shared by the fas7 / fas8 models (MODEL.md §3, §7)."""

from __future__ import annotations

import numpy as np

from bayesfoot._reference import thesis
from bayesfoot.models.spec import Element

ELEMENTS_FAS8: tuple[Element, ...] = (
    Element("a", "ankle_body", "ankle/body joint"),
    Element("b", "midfoot_joint", "midfoot joint (segments II/III)", rotational=True),
    Element("c", "mtp_joint", "metatarsophalangeal joint (segments III/IV)", rotational=True),
    Element("d", "plantar_fascia", "plantar aponeurosis"),
    Element("e", "heel_pad", "rearfoot (heel) sole pad"),
    Element("f", "forefoot_pad", "forefoot sole pad"),
    Element("g", "toes_pad", "toes sole pad"),
    Element("h", "body_stage2", "second body stage"),
)

# The thesis reports c_f = 0 (Table 17); all parameters are sampled as logarithms,
# so the default is a small positive value, under 1 % of the heel-pad damping.
ZERO_REPLACEMENT_NS_PER_M = 1.0


def table17_params(posture: str, letters: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Thesis Table 17 (k, c) for the given element letters, zeros replaced by a small value."""
    table = thesis()["fas8"]["posture"]
    index = [ELEMENTS_FAS8_LETTERS.index(x) for x in letters]
    k = np.asarray(table[f"k_{posture}"], dtype=float)[index]
    c = np.asarray(table[f"c_{posture}"], dtype=float)[index]
    c = np.where(c == 0.0, ZERO_REPLACEMENT_NS_PER_M, c)
    return k, c


ELEMENTS_FAS8_LETTERS = tuple(e.letter for e in ELEMENTS_FAS8)
