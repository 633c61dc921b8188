"""The synthetic reference cohort: a known truth, simulated like the seed study's measurements.

Steps (docs/data.md, "The synthetic cohort"):

1. anthropometry of 21 subjects (6 F, 15 M) whose sample mean and SD
   (ddof = 1) equal the published ones exactly (draws are standardised);
2. per-posture population medians of the 16 ``fas8`` log-parameters
   (thesis Table 17 shifted by the documented tuning of :mod:`.tuning`),
   subject random effects shared across postures plus small
   posture-specific deviations;
3. the model's five outputs mapped to the 24 markers with smooth complex
   marker deviations that average to exactly 1 within each area, markers of
   no area interpolated from their neighbours, and an unmodelled soft-tissue
   resonance (110-140 Hz) multiplying the toe markers;
4. for every subject, posture and marker a 51 s sine sweep filtered
   through that response plus LDV noise (:mod:`.sweep`), and H1 and
   coherence estimated from the time series (:func:`.frf.h1_frf`);
5. apparent mass from Matsumoto-Griffin model 2a with subject variability
   plus measurement noise.

Random numbers come from streams keyed by (seed, purpose, subject, ...),
so a subset of subjects or markers reproduces the full cohort's values for
those subjects and markers (anthropometry excepted: it is standardised over
the subjects drawn).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import Any

import numpy as np
import xarray as xr

from bayesfoot import __version__
from bayesfoot._jax import float64
from bayesfoot._reference import thesis
from bayesfoot.data import sweep as sw
from bayesfoot.data.cohort_config import (
    DEFAULT_SEED,
    FINE_DF,
    FREQS,
    FREQS_AM,
    GENERATOR,
    MODEL,
    N_SUBJECTS,
    TOE_MARKERS,
    CohortConfig,
)
from bayesfoot.data.frf import h1_frf
from bayesfoot.data.schema import AREAS, MARKER_AREA, MARKERS, POSTURES, build_dataset
from bayesfoot.data.toe_tissue import sdof_factor
from bayesfoot.data.tuning import POPULATION_SHIFT, population_medians, tuning_report
from bayesfoot.errors import BayesfootError

# Random-stream purposes (part of the seed; changing them changes every cohort).
_ANTHRO, _EFFECTS, _MARKERS, _TOES, _AM, _NOISE = range(1, 7)


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, *key]))


# ------------------------------------------------------------------ anthropometry
def _standardise(x: np.ndarray, mean: float, sd: float) -> np.ndarray:
    if x.size < 2:
        return np.full(x.shape, mean)
    return mean + sd * (x - x.mean()) / x.std(ddof=1)


def anthropometry(seed: int, n: int = N_SUBJECTS) -> dict[str, np.ndarray]:
    """Subject sex, age, height, mass, foot length with the published mean and SD.

    Height, mass and foot length are correlated and larger for men; age is
    right-skewed (a student cohort). Each variable is standardised so that its
    sample mean and SD (ddof = 1) equal thesis.toml [cohort]; draws are
    repeated until every value is plausible (age >= 18 y, mass >= 45 kg,
    height >= 150 cm, foot length >= 21 cm). With n != 21 the sex split is
    scaled (rounded) from 6 F / 15 M.
    """
    ref = thesis()["cohort"]
    rng = _rng(seed, _ANTHRO)
    n_f = int(round(n * ref["female"] / ref["participants"]))
    for _ in range(1000):
        sex = np.array(["F"] * n_f + ["M"] * (n - n_f))[rng.permutation(n)]
        male = (sex == "M").astype(float)
        size = male * 1.2 + rng.normal(0.0, 0.8, n)  # latent body size
        out = {
            "sex": sex,
            "age_years": _standardise(rng.gamma(2.0, 1.0, n), **_ms(ref["age_years"])),
            "height_cm": _standardise(size + rng.normal(0, 0.4, n), **_ms(ref["height_cm"])),
            "body_mass_kg": _standardise(size + rng.normal(0, 0.7, n), **_ms(ref["mass_kg"])),
            "foot_length_cm": _standardise(size + rng.normal(0, 0.4, n),
                                           **_ms(ref["foot_length_cm"])),
        }
        if (out["age_years"].min() >= 18 and out["body_mass_kg"].min() >= 45
                and out["height_cm"].min() >= 150 and out["foot_length_cm"].min() >= 21):
            return out
    raise BayesfootError(f"synthetic cohort: no plausible anthropometry for seed {seed}")


def _ms(d: dict) -> dict[str, float]:
    return {"mean": float(d["mean"]), "sd": float(d["sd"])}


# ------------------------------------------------------------------ ground truth
def subject_log_params(cfg: CohortConfig, mu: dict[str, np.ndarray], n_params: int) -> np.ndarray:
    """theta[s, p] = mu_p + shared subject effect + posture deviation, (S, P, n_params)."""
    n_el = n_params // 2
    tau = np.r_[np.full(n_el, cfg.effects.subject_sd_k), np.full(n_el, cfg.effects.subject_sd_c)]
    out = np.empty((cfg.n_subjects, len(cfg.postures), n_params))
    for s in range(cfg.n_subjects):
        rng = _rng(cfg.seed, _EFFECTS, s)
        shared = rng.normal(size=n_params) * tau
        per_posture = rng.normal(size=(len(POSTURES), n_params)) * cfg.effects.posture_sd
        for j, p in enumerate(cfg.postures):
            out[s, j] = mu[p] + shared + per_posture[POSTURES.index(p)]
    return out


def marker_deviation_params(cfg: CohortConfig) -> np.ndarray:
    """(S, 24, 4) draws of (a, b, phi, psi) for every thesis marker."""
    d = cfg.deviation
    sd = np.array([d.sd_gain, d.sd_gain_slope, d.sd_phase, d.sd_phase_slope])
    return np.stack([_rng(cfg.seed, _MARKERS, s).normal(size=(len(MARKERS), 4)) * sd
                     for s in range(cfg.n_subjects)])


def toe_resonance_params(cfg: CohortConfig) -> tuple[np.ndarray, np.ndarray]:
    """(S, 24) resonance frequency [Hz] (NaN for non-toe markers) and (S,) damping ratio."""
    t = cfg.toes
    fr = np.full((cfg.n_subjects, len(MARKERS)), np.nan)
    zeta = np.empty(cfg.n_subjects)
    toe_idx = [MARKERS.index(m) for m in TOE_MARKERS]
    for s in range(cfg.n_subjects):
        rng = _rng(cfg.seed, _TOES, s)
        f_s = np.clip(t.fr_median_hz * np.exp(rng.normal() * t.fr_sd), t.fr_min_hz, t.fr_max_hz)
        zeta[s] = t.zeta_median * np.exp(rng.normal() * t.zeta_sd)
        fr[s, toe_idx] = f_s * np.exp(rng.normal(size=len(toe_idx)) * t.fr_marker_sd)
    return fr, zeta


def marker_responses(
    t_model: np.ndarray,
    freqs: np.ndarray,
    deviation: np.ndarray | None,
    toe_fr: np.ndarray | None,
    toe_zeta: float,
    p2_fraction: float = 0.5,
) -> np.ndarray:
    """Map the 5 model outputs (F, 5) to the 24 markers (24, F), thesis marker order.

    Area markers: output x deviation (normalised to mean 1 within the area);
    T*P2: mean of toes and forefoot outputs; M3, L3: mean of midfoot and
    ankle outputs (each x its deviation); toe markers (T*P1, and T*P2 by
    ``p2_fraction``) x the soft-tissue resonance. ``deviation=None``: no
    deviations; ``toe_fr=None``: no resonance.
    """
    out_idx = {a: i for i, a in enumerate(AREAS)}
    f = np.asarray(freqs, dtype=np.float64)
    s = np.clip((f - 10.0) / 150.0, 0.0, 1.0)
    if deviation is None:
        dev = np.ones((len(MARKERS), f.size), dtype=complex)
    else:
        a, b, phi, psi = (deviation[:, i, None] for i in range(4))
        dev = (1 + a + b * s) * np.exp(1j * (phi + psi * s))
        for area in AREAS:
            idx = [i for i, m in enumerate(MARKERS) if MARKER_AREA[m] == area]
            dev[idx] /= dev[idx].mean(axis=0)
    resp = np.empty((len(MARKERS), f.size), dtype=complex)
    for i, m in enumerate(MARKERS):
        area = MARKER_AREA[m]
        if area:
            base = t_model[:, out_idx[area]]
        elif m in ("M3", "L3"):
            base = 0.5 * (t_model[:, out_idx["midfoot"]] + t_model[:, out_idx["ankle"]])
        else:  # T*P2
            base = 0.5 * (t_model[:, out_idx["toes"]] + t_model[:, out_idx["forefoot"]])
        resp[i] = base * dev[i]
        if toe_fr is not None and np.isfinite(toe_fr[i]):
            r = sdof_factor(f, toe_fr[i], toe_zeta)
            resp[i] *= r if area == "toes" else 1 + p2_fraction * (r - 1)
    return resp


def model_responses(theta: np.ndarray, masses: np.ndarray, postures, freqs) -> np.ndarray:
    """fas8 outputs for every subject and posture: theta (S, P, 16) -> (S, P, F, 5) complex."""
    import jax

    from bayesfoot.models import get_model

    m = get_model(MODEL)
    out = []
    for j, p in enumerate(postures):
        fn = jax.vmap(m.response_function(p), in_axes=(0, 0, None))
        t, _ = fn(np.asarray(theta[:, j]), np.asarray(masses, dtype=float), np.asarray(freqs))
        out.append(np.asarray(t))
    return np.stack(out, axis=1)


def apparent_mass_params(cfg: CohortConfig) -> np.ndarray:
    """(S, P, 6) model 2a parameters (k1, c1, m1, k2, c2, m2), normalised per kg."""
    from bayesfoot.models import mg2a_defaults

    base = mg2a_defaults()
    a = cfg.am
    factor = dict(a.posture_k_factor)
    out = np.empty((cfg.n_subjects, len(cfg.postures), 6))
    for s in range(cfg.n_subjects):
        rng = _rng(cfg.seed, _AM, s)
        z = rng.normal(size=6)
        zp = rng.normal(size=(len(POSTURES), 2))
        for j, p in enumerate(cfg.postures):
            kp = factor[p] * np.exp(zp[POSTURES.index(p)] * a.posture_sd)
            out[s, j] = [
                base["k1"] * np.exp(z[0] * a.sd_k) * kp[0],
                base["c1"] * np.exp(z[1] * a.sd_c),
                base["m1"] * np.exp(z[2] * a.sd_m1),
                base["k2"] * np.exp(z[3] * a.sd_k) * kp[1],
                base["c2"] * np.exp(z[4] * a.sd_c),
                base["m2"] * np.exp(z[5] * a.sd_m2),
            ]
    return out


def simulate_apparent_mass(cfg: CohortConfig, params: np.ndarray) -> np.ndarray:
    """Noisy normalised apparent mass (S, P, F_am) from model 2a parameters (S, P, 6)."""
    from bayesfoot.models import mg2a_apparent_mass

    names = ("k1", "c1", "m1", "k2", "c2", "m2")
    out = np.empty(params.shape[:2] + (FREQS_AM.size,), dtype=complex)
    for s in range(params.shape[0]):
        rng = _rng(cfg.seed, _AM, s, 1)
        noise = rng.normal(size=(len(POSTURES), 2, 2, FREQS_AM.size))
        for j, p in enumerate(cfg.postures):
            am = np.asarray(mg2a_apparent_mass(FREQS_AM, **dict(zip(names, params[s, j],
                                                                   strict=True))))
            nz = noise[POSTURES.index(p)]
            rel = cfg.am.noise_rel * (nz[0, 0] + 1j * nz[0, 1]) / np.sqrt(2)
            ab = cfg.am.noise_abs * (nz[1, 0] + 1j * nz[1, 1]) / np.sqrt(2)
            out[s, j] = am * (1 + rel) + ab
    return out


# ------------------------------------------------------------------ measurement chain
def target_coherence(cfg: CohortConfig, marker: str, f: np.ndarray) -> np.ndarray:
    """Design coherence of a marker (NoiseModel)."""
    n = cfg.noise
    c = np.full(f.shape, n.coherence)
    if marker in n.low_markers:
        drop = 1.0 / (1.0 + np.exp(-(f - n.drop_hz) / n.drop_width_hz))
        c = c - (n.coherence - n.coherence_low) * drop
    return c


def _noise_psd(cfg: CohortConfig, h_ref: np.ndarray, f: np.ndarray, markers) -> np.ndarray:
    sxx = sw.sweep_psd(f, cfg.sweep)
    psd = np.empty((len(markers), f.size))
    for i, m in enumerate(markers):
        c = target_coherence(cfg, m, f)
        psd[i] = cfg.noise.floor**2 + sxx * np.abs(h_ref[i]) ** 2 * (1 - c) / c
    return psd


def simulate_h1(
    cfg: CohortConfig,
    responses: np.ndarray,
    f_fine: np.ndarray,
    noise_psd: np.ndarray,
    subject: int,
    posture: str,
) -> tuple[np.ndarray, np.ndarray]:
    """H1 and coherence (L, F) for one subject/posture from simulated sweep records.

    ``responses``: true marker responses (L, F_fine) on ``f_fine`` (from
    FINE_DF upwards); DC is 1. ``noise_psd``: (L, n_fft) on the FFT grid.
    """
    sc = cfg.sweep
    f_fft = sw.fft_freqs(sc)
    grid = np.r_[0.0, f_fine]
    h = sw.interp_complex(f_fft, grid, np.concatenate(
        [np.ones((responses.shape[0], 1)), responses], axis=1))
    p = POSTURES.index(posture)
    x_spectrum = np.fft.rfft(sw.sine_sweep(sc), sc.n_fft)
    white = np.stack([sw.white_spectrum(_rng(cfg.seed, _NOISE, subject, p, MARKERS.index(m)), sc)
                      for m in cfg.markers])
    y = sw.record(x_spectrum, h, noise_psd, white, sc)
    plate_white = sw.white_spectrum(_rng(cfg.seed, _NOISE, subject, p, len(MARKERS)), sc)
    plate = sw.record(x_spectrum, np.ones(f_fft.size),
                      np.full(f_fft.size, cfg.noise.plate_floor**2), plate_white, sc)
    est = h1_frf(plate, y, sc.fs, resolution_hz=cfg.welch_resolution_hz,
                 overlap=cfg.welch_overlap, window=cfg.welch_window, freqs=FREQS)
    return est.h, est.coherence


# ------------------------------------------------------------------ the cohort
@float64
def simulate_cohort(seed: int = DEFAULT_SEED, *, config: CohortConfig | None = None) -> xr.Dataset:
    """Simulate the synthetic reference cohort (schema dataset, ``synthetic=1``).

    Args:
        seed: random seed (ignored when ``config`` is given; use ``config.seed``).
        config: full configuration; default ``CohortConfig(seed=seed)``.

    Returns:
        Dataset with transmissibility/coherence (subject, posture, marker, 10-160 Hz
        at 1 Hz), per-subject apparent mass (0.5-20 Hz at 0.25 Hz), anthropometry and
        the ground truth in JSON attributes (see :func:`cohort_truth`).
    """
    from bayesfoot.models import get_model

    cfg = config or CohortConfig(seed=seed)
    cfg.check()
    model = get_model(MODEL)
    anthro = anthropometry(cfg.seed, cfg.n_subjects)
    masses = anthro["body_mass_kg"]
    mu = population_medians(model)
    theta = subject_log_params(cfg, mu, model.n_params)
    dev = marker_deviation_params(cfg)
    toe_fr, toe_zeta = toe_resonance_params(cfg)

    f_fine = np.arange(1, int(round(cfg.sweep.fs / 2 / FINE_DF)) + 1) * FINE_DF
    # one batch: the subjects, then the population median at the mean body mass
    ref_mass = float(thesis()["cohort"]["mass_kg"]["mean"])
    t_all = model_responses(
        np.concatenate([theta, np.stack([mu[p] for p in cfg.postures])[None]]),
        np.r_[masses, ref_mass], cfg.postures, f_fine)  # (S + 1, P, Ff, 5)
    t_model, t_ref = t_all[:-1], t_all[-1]
    f_fft = sw.fft_freqs(cfg.sweep)  # starts at 0 Hz, where the sweep PSD is 0
    keep = [MARKERS.index(m) for m in cfg.markers]
    ref_fr = np.where([m in TOE_MARKERS for m in MARKERS], cfg.toes.fr_median_hz, np.nan)

    shape = (cfg.n_subjects, len(cfg.postures), len(cfg.markers), FREQS.size)
    t_est = np.empty(shape, dtype=complex)
    coh = np.empty(shape)
    for j, p in enumerate(cfg.postures):
        h_ref = marker_responses(t_ref[j], f_fine, None, ref_fr, cfg.toes.zeta_median,
                                 cfg.toes.p2_fraction)[keep]
        psd = _noise_psd(cfg, sw.interp_complex(f_fft, f_fine, h_ref), f_fft, cfg.markers)
        for s in range(cfg.n_subjects):
            resp = marker_responses(t_model[s, j], f_fine, dev[s], toe_fr[s], toe_zeta[s],
                                    cfg.toes.p2_fraction)[keep]
            t_est[s, j], coh[s, j] = simulate_h1(cfg, resp, f_fine, psd, s, p)

    am_params = apparent_mass_params(cfg)
    am = simulate_apparent_mass(cfg, am_params)
    truth = _truth(cfg, model, mu, theta, masses, dev, toe_fr, toe_zeta, am_params)
    attrs = {
        "title": "SYNTHETIC reference cohort (simulated, not measurements of people)",
        "source": ("simulated by bayesfoot from a documented ground truth (fas8 model, "
                   "thesis Table 17 tuned to the published peak features); see docs/data.md"),
        "synthetic": 1,
        "generator": f"{GENERATOR} (bayesfoot {__version__})",
        "seed": int(cfg.seed),
        "frf_estimator": "H1 = Sxy/Sxx with ordinary coherence",
        "frf_welch": (f"window={cfg.welch_window}, resolution={cfg.welch_resolution_hz:g} Hz, "
                      f"overlap={cfg.welch_overlap:g}, detrend=constant"),
        "sweep": (f"exponential sine sweep {cfg.sweep.f0:g}-{cfg.sweep.f1:g} Hz, "
                  f"{cfg.sweep.duration_s:g} s, {1000 * cfg.sweep.peak_velocity:g} mm/s peak, "
                  f"sampled at {cfg.sweep.fs:g} Hz"),
        "truth": json.dumps(truth, sort_keys=True),
        "config": json.dumps(asdict(cfg), sort_keys=True),
    }
    return build_dataset(
        transmissibility=t_est, coherence=coh, frequency=FREQS,
        subjects=[f"S{i + 1:02d}" for i in range(cfg.n_subjects)], postures=cfg.postures,
        locations=cfg.markers, anthropometry=anthro, apparent_mass=am, frequency_am=FREQS_AM,
        attrs=attrs,
    )


def _truth(cfg, model, mu, theta, masses, dev, toe_fr, toe_zeta, am_params) -> dict[str, Any]:
    def rounded(a):
        return np.round(np.asarray(a, dtype=float), 12).tolist()

    return {
        "model": MODEL,
        "param_names": list(model.param_names),
        "postures": list(cfg.postures),
        "subjects": [f"S{i + 1:02d}" for i in range(cfg.n_subjects)],
        "population_log_median": {p: rounded(mu[p]) for p in cfg.postures},
        "population_shift_vs_table17": rounded(POPULATION_SHIFT),
        "subject_log_params": rounded(theta),
        "body_mass_kg": rounded(masses),
        "random_effects": asdict(cfg.effects),
        "marker_deviation": {"markers": list(MARKERS), "columns": ["a", "b", "phi", "psi"],
                             "values": rounded(dev), **asdict(cfg.deviation)},
        "toe_resonance": {"fr_hz": [[None if np.isnan(x) else round(float(x), 9) for x in row]
                                    for row in toe_fr],
                          "zeta": rounded(toe_zeta), **asdict(cfg.toes)},
        "apparent_mass_mg2a": {"columns": ["k1", "c1", "m1", "k2", "c2", "m2"],
                               "values": rounded(am_params), **asdict(cfg.am)},
        "noise": asdict(cfg.noise),
        "tuning_report": tuning_report(model),
    }


