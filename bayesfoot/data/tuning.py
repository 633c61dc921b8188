"""Tuning of the synthetic truth's population medians toward the published features.

Thesis Table 17 (``fas8`` mean single-subject fits per posture) does not
reproduce the published peak features of the area responses (with it the
ankle and heel peak below 10 Hz and the midfoot has no peak). The synthetic
truth therefore uses Table 17 shifted by one log-parameter vector
:data:`POPULATION_SHIFT`, the same for all three postures, so that the
posture differences of Table 17 are kept. The shift was found once with
:func:`tune_population_shift` (differential evolution, seed 1, within a
factor of 5 of Table 17) and is fixed here, so generating a cohort needs no
optimisation; :func:`tuning_report` states target vs achieved.

Tuning objective (neutral posture, body mass 70.1 kg, 10-160 Hz), on the
area responses of the population median (the model outputs; toes times the
population toe resonance, since the toe markers carry it):

- peak frequency of heel, ankle, midfoot, toes and peak magnitude of ankle,
  midfoot, toes, each as ``(log(x / centre) / log(high / centre))^2`` (1 at
  the edge of the published range, centre = geometric mid-range);
- the thesis notes "amplified: toes 10-160 Hz, midfoot 10-110 Hz, ankle
  10-50 Hz" as a penalty on magnitudes below 1.02 there; "heel: about 1 at
  low frequency" and "midfoot: starts near 1, peak near 75 Hz" as penalties
  on the 10 Hz values and on a midfoot maximum below 40 Hz above 0.9 times
  its peak;
- a pull toward Table 17: 0.02 per squared log-shift, and 5 per squared
  log-shift on the body chain (k_a, c_a, k_h, c_h: Matsumoto-Griffin model
  2a, which the simulated apparent mass keeps).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bayesfoot._reference import thesis
from bayesfoot.data.features import check_features, peak, published_targets
from bayesfoot.data.schema import AREAS, POSTURES
from bayesfoot.data.toe_tissue import ToeResonance, sdof_factor

#: log(tuned / Table 17), parameter order k_a..k_h, c_a..c_h (see module docstring).
POPULATION_SHIFT = np.array([
    -0.2859, 0.7012, -0.0059, 0.3212, 1.6041, -0.2301, 0.1479, 0.2075,  # k_a..k_h
    0.4176, -0.1503, 1.0565, 1.5993, 1.5438, -0.0725, -0.4869, -0.1475,  # c_a..c_h
])

TUNING_POSTURE = "neutral"
TUNING_FREQS = np.arange(10.0, 160.0 + 0.25, 0.5)
#: Published "amplified" bands (magnitude > 1) [Hz], thesis notes.
AMPLIFIED_TO_HZ = {"ankle": 50.0, "midfoot": 110.0, "toes": 160.0}
BODY_CHAIN = ("k_a", "c_a", "k_h", "c_h")
MIDFOOT_LOW_HZ = 40.0
MAX_FACTOR = 5.0


def population_medians(model) -> dict[str, np.ndarray]:
    """Per-posture population medians of the log-parameters: Table 17 + POPULATION_SHIFT."""
    return {p: model.default_log_params(p) + POPULATION_SHIFT for p in POSTURES}


def _reference_mass() -> float:
    return float(thesis()["cohort"]["mass_kg"]["mean"])


def _toe_factor(freqs: np.ndarray) -> np.ndarray:
    t = ToeResonance()
    return sdof_factor(freqs, t.fr_median_hz, t.zeta_median)


def area_curves(model, theta: np.ndarray, freqs: np.ndarray = TUNING_FREQS, fn=None,
                toe_resonance: bool = True) -> dict[str, np.ndarray]:
    """|area response| of one parameter vector (toes x the population toe resonance)."""
    fn = fn or model.response_function(TUNING_POSTURE)
    t, _ = fn(theta, _reference_mass(), freqs)
    t = np.asarray(t)
    out = {a: np.abs(t[:, i]) for i, a in enumerate(model.outputs)}
    if toe_resonance:
        out["toes"] = out["toes"] * np.abs(_toe_factor(freqs))
    return out


def _range_error(x: float, lo: float, hi: float) -> float:
    centre = np.sqrt(lo * hi)
    return float((np.log(x / centre) / np.log(hi / centre)) ** 2)


def objective(model, shift: np.ndarray, fn=None) -> float:
    """Tuning loss of a log-shift vector (module docstring)."""
    theta = model.default_log_params(TUNING_POSTURE) + shift
    c = area_curves(model, theta, fn=fn)
    loss = 0.0
    for (area, q), (lo, hi) in published_targets().items():
        f_pk, m_pk = peak(TUNING_FREQS, c[area])
        loss += _range_error(f_pk if q == "peak_hz" else m_pk, lo, hi)
    for area, f_hi in AMPLIFIED_TO_HZ.items():
        sel = TUNING_FREQS <= f_hi
        loss += 20.0 * float(np.mean(np.clip(1.02 - c[area][sel], 0.0, None) ** 2))
    loss += 5.0 * (c["heel"][0] - 1.0) ** 2 + 5.0 * (c["midfoot"][0] - 1.0) ** 2
    low = TUNING_FREQS <= MIDFOOT_LOW_HZ  # the midfoot peak must stand out of its low end
    loss += 200.0 * max(0.0, float(c["midfoot"][low].max()) - 0.9 * float(c["midfoot"].max())) ** 2
    body = [model.param_names.index(n) for n in BODY_CHAIN]
    return loss + 0.02 * float(np.sum(shift**2)) + 5.0 * float(np.sum(shift[body] ** 2))


def tune_population_shift(model, *, seed: int = 1, maxiter: int = 200) -> np.ndarray:
    """Re-run the tuning (minutes); returns the log-shift that :data:`POPULATION_SHIFT` holds."""
    import jax
    from scipy.optimize import differential_evolution

    fn = jax.jit(model.response_function(TUNING_POSTURE))
    b = np.log(MAX_FACTOR)
    res = differential_evolution(
        lambda x: objective(model, x, fn=fn), [(-b, b)] * model.n_params, seed=seed,
        popsize=10, maxiter=maxiter, polish=False, tol=1e-8, mutation=(0.5, 1.0),
        recombination=0.7, init="sobol")
    return np.asarray(res.x)


def tuning_report(model) -> dict[str, Any]:
    """Target vs achieved features of the tuned population median (neutral, 70.1 kg)."""
    table17 = model.default_log_params(TUNING_POSTURE)
    rows = {}
    for label, theta, toes in (("table17", table17, True),
                               ("tuned", table17 + POPULATION_SHIFT, True),
                               ("tuned_fas8_only", table17 + POPULATION_SHIFT, False)):
        c = area_curves(model, theta, toe_resonance=toes)
        rows[label] = [r._asdict() | {"met": r.met} for r in check_features(TUNING_FREQS, c)]
    return {
        "posture": TUNING_POSTURE,
        "body_mass_kg": _reference_mass(),
        "features": "peak of |area response| of the population median over 10-160 Hz; toes "
                    "include the population toe resonance",
        "table17": rows["table17"],
        "tuned": rows["tuned"],
        "tuned_fas8_only": rows["tuned_fas8_only"],
        "note": "tuned_fas8_only: the model's own toes output, without the unmodelled toe "
                "resonance that the synthetic toe markers carry",
        "shift_factor": dict(zip(model.param_names, np.exp(POPULATION_SHIFT).round(4).tolist(),
                                 strict=True)),
        "areas": list(AREAS),
    }
