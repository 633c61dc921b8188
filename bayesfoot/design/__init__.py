"""Posterior-based insole design and insole identification (reads run files; never refits the foot).

    from bayesfoot.design import DesignConfig, design_insole, write_design
    res = design_insole("run_backward.nc", DesignConfig(target="toes", band_hz=(30, 40)))

The insole physics (series Kelvin–Voigt layer, MODEL.md §6) is in
:mod:`bayesfoot.models.insole`; materials and loads in :mod:`.materials`;
identification (NumPyro) in :mod:`.identify`.
"""

from bayesfoot.design.materials import CATALOGUE, CONTACT_AREA_M2, LOAD_SHARE, MaterialClass, material_insole
from bayesfoot.design.optimise import (
    DesignConfig,
    DesignResult,
    design_insole,
    evaluate_design,
    predictive_bands,
    thickness_tradeoff,
)
from bayesfoot.design.output import design_record, write_design
from bayesfoot.design.population import RunPosterior, load_run_posterior, new_subject_thetas

__all__ = [
    "CATALOGUE",
    "CONTACT_AREA_M2",
    "LOAD_SHARE",
    "DesignConfig",
    "DesignResult",
    "MaterialClass",
    "RunPosterior",
    "design_insole",
    "design_record",
    "evaluate_design",
    "load_run_posterior",
    "material_insole",
    "new_subject_thetas",
    "predictive_bands",
    "thickness_tradeoff",
    "write_design",
]
