"""What defines a SYNTHETIC cohort (:class:`CohortConfig`; the defaults make the shipped one), and its grids."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bayesfoot.data import sweep as sw
from bayesfoot.data.frf import DEFAULT_OVERLAP
from bayesfoot.data.schema import MARKERS, POSTURES
from bayesfoot.data.toe_tissue import ToeResonance
from bayesfoot.errors import BayesfootError

DEFAULT_SEED = 2018
N_SUBJECTS = 21
MODEL = "fas8"
GENERATOR = "bayesfoot.data.synthetic v1"
COHORT_FILE = "synthetic_cohort_v1.nc"
#: Transmissibility grid [Hz] and apparent-mass grid [Hz].
FREQS = np.arange(10.0, 160.0 + 0.5, 1.0)
FREQS_AM = np.arange(0.5, 20.0 + 0.125, 0.25)
#: Grid [Hz] on which the true responses are evaluated before interpolation to the FFT grid.
FINE_DF = 0.25

#: Markers carrying the unmodelled toe resonance: tips (T*P1) fully, middle phalanges (T*P2) partly.
TOE_MARKERS = tuple(m for m in MARKERS if m.endswith(("P1", "P2")))


@dataclass(frozen=True)
class RandomEffects:
    """Subject variation of the log-parameters (SDs of natural logs)."""

    subject_sd_k: float = 0.15  # shared across postures, stiffnesses
    subject_sd_c: float = 0.20  # shared across postures, dampings
    posture_sd: float = 0.05  # subject x posture deviation


@dataclass(frozen=True)
class MarkerDeviation:
    """Smooth complex marker-to-marker deviation (1 + a + b s) exp(i (phi + psi s)).

    ``s = (f - 10) / 150`` clipped to [0, 1]; the deviations of an area's
    markers are divided by their complex mean, so an area averages to its
    model output exactly.
    """

    sd_gain: float = 0.08  # a
    sd_gain_slope: float = 0.15  # b
    sd_phase: float = 0.05  # phi [rad]
    sd_phase_slope: float = 0.10  # psi [rad]


@dataclass(frozen=True)
class NoiseModel:
    """LDV output noise, set by the coherence it gives on the population response.

    Noise PSD at marker m: ``floor^2 + Sxx(f) |H_ref,m(f)|^2 (1 - c_m(f)) / c_m(f)``
    with Sxx the sweep's PSD, H_ref,m the marker's population-median response
    and c_m the target coherence: ``coherence`` everywhere, falling smoothly
    (logistic, ``drop_width_hz``) to ``coherence_low`` above ``drop_hz`` at
    ``low_markers`` (thesis: M4, L4, H1 about 0.6 above 130 Hz).
    """

    coherence: float = 0.985
    coherence_low: float = 0.6
    low_markers: tuple[str, ...] = ("M4", "L4", "H1")
    drop_hz: float = 133.0
    drop_width_hz: float = 3.0
    floor: float = 1e-5  # [m/s/sqrt(Hz)]
    plate_floor: float = 2e-5  # plate sensor noise [m/s/sqrt(Hz)]


@dataclass(frozen=True)
class ApparentMassModel:
    """Model 2a parameter variation (lognormal SDs) and measurement noise."""

    sd_k: float = 0.15
    sd_c: float = 0.15
    sd_m1: float = 0.05
    sd_m2: float = 0.08
    posture_k_factor: tuple[tuple[str, float], ...] = (
        ("neutral", 1.0), ("forward", 1.04), ("backward", 0.96))
    posture_sd: float = 0.03
    noise_rel: float = 0.02
    noise_abs: float = 0.005


@dataclass(frozen=True)
class CohortConfig:
    """Everything that defines a synthetic cohort (the defaults make the shipped one)."""

    seed: int = DEFAULT_SEED
    n_subjects: int = N_SUBJECTS
    postures: tuple[str, ...] = POSTURES
    markers: tuple[str, ...] = MARKERS
    effects: RandomEffects = field(default_factory=RandomEffects)
    deviation: MarkerDeviation = field(default_factory=MarkerDeviation)
    toes: ToeResonance = field(default_factory=ToeResonance)
    noise: NoiseModel = field(default_factory=NoiseModel)
    am: ApparentMassModel = field(default_factory=ApparentMassModel)
    sweep: sw.SweepConfig = sw.PROTOCOL
    welch_resolution_hz: float = 1.0
    welch_overlap: float = DEFAULT_OVERLAP
    welch_window: str = "hann"

    def check(self) -> None:
        if self.n_subjects < 1:
            raise BayesfootError(f"synthetic cohort: n_subjects must be >= 1, got {self.n_subjects}")
        for p in self.postures:
            if p not in POSTURES:
                raise BayesfootError(f"synthetic cohort: unknown posture {p!r}")
        for m in self.markers:
            if m not in MARKERS:
                raise BayesfootError(f"synthetic cohort: unknown marker {m!r}")
