"""The configuration of a simulation-based calibration experiment (orchestration.sbc)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

import numpy as np

from bayesfoot.errors import BayesfootError
from bayesfoot.inference.config import RunConfig


@dataclass(frozen=True)
class SbcConfig:
    """The SBC experiment: generator population, reduced data design, sampler settings, ranks.

    Defaults (reduced configuration, stated in docs/sbc.md): fas8, backward
    posture, 3 subjects, transmissibility 10–100 Hz every 10 Hz, apparent mass
    2–20 Hz every 2 Hz, 1 chain × (150 warm-up + 200 draws), ranks among L = 49
    draws thinned from the 200. The prior is the package's (MODEL.md §7) with a
    narrower bound factor n = 2 (μ within [V0/2, 2·V0] at 95 %), τ scale 0.2 and
    noise scale 0.05: the same settings are used to draw the truth and to fit.
    """

    model: str = "fas8"
    posture: str = "backward"
    n_subjects: int = 3
    freq_hz: tuple[float, float, float] = (10.0, 100.0, 10.0)
    freq_am_hz: tuple[float, float, float] = (2.0, 20.0, 2.0)
    body_mass_kg: tuple[float, float] = (75.0, 10.0)
    prior_n: float = 2.0
    tau_scale: float = 0.2
    sigma_scale: float = 0.05
    chains: int = 1
    warmup: int = 150
    draws: int = 200
    max_tree_depth: int = 8
    dense_mass: bool = False
    n_rank_draws: int = 49
    seed: int = 0
    fit: str = "model"  # "model" or "toy" (conjugate normal, for tests of the orchestration)
    toy_n_obs: int = 5
    toy_prior_scale: float = 1.0
    toy_posterior_scale: float = 1.0
    toy_delay_s: float = 0.0

    def __post_init__(self) -> None:
        for key in ("n_subjects", "chains", "warmup", "draws", "n_rank_draws"):
            if getattr(self, key) < 1:
                raise BayesfootError(f"SBC setting {key} must be at least 1, got {getattr(self, key)}")
        if self.fit not in ("model", "toy"):
            raise BayesfootError(f"SBC fit must be 'model' or 'toy', got {self.fit!r}")
        if self.fit == "model" and self.n_rank_draws > self.chains * self.draws:
            raise BayesfootError(
                f"cannot rank among {self.n_rank_draws} draws: the fit keeps only {self.chains * self.draws}")
        for key in ("freq_hz", "freq_am_hz"):
            lo, hi, step = getattr(self, key)
            if not (0 < lo < hi and step > 0):
                raise BayesfootError(f"SBC grid {key} must be (start, stop, step) with 0 < start < stop, step > 0")

    def run_config(self, index: int) -> RunConfig:
        """The sampler configuration of replication ``index`` (as ``bayesfoot sample`` would build it)."""
        return RunConfig(
            model=self.model, posture=self.posture, band_hz=(self.freq_hz[0], self.freq_hz[1]),
            prior_n=self.prior_n, tau_scale=self.tau_scale, sigma_scale=self.sigma_scale,
            chains=self.chains, warmup=self.warmup, draws=self.draws, max_draws=self.draws,  # ranks among a fixed set
            max_tree_depth=self.max_tree_depth,
            dense_mass=self.dense_mass,
            toe_resonance=False, am_discrepancy=False, discrepancy="none",  # the simulator draws none of them
            frequency_stride=1,  # the simulator's noise is independent from frequency to frequency
            seed=int(np.random.SeedSequence([self.seed, index, 1]).generate_state(1)[0] % 2**31),
        )

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> SbcConfig:
        d = json.loads(text)
        for key in ("freq_hz", "freq_am_hz", "body_mass_kg"):
            d[key] = tuple(d[key])
        return cls(**d)

    def sha256(self) -> str:
        return hashlib.sha256(self.to_json().encode()).hexdigest()
