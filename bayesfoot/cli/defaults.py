"""Plain-Python constants the command line needs for its choices and defaults, without importing JAX.

Each duplicates a constant of a heavy module (named beside it); ``tests/cli/test_cli_startup.py`` checks
that every pair agrees.
"""

#: bayesfoot.models.geometry.POSTURES
POSTURES: tuple[str, ...] = ("neutral", "forward", "backward")
#: bayesfoot.orchestration.batch.BATCH_POSTURES
BATCH_POSTURES: tuple[str, ...] = (*POSTURES, "all")
#: bayesfoot.models.list_models() (the built-in models)
MODELS: tuple[str, ...] = ("fas7", "fas8")
DEFAULT_MODEL = "fas8"
#: bayesfoot.data.cohort_config.DEFAULT_SEED and N_SUBJECTS (the shipped SYNTHETIC cohort)
SYNTHETIC_SEED = 2018
SYNTHETIC_SUBJECTS = 21
#: bayesfoot.data.frf.DEFAULT_OVERLAP (fraction of a Welch segment)
WELCH_OVERLAP = 0.75
#: bayesfoot.design.weighting.WEIGHTINGS (ISO 5349-1 Wh, ISO 2631-1 Wk)
FREQUENCY_WEIGHTINGS: tuple[str, ...] = ("none", "Wh", "Wk")
#: bayesfoot.design.materials.CATALOGUE keys, and "direct" (k, c per region)
MATERIALS: tuple[str, ...] = ("eva", "pu", "gel", "direct")
#: bayesfoot.design.materials.CONTACT_AREA_M2 in cm^2 (heel, forefoot, toes)
CONTACT_AREA_CM2: tuple[float, float, float] = (35.0, 40.0, 12.0)
#: the thesis cohort's mean body mass [kg] (bayesfoot/_reference/thesis.toml, cohort.mass_kg.mean)
COHORT_MASS_KG = 70.1
