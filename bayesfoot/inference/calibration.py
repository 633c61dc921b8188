"""``calibrate``: data and a RunConfig to a posterior of one posture (inference.run) or of all (inference.joint),
with the optional components chosen for the data (inference.components)."""

from __future__ import annotations

from collections.abc import Callable

import arviz as az
import xarray as xr

from bayesfoot._jax import float64
from bayesfoot.inference import components
from bayesfoot.inference.config import RunConfig
from bayesfoot.inference.joint import calibrate_joint, joint_postures
from bayesfoot.inference.lsq import LsqResult
from bayesfoot.inference.observations import (
    fitted_area_mask,
    observations_from_dataset,
)
from bayesfoot.inference.progress import say, stage
from bayesfoot.inference.run import calibrate_posture
from bayesfoot.inference.start import LSQ_NOISE_PASSES
from bayesfoot.models import get_model

#: ``--posture all``: one joint model of every posture in the data
ALL_POSTURES = "all"


@float64
def calibrate(
    ds: xr.Dataset, cfg: RunConfig, source: str = "data", data_sha256: str = "", progress: bool = True,
    log: Callable[[str], None] = say,
) -> az.InferenceData:
    """Fit the hierarchical model of one posture (or all, ``posture="all"``) and return the InferenceData.

    ``log`` gets each stage (``stage: ...``) and the run's notes; ``progress``: the chains' progress too
    (:func:`sample_posterior`).

    Every group's ``diagnostics`` attribute holds the run's convergence verdict
    (:func:`bayesfoot.inference.verdict.stored_diagnostics` reads it).
    """
    cfg, choice, fits = with_chosen_components(ds, cfg, source, log)
    if cfg.posture == ALL_POSTURES:
        idata = calibrate_joint(ds, cfg, source=source, data_sha256=data_sha256, progress=progress, log=log,
                                lsq_starts=fits)
    else:
        idata = calibrate_posture(ds, cfg, source, data_sha256, progress, log, None if fits is None else fits[0])
    if choice is not None:
        for group in idata.groups():
            idata[group].attrs[components.ATTR] = choice.to_json()
    return idata


def with_chosen_components(ds: xr.Dataset, cfg: RunConfig, source: str, log: Callable[[str], None]
                           ) -> tuple[RunConfig, components.ComponentChoice | None, list[LsqResult] | None]:
    """``cfg`` with the optional components left at their defaults chosen for ``ds`` (:mod:`.components`), the
    choice, and the least-squares fits per posture under the returned ``cfg`` (both None when there was nothing
    to choose)."""
    if not set(components.CHOSEN) & set(cfg.defaulted):
        return cfg, None, None
    m = get_model(cfg.model)
    if cfg.posture == ALL_POSTURES:
        postures = joint_postures(ds, source)
    else:
        postures = (cfg.posture,)
    per_posture = [(p, observations_from_dataset(ds, p, cfg.band_hz, m.outputs, source=source,
                                                 stride=cfg.frequency_stride)) for p in postures]
    use_am = cfg.use_apparent_mass and all(o.am is not None for _, o in per_posture)
    area_mask = fitted_area_mask(per_posture[0][1].areas, cfg.exclude_areas)
    if not any(components.compared(cfg, per_posture[0][1], area_mask, use_am)):
        return cfg, None, None
    stage(log, "choosing the optional components (least squares with and without them)")
    choice, fits = components.choose_components(cfg, per_posture, area_mask, use_am, LSQ_NOISE_PASSES)
    log(components.describe(choice))
    return cfg.with_components(choice.chosen), choice, fits
