"""Physics of the foot–ankle lumped models (pure JAX; imports nothing else of bayesfoot).

    from bayesfoot.models import get_model, response
    m = get_model("fas8")
    T, am = response("fas8", m.default_log_params("neutral"), posture="neutral",
                     body_mass=70.0, freqs=f)
"""

from bayesfoot.models import fas7, fas8  # noqa: F401  (register the built-in models)
from bayesfoot.models.core import Model, get_model, list_models, register_model, response
from bayesfoot.models.geometry import POSTURES, foot_segments, posture_angles_rad
from bayesfoot.models.insole import REGIONS, Insole, series
from bayesfoot.models.mg2a import mg2a_apparent_mass, mg2a_defaults
from bayesfoot.models.spec import OUTPUTS, Element, Kinematics, ModelSpec, ParamInfo

__all__ = [
    "Element",
    "Insole",
    "Kinematics",
    "Model",
    "ModelSpec",
    "OUTPUTS",
    "POSTURES",
    "ParamInfo",
    "REGIONS",
    "foot_segments",
    "get_model",
    "list_models",
    "mg2a_apparent_mass",
    "mg2a_defaults",
    "posture_angles_rad",
    "register_model",
    "response",
    "series",
]
