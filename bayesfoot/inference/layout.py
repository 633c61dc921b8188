"""The random-effect layout: which log-parameters vary between subjects, and how each is sampled.

Every log-parameter varies between subjects, θ_s = μ + τ ⊙ z_s, unless the user pools it (``RunConfig.pooled``).
How each is sampled is fixed by the experimental design before the data are fitted:

- the design information of one subject is F = JᵀJ / σ₀², J the Jacobian of the model's transmissibility (real
  and imaginary parts, fitted areas, the run's frequencies) and, where it is measured per subject, of its
  apparent mass, with respect to the log-parameters at the prior's centre (thesis Table 17, the cohort's mean body
  mass of the thesis) and a nominal noise sd σ₀ = :data:`NOMINAL_NOISE_SD` per real or imaginary part;
- the design sd of parameter j is √((F + I/s²)⁻¹)_jj with s the τ prior's scale, what one subject's data alone
  would leave of its log-value;
- each parameter is sampled partially centred (Papaspiliopoulos, Roberts & Sköld 2007, Statist. Sci. 22:59):
  θ̃_s ~ N(c·μ, τ^c), θ_s = μ + τ^(1−c)·(θ̃_s − c·μ), which gives θ_s ~ N(μ, τ) for any c ∈ [0, 1], with
  c = τ₀²/(τ₀² + sd²), τ₀ the τ prior's median (:data:`HALFNORMAL_MEDIAN` × its scale): near 1 (centred)
  where one subject's data pin its value down, near 0 (non-centred) where they leave it to the population. For
  the normal hierarchy this c makes the conditional spread of θ̃_s independent of τ at τ = τ₀; its conditional
  mean still moves with μ, at the rate c·(1 − τ₀^(c−1)) (zero only at c = 0 or 1). A value between keeps both
  funnels open a little, so a parameter the design sees weakly but a cohort's truth makes visible (or the
  reverse) still samples.

Two cohorts measured on the same design therefore get the same layout, whatever their fits look like.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from bayesfoot._reference import thesis
from bayesfoot.errors import BayesfootError
from bayesfoot.models import get_model

#: σ₀: nominal measurement noise of a transmissibility or normalised apparent mass per real or imaginary part
NOMINAL_NOISE_SD = 0.03
#: the median of a HalfNormal(1) distribution, √2·erf⁻¹(½)
HALFNORMAL_MEDIAN = 0.6744897501960817


def design_body_mass_kg() -> float:
    """The thesis cohort's mean body mass [kg] (thesis.toml ``cohort.mass_kg.mean``)."""
    return float(thesis()["cohort"]["mass_kg"]["mean"])


def design_subject_sd(model: str, posture: str, freqs: np.ndarray, freqs_am: np.ndarray, area_mask: np.ndarray,
                      tau_scale: float) -> np.ndarray:
    """(P,) design sd of one subject's log-parameters (module docstring); ``freqs_am`` empty without a per-subject
    apparent mass."""
    m = get_model(model)
    fn = m.response_function(posture)
    fitted = np.flatnonzero(np.asarray(area_mask) > 0)
    n_t = len(freqs)
    f_all = jnp.asarray(np.concatenate([np.asarray(freqs, float), np.asarray(freqs_am, float)]))
    mass = design_body_mass_kg()

    def outputs(theta):
        t, am = fn(theta, mass, f_all)
        x = jnp.concatenate([t[:n_t, fitted].ravel(), am[n_t:]])
        return jnp.concatenate([x.real, x.imag])

    jac = np.asarray(jax.jacfwd(outputs)(jnp.asarray(m.default_log_params(posture))))
    info = jac.T @ jac / NOMINAL_NOISE_SD**2 + np.eye(m.n_params) / tau_scale**2
    return np.sqrt(np.diag(np.linalg.inv(info)))


def centring_by_design(sd: np.ndarray, tau_scale: float) -> np.ndarray:
    """(P,) centring c = τ₀²/(τ₀² + sd²) of each parameter, τ₀ the median of HalfNormal(``tau_scale``)."""
    tau0 = HALFNORMAL_MEDIAN * tau_scale
    return tau0**2 / (tau0**2 + np.asarray(sd, float) ** 2)


def pooled_mask(names: tuple[str, ...], pooled: tuple[str, ...]) -> np.ndarray:
    """Boolean (P,) of the parameters the user pools (one value for every subject); unknown names are refused."""
    unknown = [p for p in pooled if p not in names]
    if unknown:
        raise BayesfootError(f"--pool: unknown parameter {', '.join(unknown)}; the model's are {', '.join(names)}")
    return np.isin(np.asarray(names), np.asarray(pooled, dtype=str))


def random_effect_layout(centring: np.ndarray, pooled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the subject-varying parameters, their centring c: 1 centred, 0 non-centred)."""
    varying = np.flatnonzero(~np.asarray(pooled, bool))
    return varying, np.asarray(centring, float)[varying]
