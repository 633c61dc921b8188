"""Run configuration of a calibration: model, data selection, priors, likelihood, sampler."""

from __future__ import annotations

import dataclasses
import json
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from bayesfoot.errors import BayesfootError

LIKELIHOODS = ("normal", "student")
#: residual models beyond white noise: a complex gain error per subject and area
DISCREPANCIES = ("none", "gain")
#: HalfNormal scale of the gain discrepancy's sds per area, of the offset g0 and the drift g1 (``discrepancy`` "gain")
GAIN_PRIOR_SCALE = 0.1
#: options of earlier versions that no longer exist; a stored configuration that has them reads back without them
REMOVED_OPTIONS = ("random_effects", "informed_threshold", "pool_threshold", "tau_scale_uninformed",
                   "coherence_weighting", "mass_covariate", "noise_scale",
                   "am_discrepancy_subject", "am_discrepancy_subject_basis", "lsq_weighting",
                   "precision")
#: what a run made before these options existed did (read back by :meth:`RunConfig.from_json`)
BEFORE_OPTION = {"target_accept": 0.85, "frequency_stride": 1,
                 "frf_correction": False,
                 "posture_deviation": False}
#: the shortest warm-up with which the subjects' dense blocks are estimated without regularisation (docs/method.md,
#: "Sampler")
FULL_WARMUP = 300
#: the options of a configuration file's [model] table: what the model is (its physics, band, priors, components)
MODEL_OPTIONS = ("model", "band_hz", "frequency_stride", "frf_correction", "prior_n", "tau_scale", "sigma_scale",
                 "likelihood", "student_df", "use_apparent_mass", "pooled", "discrepancy", "posture_effect_scale",
                 "posture_deviation", "exclude_areas", "toe_resonance", "toe_resonance_per_subject",
                 "am_discrepancy", "am_discrepancy_basis", "am_discrepancy_sd")
#: the options of its [sampler] table: how the posterior is sampled
SAMPLER_OPTIONS = ("chains", "warmup", "draws", "max_draws", "seed", "target_accept", "max_tree_depth", "dense_mass",
                   "dense_population", "regularize_mass", "shear", "init", "predictive_draws")


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines one posterior run; stored in the run file's attributes. The method behind each
    option, with its evidence, is in docs/method.md; docs/guide.md ("Configuration file") lists the keys.

    Options left None are resolved in ``__post_init__`` for the posture and recorded in :attr:`defaulted`.

    Model and data
      ``model``, ``posture`` (one of POSTURES, or "all": one joint model), ``band_hz`` (transmissibility band
      [Hz]); ``frequency_stride`` (default 2): the likelihood uses every that-many-th frequency of the band
      (neighbouring Welch bins are correlated); ``frf_correction`` (default on): where the data carry the H1
      estimator's kernel moments, the likelihood compares the data with E[H1] ≈ H + m1·H' + m2/2·H''
      (bayesfoot.data.estimator); ``exclude_areas``: areas left out of the likelihood and the least-squares
      start, still predicted; ``use_apparent_mass`` (default on).
    Priors (MODEL.md §7)
      μ_j ~ Normal(log V0_j, log(``prior_n``)/1.96): the thesis's bounds [V0/n, n·V0] are the central 95 %
      interval (default n = 10, the widest the thesis tried, §2.4.6). τ_j ~ HalfNormal(``tau_scale`` = 0.3)
      on the log scale (thesis Table 13: single-subject SDs 2–70 %). Every log-parameter varies between
      subjects except those in ``pooled``; subject effects are sampled in shrinkage coordinates
      (inference.layout, coordinates.theta_from_whitened).
    Likelihood
      ``likelihood`` "normal" or "student" (``student_df``); noise: one HalfNormal(``sigma_scale``) scale per
      area on real and imaginary parts and one for the apparent mass. ``discrepancy`` (default "gain"; "none"
      with the Student-t likelihood): each subject's area transmissibility is the model's times
      1 + g0 + g1·x_f, x_f the band scaled to [−½, ½], g0, g1 ~ CN(0, s²), s ~ HalfNormal(GAIN_PRIOR_SCALE)
      per area, integrated out exactly (likelihood.gain_marginal_loglik).
    Optional components (left None: off here; :func:`bayesfoot.inference.calibrate` chooses them for the data,
    on where the least-squares fit with one gains ΔBIC > 10, inference.components)
      ``toe_resonance``: the toes' response times a soft-tissue factor with f_r, ζ (bayesfoot.models.soft_tissue;
      priors inference.priors.toe_resonance_prior); ``toe_resonance_per_subject`` (default: with it): each
      subject's own f_r, ζ, log-normal about the population's (in a joint model one pair per posture);
      ``am_discrepancy``: the apparent mass times 1 + δ(f), δ complex, ``am_discrepancy_basis`` cubic B-splines
      with weights ~ Normal(0, ``am_discrepancy_sd``), shared by a posture's subjects (inference.am_discrepancy).
    Joint model (posture "all")
      posture log-changes δ ~ Normal(0, ``posture_effect_scale`` = 0.5) relative to neutral;
      ``posture_deviation`` (default on): θ_{s,p} = μ_p + b_s + e_{s,p}, e ~ Normal(0, ω), ω's prior τ's. The
      toe factor, the apparent-mass discrepancy and the shear need the posture deviations.
    Sampler
      ``chains``, ``warmup``, ``draws``, ``seed``, ``max_tree_depth``, ``predictive_draws``; ``max_draws``
      (default 3 × ``draws``): after ``draws`` the chains go on in chunks, each as long as the bulk ESS's growth
      predicts, until the convergence checks on R-hat and bulk ESS pass or ``max_draws`` per chain are drawn
      (sampling.more_draws; ``max_draws = draws``: exactly ``draws``); ``target_accept``
      (default 0.9 for one posture, 0.85 for "all"); ``init`` "lsq" (the noise-weighted least-squares fits,
      inference.start) or "prior"; ``shear`` (default: on where parameters are pooled): each subject's site in
      coordinates sheared along the pooled parameters, slopes from the Hessian at the posterior mode
      (inference.shear; the same model, other coordinates); ``dense_mass`` (default: a dense block per subject,
      started from the least-squares information), ``dense_population`` (a dense block over the population
      sites; default off, on when ``dense_mass`` is set without it, never with a diagonal mass);
      ``regularize_mass``: NumPyro's shrinkage of each warm-up window's covariance, (n/(n+5))·C +
      10⁻³·(5/(n+5))·I (default on, off for one posture's dense subject blocks with at least
      :data:`FULL_WARMUP` warm-up iterations).
    Every run samples in float64.
    """

    model: str = "fas8"
    posture: str = "backward"
    band_hz: tuple[float, float] = (10.0, 100.0)
    frequency_stride: int | None = None  # None: 2 (every second bin), for one posture and for "all"
    frf_correction: bool = True
    prior_n: float = 10.0
    tau_scale: float = 0.3
    sigma_scale: float = 0.2
    likelihood: str = "normal"
    student_df: float = 4.0
    use_apparent_mass: bool = True
    chains: int = 4
    warmup: int = 500
    draws: int = 1000
    max_draws: int | None = None  # None: 3 × draws; more draws than ``draws`` only while the checks fail
    seed: int = 0
    target_accept: float | None = None  # None: one posture 0.9; 0.85 for "all"
    max_tree_depth: int = 8
    dense_mass: bool | None = None  # None: dense subject blocks for one posture in float64, else diagonal
    dense_population: bool | None = None  # with dense_mass: a dense block over the population sites too
    regularize_mass: bool | None = None  # NumPyro's shrinkage of the adapted covariance towards 1e-3 I
    predictive_draws: int = 200
    init: str = "lsq"
    pooled: tuple[str, ...] = ()  # parameters the user pools (one value for every subject); the others vary
    discrepancy: str | None = None  # None: "gain", or "none" with the Student-t likelihood
    posture_effect_scale: float = 0.5
    posture_deviation: bool | None = None  # None: on for "all"; each subject's values deviate per posture
    exclude_areas: tuple[str, ...] = ()
    toe_resonance: bool | None = None  # None: chosen for the data by calibrate (inference.components)
    toe_resonance_per_subject: bool | None = None  # None: on with the toe resonance
    am_discrepancy: bool | None = None  # None: chosen for the data by calibrate (inference.components)
    am_discrepancy_basis: int = 10
    am_discrepancy_sd: float = 0.25
    shear: bool | None = None  # None: on where parameters are pooled ("all": with posture deviations)
    extra: dict = field(default_factory=dict)
    #: the options above that were left unset (None) and resolved for this posture; :meth:`for_job` redoes them
    defaulted: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        single = self.posture != "all"
        defaulted = set(self.defaulted)

        def use_default(name: str, value) -> None:
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
                defaulted.add(name)

        use_default("posture_deviation", not single)
        # the joint model's toe factor, shear and apparent-mass discrepancy need its posture deviations (docstring)
        extras = single or self.posture_deviation
        use_default("discrepancy", "none" if self.likelihood != "normal" else "gain")
        for name, value in (("toe_resonance", False), ("am_discrepancy", False),
                            ("shear", bool(extras and self.pooled)),
                            ("frequency_stride", 2)):
            use_default(name, value)
        use_default("toe_resonance_per_subject", self.toe_resonance)
        if self.dense_mass is None:  # the default's dense blocks are the subjects' own
            use_default("dense_mass", True)
            use_default("dense_population", False)
        use_default("dense_population", bool(self.dense_mass))  # no population block in a diagonal mass
        use_default("regularize_mass", not (single and self.dense_mass and not self.dense_population
                                            and self.warmup >= FULL_WARMUP))
        use_default("target_accept", 0.9 if single else 0.85)
        use_default("max_draws", 3 * self.draws)
        object.__setattr__(self, "defaulted", tuple(sorted(defaulted)))
        lo, hi = self.band_hz
        if not (0 < lo < hi):
            raise BayesfootError(f"band must satisfy 0 < low < high Hz, got {self.band_hz}")
        if (isinstance(self.frequency_stride, bool) or not isinstance(self.frequency_stride, int)
                or self.frequency_stride < 1):
            raise BayesfootError(f"frequency_stride must be a whole number >= 1, got {self.frequency_stride!r}")
        if self.prior_n <= 1:
            raise BayesfootError(f"prior bound factor n must be > 1, got {self.prior_n}")
        if self.likelihood not in LIKELIHOODS:
            raise BayesfootError(f"likelihood must be one of {', '.join(LIKELIHOODS)}, got {self.likelihood!r}")
        for name in ("chains", "warmup", "draws"):
            if getattr(self, name) < 1:
                raise BayesfootError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.max_draws < self.draws:
            raise BayesfootError(f"max_draws ({self.max_draws}) must be at least draws ({self.draws})")
        if len(set(self.pooled)) != len(self.pooled):
            raise BayesfootError(f"pooled names a parameter twice: {', '.join(self.pooled)}")
        if self.discrepancy not in DISCREPANCIES:
            raise BayesfootError(
                f"discrepancy must be one of {', '.join(DISCREPANCIES)}, got {self.discrepancy!r}")
        if self.discrepancy != "none" and self.likelihood != "normal":
            raise BayesfootError(
                f"the {self.discrepancy} discrepancy needs the normal likelihood")
        if self.posture_effect_scale <= 0:
            raise BayesfootError(f"posture effect scale must be positive, got {self.posture_effect_scale}")
        if len(set(self.exclude_areas)) != len(self.exclude_areas):
            raise BayesfootError(f"exclude_areas names an area twice: {', '.join(self.exclude_areas)}")
        if self.toe_resonance and "toes" in self.exclude_areas:
            raise BayesfootError("toe_resonance models the toes: it cannot be combined with excluding the toes "
                                 "(exclude_areas)")
        if self.toe_resonance_per_subject and not self.toe_resonance:
            raise BayesfootError("toe_resonance_per_subject needs the toe resonance: set toe_resonance = true "
                                 "(and keep the toes in the likelihood)")
        if self.am_discrepancy and not self.use_apparent_mass:
            raise BayesfootError("am_discrepancy models the apparent mass: it cannot be combined with "
                                 "use_apparent_mass = false")
        if self.posture_deviation and single:
            raise BayesfootError("posture_deviation is available for posture all, not one posture")
        if self.am_discrepancy_basis < 4:
            raise BayesfootError(f"apparent-mass discrepancy needs at least 4 basis functions, got "
                                 f"{self.am_discrepancy_basis}")
        if self.am_discrepancy_sd <= 0:
            raise BayesfootError(f"apparent-mass discrepancy prior sd must be positive, got {self.am_discrepancy_sd}")
        if self.dense_population and not self.dense_mass:
            raise BayesfootError("dense_population needs dense_mass = true")
        if not 0 < self.target_accept < 1:
            raise BayesfootError(f"target_accept must lie between 0 and 1, got {self.target_accept:g}")
        if self.init not in ("lsq", "prior"):
            raise BayesfootError(f"init must be 'lsq' or 'prior', got {self.init!r}")

    def with_components(self, chosen: dict[str, bool]) -> RunConfig:
        """These settings with the optional components ``chosen`` (option name -> on) for a data set
        (inference.components); the options that follow them and were left unset are resolved again. The chosen
        options stay in :attr:`defaulted`, so that another posture or data set chooses them afresh."""
        if not chosen:
            return self
        unset = {name: None for name in self.defaulted if name not in chosen}
        return dataclasses.replace(self, defaulted=tuple(chosen), **unset, **chosen)

    def for_job(self, posture: str, band_hz: tuple[float, float]) -> RunConfig:
        """These settings for another posture and band, with the options left unset resolved for that posture.

        ``dataclasses.replace`` alone would keep them as resolved for this posture, although
        some defaults differ for the joint model (posture "all"). The joint model's own option
        ``posture_deviation`` applies to a joint fit only: another posture's fit gets its default (off).
        """
        unset = {name: None for name in self.defaulted}
        if posture != "all":
            unset["posture_deviation"] = None
        return dataclasses.replace(self, posture=posture, band_hz=tuple(band_hz), defaulted=(), **unset)

    def model_options(self) -> ModelOptions:
        """The options the NumPyro model itself reads (:class:`ModelOptions`)."""
        return ModelOptions(**{f.name: getattr(self, f.name) for f in dataclasses.fields(ModelOptions)})

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> RunConfig:
        """Inverse of :meth:`to_json` (JSON lists back to tuples). A configuration stored before an option
        existed gets the value its run was made with (:data:`BEFORE_OPTION`), not today's default; options since
        removed (:data:`REMOVED_OPTIONS`) are dropped."""
        stored = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(text).items()
                  if k not in REMOVED_OPTIONS}
        stored["defaulted"] = tuple(k for k in stored.get("defaulted", ()) if k not in REMOVED_OPTIONS)
        stored.setdefault("max_draws", stored.get("draws", cls.draws))  # made before it existed: exactly draws
        return cls(**(BEFORE_OPTION | stored))


@dataclass(frozen=True)
class ModelOptions:
    """What the NumPyro model is beyond the arrays it closes over (hierarchical.ModelInputs): the residual
    distribution, the noise and discrepancy priors and the optional components; :meth:`RunConfig.model_options`
    takes them from a run's configuration. Fields as in :class:`RunConfig`."""

    likelihood: str
    student_df: float
    sigma_scale: float
    discrepancy: str
    am_discrepancy: bool
    am_discrepancy_basis: int
    am_discrepancy_sd: float
    toe_resonance: bool
    toe_resonance_per_subject: bool
    posture_deviation: bool


def _option_value(name: str, value, kind, where: str):
    """``value`` (as TOML reads it) checked against the type hint ``kind`` of option ``name``; lists become
    tuples. Raises a one-line :class:`BayesfootError` naming ``where`` and the option."""
    args = [a for a in typing.get_args(kind) if a is not type(None)]
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        if len(args) != 1:
            raise TypeError(f"option {name}: unsupported type {kind}")
        kind, args = args[0], list(typing.get_args(args[0]))
    origin = typing.get_origin(kind) or kind
    if origin is tuple:
        if not isinstance(value, list):
            raise BayesfootError(f"{where}: {name} must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_option_value(name, v, args[0], where) for v in value)
        if len(value) != len(args):
            raise BayesfootError(f"{where}: {name} must be a list of {len(args)} values, got {value!r}")
        return tuple(_option_value(name, v, a, where) for v, a in zip(value, args))
    ok = {bool: isinstance(value, bool), str: isinstance(value, str),
          int: isinstance(value, int) and not isinstance(value, bool),
          float: isinstance(value, int | float) and not isinstance(value, bool)}.get(origin)
    if ok is None:
        raise TypeError(f"option {name}: unsupported type {kind}")
    if not ok:
        raise BayesfootError(f"{where}: {name} must be {'a ' + origin.__name__ if origin is not int else 'an int'}"
                             f", got {value!r}")
    return float(value) if origin is float else value


def read_config_file(path: str | Path) -> dict:
    """The RunConfig options of a TOML file with a [model] table (:data:`MODEL_OPTIONS`) and a [sampler] table
    (:data:`SAMPLER_OPTIONS`), both optional, e.g.::

        [model]
        band_hz = [10, 100]
        toe_resonance = true

        [sampler]
        max_tree_depth = 9

    An unknown table or option, or a value of the wrong type, raises a one-line :class:`BayesfootError` naming
    the file, the table and the option.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise BayesfootError(f"--config {path}: cannot read it ({e.strerror or e})") from None
    try:
        tables = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise BayesfootError(f"--config {path}: not valid TOML ({e})") from None
    hints = typing.get_type_hints(RunConfig)
    known = {"model": MODEL_OPTIONS, "sampler": SAMPLER_OPTIONS}
    options: dict = {}
    for table, entries in tables.items():
        if table not in known or not isinstance(entries, dict):
            raise BayesfootError(f"--config {path}: unknown table or top-level key {table!r} (the file holds "
                                 "a [model] and a [sampler] table)")
        for name, value in entries.items():
            if name not in known[table]:
                other = next((t for t, names in known.items() if name in names), None)
                hint = f" (it belongs in [{other}])" if other else f" (known: {', '.join(known[table])})"
                raise BayesfootError(f"--config {path}: [{table}] has no option {name!r}{hint}")
            options[name] = _option_value(name, value, hints[name], f"--config {path}: [{table}]")
    return options
