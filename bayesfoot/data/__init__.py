"""Measurement data: schema, validated I/O, area averaging, H1 FRF, CSV import, synthetic cohort.

The schema and its rules are in ``docs/data.md`` (design: ``shared/design/DATA.md``).
Everything that reads a file validates it here, once; errors are
:class:`bayesfoot.errors.BayesfootError` with one line naming the file, the
variable and the fault.
"""

from bayesfoot.data.areas import area_average, select_band
from bayesfoot.data.channel_map import read_channel_map
from bayesfoot.data.cohort_config import DEFAULT_SEED, CohortConfig
from bayesfoot.data.default_cohort import default_cohort_path, load_default_cohort
from bayesfoot.data.frf import FRFEstimate, h1_frf
from bayesfoot.data.importers import import_csv, read_subjects_csv
from bayesfoot.data.info import describe
from bayesfoot.data.io import load_measurements, save_measurements
from bayesfoot.data.lab_import import detect_format, import_lab_files
from bayesfoot.data.schema import (
    AREA_MARKERS,
    AREAS,
    MARKER_AREA,
    MARKERS,
    POSTURES,
    apparent_mass,
    build_dataset,
    is_synthetic,
    transmissibility,
    validate,
)
from bayesfoot.data.synthetic import simulate_cohort
from bayesfoot.data.timeseries import Recording, frf_measurements, read_recording
from bayesfoot.data.truth import cohort_truth, read_truth, true_transmissibility, write_truth

__all__ = [
    "AREAS",
    "AREA_MARKERS",
    "DEFAULT_SEED",
    "MARKERS",
    "MARKER_AREA",
    "POSTURES",
    "CohortConfig",
    "FRFEstimate",
    "Recording",
    "apparent_mass",
    "area_average",
    "build_dataset",
    "cohort_truth",
    "default_cohort_path",
    "describe",
    "detect_format",
    "frf_measurements",
    "h1_frf",
    "import_csv",
    "import_lab_files",
    "is_synthetic",
    "load_default_cohort",
    "load_measurements",
    "read_channel_map",
    "read_recording",
    "read_subjects_csv",
    "read_truth",
    "save_measurements",
    "select_band",
    "simulate_cohort",
    "transmissibility",
    "true_transmissibility",
    "validate",
    "write_truth",
]
