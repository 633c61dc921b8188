"""SYNTHETIC cohort generators for the calibration bench (benchmarks/calibration_bench.py).

A family of simulated cohorts with a known truth, each a :class:`CohortSpec`, to score how well the default
fit recovers what generated the data and how far its intervals can be trusted when the data depart from the
fitted model in controlled ways (marker gain errors, an unmodelled toe resonance, an apparent mass from another
body model). Every dataset made here is SYNTHETIC and says so (attribute ``synthetic`` = 1, a title that starts
with "SYNTHETIC").

The generator is written independently of the likelihood (:mod:`bayesfoot.inference.hierarchical` is not
used); it shares with the fit only the physics of :mod:`bayesfoot.models` (the response function) and, for
``truth="prior"``, the default prior's settings. For one cohort of S subjects, P log-parameters:

- population: ``truth="shifted"``: μ_j = log V0_j + U(−log 3, log 3), V0 the thesis Table 17 values
  (``get_model(model).default_log_params(posture)``), τ_j = ``spread`` for every j; ``truth="prior"``: μ and τ
  drawn from the fit's own default prior (:func:`draw_prior_population`);
- subjects: θ_s = μ + τ ⊙ z_s, z_s ~ N(0, I) (log units); body mass M_s ~ N(mean, sd) clipped to 45–120 kg;
- markers: every marker m of an area a (thesis Table 2: 17 of the 24 markers; T*P2, M3 and L3 belong to no area
  and are not simulated) gets its area's model transmissibility T_a(f; θ_s, M_s) times its own complex gain
  error g_sm = (1 + a_sm)·exp(iφ_sm), a, φ ~ N(0, ``gain_sd``), constant over frequency; the toe markers (T*P1)
  optionally times a soft-tissue factor R_s(f) (``toe_resonance``); plus white complex noise
  N(0, ``noise_sd``²) on the real and the imaginary part at every frequency. The package's loader averages
  the markers into areas (bayesfoot.data.areas.area_average);
- apparent mass (normalised by M_s/2): the cohort mean over subjects of either the fitted model's own apparent
  mass (``apparent_mass="model"``) or that of Matsumoto–Griffin model 2a with its parameters perturbed per
  subject (``"independent"``), plus complex white noise of sd 0.02·|AM(f)| on each part.

Random numbers: one numpy stream per purpose, ``SeedSequence([crc32(spec.name), seed, purpose])``, so each
(spec name, seed) gives one cohort, and changing one ingredient (say the gain errors) leaves the others' draws
unchanged (common random numbers across the family's variants of the same seed).
"""

from __future__ import annotations

import dataclasses
import json
import zlib
from dataclasses import dataclass

import numpy as np
import xarray as xr

from bayesfoot._jax import float64
from bayesfoot.data.schema import AREA_MARKERS, AREAS, MARKERS, build_dataset, validate
from bayesfoot.errors import BayesfootError

GENERATOR = "bayesfoot.data.generators v1"
TRUTHS = ("shifted", "prior")
APPARENT_MASSES = ("model", "independent")
#: markers simulated: the markers of the five areas, in the thesis's marker order
AREA_MARKER_LIST: tuple[str, ...] = tuple(m for m in MARKERS if any(m in AREA_MARKERS[a] for a in AREAS))
#: markers carrying the toe soft-tissue factor (the toes area: tip toes T*P1)
TOE_MARKERS: tuple[str, ...] = tuple(AREA_MARKERS["toes"])
#: ``truth="shifted"``: each population median lies within a factor of this of the thesis value (log-uniform)
SHIFT_FACTOR = 3.0
#: toe soft-tissue resonance: median natural frequency [Hz], its log-sd; median damping ratio, its log-sd
TOE_FR_HZ, TOE_FR_SD, TOE_ZETA, TOE_ZETA_SD = 120.0, 0.05, 0.15, 0.2
#: model 2a parameters' subject-to-subject log-sd (``apparent_mass="independent"``)
MG2A_SD = 0.1
#: apparent-mass noise: sd of the real and the imaginary part, relative to |AM(f)|
AM_NOISE_REL = 0.02
#: body-mass clip [kg]
BODY_MASS_RANGE_KG = (45.0, 120.0)
#: coherence written for every datum (not simulated: the noise is added to the FRF itself)
COHERENCE = 0.99

# random-stream purposes (part of every cohort's seed: changing them changes every cohort)
_POPULATION, _SUBJECTS, _MASS, _GAINS, _TOES, _AM_BODY, _NOISE_T, _NOISE_AM = range(1, 9)


@dataclass(frozen=True)
class CohortSpec:
    """One SYNTHETIC cohort design (see the module docstring for the mathematics).

    name: label, also folded into the random seed; n_subjects: S; spread: sd of every log-parameter between
    subjects (τ_j, log units; ignored for ``truth="prior"``); truth: "shifted" or "prior"; gain_sd: sd of a and
    φ [rad] of each marker's gain error (1 + a)·exp(iφ); toe_resonance: multiply the toe markers by a
    base-excited SDOF factor; apparent_mass: "model" or "independent"; noise_sd: sd of the white noise on the
    real and on the imaginary part of every marker's transmissibility; freq_hz, freq_am_hz: (start, stop, step)
    [Hz] of the transmissibility and apparent-mass grids (stop included); posture; model: registered model
    name; body_mass_kg: (mean, sd) [kg] of the subjects' body mass (clipped to 45–120 kg).
    """

    name: str
    n_subjects: int = 21
    spread: float = 0.15
    truth: str = "shifted"
    gain_sd: float = 0.03
    toe_resonance: bool = False
    apparent_mass: str = "model"
    noise_sd: float = 0.02
    freq_hz: tuple[float, float, float] = (10.0, 160.0, 1.0)
    freq_am_hz: tuple[float, float, float] = (0.5, 20.0, 0.25)
    posture: str = "backward"
    model: str = "fas8"
    body_mass_kg: tuple[float, float] = (75.0, 10.0)

    def __post_init__(self) -> None:
        if self.n_subjects < 1:
            raise BayesfootError(f"cohort spec {self.name!r}: n_subjects must be >= 1, got {self.n_subjects}")
        if self.truth not in TRUTHS:
            raise BayesfootError(f"cohort spec {self.name!r}: truth must be one of {', '.join(TRUTHS)}, "
                                 f"got {self.truth!r}")
        if self.apparent_mass not in APPARENT_MASSES:
            raise BayesfootError(f"cohort spec {self.name!r}: apparent_mass must be one of "
                                 f"{', '.join(APPARENT_MASSES)}, got {self.apparent_mass!r}")
        for label, value in (("spread", self.spread), ("gain_sd", self.gain_sd), ("noise_sd", self.noise_sd)):
            if not (np.isfinite(value) and value >= 0):
                raise BayesfootError(f"cohort spec {self.name!r}: {label} must be >= 0, got {value!r}")
        for label, grid in (("freq_hz", self.freq_hz), ("freq_am_hz", self.freq_am_hz)):
            lo, hi, step = grid
            if not (0 < lo < hi and step > 0):
                raise BayesfootError(f"cohort spec {self.name!r}: {label} must be (start, stop, step) with "
                                     f"0 < start < stop and step > 0 [Hz], got {grid!r}")

    def to_dict(self) -> dict:
        """Plain JSON-ready fields (tuples as lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


#: the calibration bench's variants (benchmarks/calibration_bench.py)
FAMILY: dict[str, CohortSpec] = {
    spec.name: spec for spec in (
        # the fitted model's own family: no gain errors, no toe tissue, its own apparent mass, white noise
        CohortSpec("well_specified", gain_sd=0.0),
        CohortSpec("gain_errors", gain_sd=0.03),
        CohortSpec("gain_errors_large", gain_sd=0.08),
        CohortSpec("toe_resonance", gain_sd=0.03, toe_resonance=True),
        CohortSpec("am_independent", gain_sd=0.03, apparent_mass="independent"),
        CohortSpec("n8", gain_sd=0.03, n_subjects=8),
        CohortSpec("n40", gain_sd=0.03, n_subjects=40),
        CohortSpec("spread_0.05", gain_sd=0.03, spread=0.05),
        CohortSpec("spread_0.30", gain_sd=0.03, spread=0.30),
        # simulation-based calibration: μ and τ from the fit's own prior (full-size SBC replications)
        CohortSpec("prior", truth="prior", freq_hz=(10.0, 100.0, 1.0)),
    )
}


def frequency_grid(spec: tuple[float, float, float]) -> np.ndarray:
    """(start, stop, step) [Hz] → the grid start, start + step, …, stop (stop included when on the grid)."""
    lo, hi, step = (float(v) for v in spec)
    return np.arange(lo, hi + step / 2, step)


def stream(spec: CohortSpec, seed: int, purpose: int) -> np.random.Generator:
    """The independent numpy stream of one purpose for (spec name, seed): SeedSequence([crc32(name), seed, purpose])."""
    key = zlib.crc32(spec.name.encode("utf-8"))
    return np.random.default_rng(np.random.SeedSequence([key, int(seed), int(purpose)]))


def sdof_factor(freqs_hz: np.ndarray, fr_hz: float, zeta: float) -> np.ndarray:
    """Base-excited SDOF soft-tissue factor R(f) = (1 + 2iζr)/(1 − r² + 2iζr), r = f/f_r (complex; R → 1 as f → 0)."""
    r = np.asarray(freqs_hz, dtype=float) / fr_hz
    damping = 2j * zeta * r
    return (1 + damping) / (1 - r**2 + damping)


def draw_prior_population(spec: CohortSpec, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """μ and τ (P,) from the default fit's prior: μ_j ~ N(loc_j, scale_j), τ_j ~ HalfNormal(tau_scale_j).

    The prior is :func:`bayesfoot.inference.priors.population_prior` with the settings of the default
    :class:`~bayesfoot.inference.config.RunConfig` for ``spec.posture`` (loc = log V0, scale = log(n)/1.96,
    n = ``prior_n``; ``tau_scale``), log units. Only the population's log-parameters are drawn so far; the
    default prior's other components (noise scales, the toes' factor, the apparent-mass discrepancy) are not.
    """
    from bayesfoot.inference.config import RunConfig
    from bayesfoot.inference.priors import population_prior

    rc = RunConfig(model=spec.model, posture=spec.posture)
    prior = population_prior(spec.model, spec.posture, rc.prior_n, rc.tau_scale)
    mu = prior.loc + prior.scale * rng.standard_normal(prior.loc.shape)
    tau = np.abs(prior.tau_scale * rng.standard_normal(prior.loc.shape))
    return {"mu": mu, "tau": tau}


def draw_population(spec: CohortSpec, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Population μ and τ (P,) [log units] of ``spec.truth`` (module docstring)."""
    if spec.truth == "prior":
        return draw_prior_population(spec, rng)
    from bayesfoot.models import get_model

    log_v0 = get_model(spec.model).default_log_params(spec.posture)
    half = np.log(SHIFT_FACTOR)
    mu = log_v0 + rng.uniform(-half, half, log_v0.shape)
    return {"mu": mu, "tau": np.full(log_v0.shape, float(spec.spread))}


def model_responses(spec: CohortSpec, theta: np.ndarray, mass: np.ndarray, freqs: np.ndarray,
                    freqs_am: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The model's area transmissibilities (S, F, A) at ``freqs`` and normalised apparent masses (S, F_am) at
    ``freqs_am`` for log-parameters ``theta`` (S, P) and body masses ``mass`` (S,) [kg] (noise-free, complex)."""
    import jax
    import jax.numpy as jnp

    from bayesfoot.models import get_model  # (sets float64 in JAX)

    fn = get_model(spec.model).response_function(spec.posture)
    f_all = jnp.asarray(np.concatenate([freqs, freqs_am]))
    t, am = jax.vmap(fn, in_axes=(0, 0, None))(jnp.asarray(theta, dtype=float), jnp.asarray(mass, dtype=float),
                                               f_all)
    n_f = len(freqs)
    return np.asarray(t)[:, :n_f, :], np.asarray(am)[:, n_f:]


def independent_apparent_mass(freqs_am: np.ndarray, n_subjects: int, rng: np.random.Generator
                              ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Normalised apparent masses (S, F_am) of Matsumoto–Griffin model 2a (bayesfoot.models.mg2a), each subject's
    six parameters (k1, c1, m1, k2, c2, m2, per kg) its defaults times exp(N(0, 0.1²)); and those parameters."""
    from bayesfoot.models import mg2a_apparent_mass, mg2a_defaults

    defaults = mg2a_defaults()
    names = sorted(defaults)
    factors = np.exp(MG2A_SD * rng.standard_normal((n_subjects, len(names))))
    params = {k: defaults[k] * factors[:, i] for i, k in enumerate(names)}
    am = np.stack([np.asarray(mg2a_apparent_mass(freqs_am, **{k: float(params[k][s]) for k in names}))
                   for s in range(n_subjects)])
    return am, params


def marker_transmissibility(t_area: np.ndarray, areas: tuple[str, ...], gains: np.ndarray,
                            toe: np.ndarray | None) -> np.ndarray:
    """Noise-free marker transmissibilities (S, M, F): each marker's area output (``t_area`` (S, F, A), areas in
    ``areas`` order) times its gain ``gains`` (S, M) and, for the toe markers, times ``toe`` (S, F) if given."""
    out = np.empty((t_area.shape[0], len(AREA_MARKER_LIST), t_area.shape[1]), dtype=complex)
    for i, marker in enumerate(AREA_MARKER_LIST):
        area = next(a for a in AREAS if marker in AREA_MARKERS[a])
        resp = t_area[:, :, areas.index(area)] * gains[:, i, None]
        if toe is not None and marker in TOE_MARKERS:
            resp = resp * toe
        out[:, i] = resp
    return out


def band_regressor(freqs: np.ndarray, band_hz: tuple[float, float]) -> np.ndarray:
    """x_f = (f − mean f_band)/(max f_band − min f_band) [−½, ½ over the band], f_band the grid points in the band."""
    inside = freqs[(freqs >= band_hz[0]) & (freqs <= band_hz[1])]
    return (freqs - inside.mean()) / max(np.ptp(inside), 1e-12)


@float64
def simulate_prior(spec: CohortSpec, seed: int) -> tuple[xr.Dataset, dict]:
    """One SYNTHETIC cohort drawn from the default fit's whole prior (simulation-based calibration).

    Area-level data (the fitted model's own observation model, written out here):
    μ, τ from :func:`draw_prior_population`; θ_s = μ + τ ⊙ z_s; per area σ_a ~ HalfNormal(sigma_scale) and the
    gain discrepancy's sds s0_a, s1_a ~ HalfNormal(GAIN_PRIOR_SCALE); per subject and area complex g0, g1 with
    E|g|² = s², real and imaginary parts N(0, s/√2); T_obs = T·(1 + g0 + g1·x_f) + e, e's real and imaginary
    parts N(0, σ_a), x_f the default band scaled to [−½, ½] (:func:`band_regressor`); the cohort-mean apparent
    mass plus complex noise of sd σ_am ~ HalfNormal(sigma_scale) on each part.
    """
    from bayesfoot.inference.config import GAIN_PRIOR_SCALE, RunConfig
    from bayesfoot.models import get_model

    m = get_model(spec.model)
    rc = RunConfig(model=spec.model, posture=spec.posture)
    areas = tuple(m.outputs)
    n_s, n_a = spec.n_subjects, len(areas)
    freqs, freqs_am = frequency_grid(spec.freq_hz), frequency_grid(spec.freq_am_hz)
    pop = draw_population(spec, stream(spec, seed, _POPULATION))
    theta = pop["mu"] + pop["tau"] * stream(spec, seed, _SUBJECTS).standard_normal((n_s, m.n_params))
    mean_kg, sd_kg = spec.body_mass_kg
    mass = np.clip(mean_kg + sd_kg * stream(spec, seed, _MASS).standard_normal(n_s), *BODY_MASS_RANGE_KG)
    t_area, am_model = model_responses(spec, theta, mass, freqs, freqs_am)  # (S, F, A), (S, F_am)

    rng_g = stream(spec, seed, _GAINS)
    s0, s1 = (np.abs(GAIN_PRIOR_SCALE * rng_g.standard_normal(n_a)) for _ in range(2))
    g0, g1 = ((s[None, :] / np.sqrt(2)) * (rng_g.standard_normal((n_s, n_a)) + 1j * rng_g.standard_normal((n_s, n_a)))
              for s in (s0, s1))
    x = band_regressor(freqs, rc.band_hz)
    t_obs = t_area * (1 + g0[:, None, :] + g1[:, None, :] * x[None, :, None])
    rng_n = stream(spec, seed, _NOISE_T)
    sigma_t = np.abs(rc.sigma_scale * rng_n.standard_normal(n_a))
    t_obs = t_obs + sigma_t * (rng_n.standard_normal(t_obs.shape) + 1j * rng_n.standard_normal(t_obs.shape))
    rng_am = stream(spec, seed, _NOISE_AM)
    sigma_am = float(abs(rc.sigma_scale * rng_am.standard_normal()))
    am_mean = am_model.mean(axis=0)
    am_obs = am_mean + sigma_am * (rng_am.standard_normal(am_mean.shape) + 1j * rng_am.standard_normal(am_mean.shape))

    ds, truth = cohort_dataset(spec, seed, "(drawn from the prior)", np.transpose(t_obs, (0, 2, 1)), list(areas),
                               freqs, am_obs, freqs_am, mass, pop, theta)
    truth |= {"areas": list(areas), "sigma_t": sigma_t.tolist(), "sigma_am": sigma_am, "gain_sd": s0.tolist(),
              "gain_slope_sd": s1.tolist()}
    return ds, truth


def cohort_dataset(spec: CohortSpec, seed: int, label: str, t: np.ndarray, locations: list[str],
                   freqs: np.ndarray, am_obs: np.ndarray, freqs_am: np.ndarray, mass: np.ndarray, pop: dict,
                   theta: np.ndarray) -> tuple[xr.Dataset, dict]:
    """The validated SYNTHETIC dataset of one posture (transmissibility ``t`` (S, locations, F), the cohort-mean
    apparent mass) and the truth's common part (spec, seed, names, μ, τ, θ, their cohort mean, body masses)."""
    from bayesfoot.models import get_model

    n_s = t.shape[0]
    subjects = [f"GEN{s + 1:02d}" for s in range(n_s)]
    title = f"SYNTHETIC calibration-bench cohort {spec.name!r}{' ' + label if label else ''}, seed {int(seed)}"
    ds = build_dataset(
        transmissibility=t[:, None], coherence=np.full((n_s, 1, len(locations), len(freqs)), COHERENCE),
        frequency=freqs, subjects=subjects, postures=[spec.posture], locations=locations,
        anthropometry={"body_mass_kg": mass}, apparent_mass=am_obs[None, :], frequency_am=freqs_am,
        attrs={"synthetic": 1, "title": title, "source": "bayesfoot.data.generators (SYNTHETIC)",
               "generator": GENERATOR, "seed": int(seed), "spec": json.dumps(spec.to_dict(), sort_keys=True)},
    )
    truth = {
        "spec": spec.to_dict(), "seed": int(seed), "param_names": list(get_model(spec.model).param_names),
        "subjects": subjects, "mu": pop["mu"].tolist(), "tau": pop["tau"].tolist(), "theta": theta.tolist(),
        "cohort_mean": theta.mean(axis=0).tolist(), "body_mass_kg": mass.tolist(),
    }
    return validate(ds, source=title), truth


@float64
def simulate(spec: CohortSpec, seed: int) -> tuple[xr.Dataset, dict]:
    """One SYNTHETIC cohort of ``spec`` and ``seed``: (dataset in the measurement schema, truth).

    The dataset holds one posture, the 17 area markers' transmissibilities (subject, posture, location,
    frequency) and the COHORT-MEAN normalised apparent mass (posture, frequency_am). Attributes: ``synthetic``
    = 1, ``title`` "SYNTHETIC …" naming the spec and seed, ``source``, ``generator``, ``seed`` and ``spec``
    (JSON). The truth (JSON-ready lists and floats): ``mu``, ``tau`` (P,), ``theta`` (S, P) and ``cohort_mean``
    = θ.mean(0) (P,) [log units], ``param_names``, ``subjects``, ``body_mass_kg`` (S,), ``gain_re``/``gain_im``
    (S, M) each marker's complex gain, ``gain_a``/``gain_phi`` (S, M) its draws, ``markers``, and where drawn
    ``toe_fr_hz``/``toe_zeta`` (S,) and ``mg2a`` (per parameter, (S,)).
    """
    from bayesfoot.models import get_model

    if spec.truth == "prior":
        return simulate_prior(spec, seed)
    m = get_model(spec.model)
    areas = tuple(m.outputs)
    if set(areas) != set(AREAS):
        raise BayesfootError(f"cohort spec {spec.name!r}: model {spec.model!r} has outputs {areas}; the generator "
                             f"maps the five areas {AREAS} to markers")
    n_s = spec.n_subjects
    freqs, freqs_am = frequency_grid(spec.freq_hz), frequency_grid(spec.freq_am_hz)

    pop = draw_population(spec, stream(spec, seed, _POPULATION))
    z = stream(spec, seed, _SUBJECTS).standard_normal((n_s, m.n_params))
    theta = pop["mu"] + pop["tau"] * z
    mean_kg, sd_kg = spec.body_mass_kg
    mass = np.clip(mean_kg + sd_kg * stream(spec, seed, _MASS).standard_normal(n_s), *BODY_MASS_RANGE_KG)

    t_area, am_model = model_responses(spec, theta, mass, freqs, freqs_am)

    rng_g = stream(spec, seed, _GAINS)
    n_m = len(AREA_MARKER_LIST)
    gain_a = spec.gain_sd * rng_g.standard_normal((n_s, n_m))
    gain_phi = spec.gain_sd * rng_g.standard_normal((n_s, n_m))
    gains = (1 + gain_a) * np.exp(1j * gain_phi)

    truth_extra: dict = {}
    toe = None
    if spec.toe_resonance:
        rng_t = stream(spec, seed, _TOES)
        fr = TOE_FR_HZ * np.exp(TOE_FR_SD * rng_t.standard_normal(n_s))
        zeta = TOE_ZETA * np.exp(TOE_ZETA_SD * rng_t.standard_normal(n_s))
        toe = np.stack([sdof_factor(freqs, fr[s], zeta[s]) for s in range(n_s)])
        truth_extra |= {"toe_fr_hz": fr.tolist(), "toe_zeta": zeta.tolist()}

    t = marker_transmissibility(t_area, areas, gains, toe)
    rng_n = stream(spec, seed, _NOISE_T)
    t = t + spec.noise_sd * (rng_n.standard_normal(t.shape) + 1j * rng_n.standard_normal(t.shape))

    if spec.apparent_mass == "model":
        am_subjects = am_model
    else:
        am_subjects, mg2a = independent_apparent_mass(freqs_am, n_s, stream(spec, seed, _AM_BODY))
        truth_extra["mg2a"] = {k: v.tolist() for k, v in mg2a.items()}
    am_mean = am_subjects.mean(axis=0)
    rng_am = stream(spec, seed, _NOISE_AM)
    am_sd = AM_NOISE_REL * np.abs(am_mean)
    am_obs = am_mean + am_sd * (rng_am.standard_normal(am_mean.shape) + 1j * rng_am.standard_normal(am_mean.shape))

    ds, truth = cohort_dataset(spec, seed, "", t, list(AREA_MARKER_LIST), freqs, am_obs, freqs_am, mass, pop,
                               theta)
    truth |= {"markers": list(AREA_MARKER_LIST), "gain_a": gain_a.tolist(), "gain_phi": gain_phi.tolist(),
              "gain_re": gains.real.tolist(), "gain_im": gains.imag.tolist()} | truth_extra
    return ds, truth
