"""Write an insole design: design.json, reduction.csv, tradeoff.csv and figures (each file atomically)."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import numpy as np

from bayesfoot import __version__
from bayesfoot._files import atomic_write
from bayesfoot.design.materials import CATALOGUE, LOAD_SHARE
from bayesfoot.design.optimise import DesignResult, design_material, predictive_bands
from bayesfoot.errors import BayesfootError
from bayesfoot.models import get_model
from bayesfoot.models.insole import REGIONS


def design_record(result: DesignResult, tradeoff: list[dict] | None = None) -> dict:
    """JSON-ready description of the design and its posterior benefit."""
    cfg, run = result.config, result.run
    mat = design_material(cfg) if cfg.material in CATALOGUE else None
    notes = (["SYNTHETIC: the run file was fitted to synthetic data"] if run.synthetic else []) + (
        [f"{run.convergence_note}; designed from it with --accept-failed-run: do not rely on it"]
        if run.failed_checks else [])
    return {
        "synthetic": run.synthetic,
        "note": "; ".join(notes),
        "convergence": convergence_record(run),
        "run_file": run.path, "model": run.model, "posture": run.posture, "model_band_hz": list(run.band_hz),
        "target": cfg.target, "band_hz": list(cfg.band_hz), "weighting": cfg.weighting,
        "metric": "weighted r.m.s. |T| over the band (flat input spectrum); w = 1 when weighting is none",
        "material": cfg.material, "material_class": mat._asdict() if mat else None,
        "per_region_material": cfg.per_region_material, "regions": list(REGIONS),
        "design": result.design, "variables": dict(zip(result.space.names, result.x.tolist())),
        "constraints": {
            "thickness_mm": list(cfg.thickness_mm), "max_compression_mm": cfg.max_compression_mm,
            "max_strain": cfg.max_strain if result.strain is not None else None, "risk_alpha": cfg.risk_alpha,
            "compression_mm": result.compression_mm.tolist(),
            "strain": None if result.strain is None else result.strain.tolist(),
            "body_mass_kg": run.mean_body_mass_kg, "load_share": LOAD_SHARE.tolist(),
            "contact_area_m2": list(cfg.area_m2),
        },
        "posterior": {
            "n_draws_optimised": cfg.n_draws, "n_draws_evaluated": cfg.n_eval, "seed": cfg.seed,
            "new_subjects": "theta = mu + tau*z per posterior draw, cohort-mean body mass",
            "expected_metric_barefoot": result.objective_barefoot,
            "expected_metric_insole": result.objective_insole,
            "p_max_T_above_1_barefoot": result.p_exceed_barefoot,
            "p_max_T_above_1_insole": result.p_exceed_insole,
            "reduction_per_area": [a._asdict() for a in result.areas],
        },
        "optimiser": {"method": "SLSQP (scipy) with JAX gradients", "iterations": result.iterations,
                      "message": result.message},
        "tradeoff": tradeoff,
        "bayesfoot_version": __version__,
    }


def convergence_record(run) -> dict:
    """The run file's convergence verdict for design.json: ``checked``, ``ok``, ``failures``,
    ``accepted_failed_run`` (a failed run designed from anyway) and the stored ``diagnostics``."""
    d = run.diagnostics
    return {"checked": d is not None, "ok": None if d is None else bool(d["ok"]),
            "failures": [] if d is None else list(d["failures"]), "accepted_failed_run": run.failed_checks,
            "diagnostics": d}


def title_tag(run) -> str:
    """Prefix of a figure title: what the run file is not (synthetic data, failed convergence checks)."""
    return ("SYNTHETIC run file; " if run.synthetic else "") + (
        "run FAILED its convergence checks; " if run.failed_checks else "")


def _csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        w.writerow({k: (json.dumps(v) if isinstance(v, list) else v) for k, v in r.items()})
    return buf.getvalue()


def _write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_design(result: DesignResult, out_dir: str | os.PathLike, tradeoff: list[dict] | None = None,
                 figures: bool = True) -> list[Path]:
    """Write the design files into ``out_dir`` (created if its parent exists); returns the paths."""
    out = Path(out_dir)
    if not out.parent.resolve().is_dir():
        raise BayesfootError(f"--out {out}: directory {out.parent.resolve()} does not exist")
    record = design_record(result, tradeoff)
    text = json.dumps(record, indent=2, allow_nan=False)  # fail before anything is written
    red_rows = [a._asdict() for a in result.areas]
    bands = None
    if figures:
        freqs = np.linspace(result.run.band_hz[0], result.run.band_hz[1], 181)
        bands = (freqs, *predictive_bands(result, freqs))
    out.mkdir(exist_ok=True)
    paths = [_write_text(out / "design.json", text), _write_text(out / "reduction.csv", _csv_text(red_rows))]
    if tradeoff:
        paths.append(_write_text(out / "tradeoff.csv", _csv_text(tradeoff)))
    if figures:
        from bayesfoot.design.figures import plot_bands, plot_tradeoff

        tag = title_tag(result.run)
        areas = get_model(result.run.model).outputs
        cfg = result.config
        title = (f"{tag}{result.run.model} {result.run.posture}: {cfg.material} insole for {cfg.target} "
                 f"{cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz; new subjects, median and 90 % band")
        plot_bands(bands[0], bands[1], bands[2], areas, cfg.band_hz, str(out / "bands.png"), title)
        paths.append(out / "bands.png")
        if tradeoff:
            plot_tradeoff(tradeoff, areas, cfg.target, str(out / "tradeoff.png"),
                          f"{tag}reduction in {cfg.band_hz[0]:g}-{cfg.band_hz[1]:g} Hz vs thickness cap")
            paths.append(out / "tradeoff.png")
    return paths
