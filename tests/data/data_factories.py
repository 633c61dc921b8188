"""Small datasets and recordings for the data and CLI tests."""

from __future__ import annotations

import numpy as np
import pandas as pd

from bayesfoot.data import MARKERS, apparent_mass, build_dataset, transmissibility
from bayesfoot.data import sweep as sw


def make_dataset(n_subjects=2, postures=("neutral",), markers=MARKERS, n_freq=11, am=True):
    """A valid schema dataset with smooth fake responses."""
    f = np.linspace(10.0, 160.0, n_freq)
    rng = np.random.default_rng(0)
    shape = (n_subjects, len(postures), len(markers), n_freq)
    t = (1.0 + 0.1 * rng.normal(size=shape)) * np.exp(-1j * f / 100.0)
    coh = np.clip(0.9 + 0.05 * rng.normal(size=shape), 0, 1)
    f_am = np.arange(0.5, 20.01, 0.25)
    am_values = (1.0 + 0.0j) * np.ones((n_subjects, len(postures), f_am.size)) if am else None
    return build_dataset(
        transmissibility=t, coherence=coh, frequency=f,
        subjects=[f"P{i:02d}" for i in range(n_subjects)], postures=list(postures),
        locations=list(markers),
        anthropometry={"body_mass_kg": np.linspace(60, 80, n_subjects),
                       "height_cm": np.full(n_subjects, 175.0), "sex": ["F"] * n_subjects},
        apparent_mass=am_values, frequency_am=f_am if am else None,
        attrs={"title": "test data"},
    )


def write_tables(ds, tmp_path, form="polar_deg", am=True):
    """Long-format CSV tables of a schema dataset (what a lab would export)."""
    t = transmissibility(ds).to_dataframe(name="t").reset_index()
    coh = ds["coherence"].to_dataframe().reset_index()["coherence"]
    table = pd.DataFrame({"subject": t["subject"], "posture": t["posture"],
                          "marker": t["location"], "frequency_hz": t["frequency"]})
    if form == "polar_deg":
        table["magnitude"] = np.abs(t["t"])
        table["phase_deg"] = np.degrees(np.angle(t["t"]))
    elif form == "polar_rad":
        table["magnitude"] = np.abs(t["t"])
        table["phase_rad"] = np.angle(t["t"])
    else:
        table["real"], table["imag"] = t["t"].to_numpy().real, t["t"].to_numpy().imag
    table["coherence"] = coh
    paths = {"t": tmp_path / "transmissibility.csv", "s": tmp_path / "subjects.csv"}
    table.to_csv(paths["t"], index=False)
    subjects = pd.DataFrame({"subject": ds["subject"].values,
                             "body_mass_kg": ds["body_mass_kg"].values,
                             "height_cm": ["175", ""][: ds.sizes["subject"]],
                             "sex": ds["sex"].values})
    subjects.to_csv(paths["s"], index=False)
    if am:
        a = apparent_mass(ds).to_dataframe(name="a").reset_index()
        pd.DataFrame({"subject": a["subject"], "posture": a["posture"],
                      "frequency_hz": a["frequency_am"], "real": a["a"].to_numpy().real,
                      "imag": a["a"].to_numpy().imag}).to_csv(tmp_path / "am.csv", index=False)
        paths["a"] = tmp_path / "am.csv"
    return paths


# ---- raw recordings (sweep through a known FRF)
CFG = sw.SweepConfig(fs=512.0, duration_s=20.0)
SUBJECTS = {"S1": {"body_mass_kg": 70.0, "height_cm": np.nan, "foot_length_cm": np.nan,
                   "age_years": np.nan, "sex": "M"}}


def known_frf(f, fn=40.0, zeta=0.15):
    s = 2j * np.pi * f / (2 * np.pi * fn)
    return (1 + 2 * zeta * s) / (1 + 2 * zeta * s + s**2)


def signals(fn=40.0, seed=0):
    """Plate velocity and acceleration, marker velocities H1 (known FRF) and M4 (= plate)."""
    rng = np.random.default_rng(seed)
    x = sw.sine_sweep(CFG)
    f = sw.fft_freqs(CFG)
    xs = np.fft.rfft(x, CFG.n_fft)
    h = np.stack([known_frf(f, fn), np.ones_like(f)])
    white = np.stack([sw.white_spectrum(rng, CFG) for _ in range(2)])
    y = sw.record(xs, h, np.full(f.size, 1e-12), white, CFG)
    acc = np.fft.irfft(xs * 2j * np.pi * f, CFG.n_fft)[: CFG.n_samples]
    t = np.arange(CFG.n_samples) / CFG.fs
    return t, x, acc, y


def write_csv(path, plate="plate_velocity", extra=None, fn=40.0):
    t, x, acc, y = signals(fn)
    cols = {"time_s": t, plate: x if plate == "plate_velocity" else acc, "H1": y[0], "m4": y[1]}
    cols.update(extra or {})
    pd.DataFrame(cols).to_csv(path, index=False)
    return path


GRID = np.arange(12.0, 150.0 + 0.5, 1.0)  # clear of the sweep's fade-in at 10 Hz
