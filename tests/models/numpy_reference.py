"""Independent plain-numpy implementation of the foot-ankle models of MODEL.md.

This module is a *test oracle*: it is written from ``shared/design/MODEL.md``
alone (not from ``bayesfoot.models``) and is deliberately simple and slow.

- The nonlinear point positions and element elongations of MODEL.md §1/§3 are
  written out as functions of the generalised coordinates ``q``.
- Their Jacobians at the static configuration q0 are taken by complex-step
  differentiation (exact to rounding for these analytic functions; a central
  finite-difference variant is kept for a self-check), never hand-derived.
- M, K, C are assembled as in §2/§3 and the frequency response of §4 is solved
  frequency by frequency with :func:`numpy.linalg.solve`.

Every number is typed in from MODEL.md (not read from ``thesis.toml``) so that
a wrong table in the shared reference file would show up as a disagreement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# ---------------------------------------------------------------- constants
# MODEL.md §2 (thesis Table 4): segments I..IV
SEG_MASS = np.array([0.294, 0.294, 0.196, 0.098])  # [kg]
SEG_LENGTH = np.array([0.046, 0.085, 0.070, 0.060])  # [m]
SEG_INERTIA = np.array([28e-5, 10e-7, 14e-6, 15e-7])  # [kg m^2], centroidal
M_FOOT = float(SEG_MASS.sum())  # [kg]

# MODEL.md §5: (theta1, theta2, theta3) per posture [deg]
POSTURE_DEG = {
    "backward": (45.0, 66.0, 80.0),
    "neutral": (49.0, 69.0, 82.0),
    "forward": (52.0, 74.0, 85.0),
}

# MODEL.md §3 / thesis Table 8: Matsumoto & Griffin model 2a, normalised per kg
MG2A = {"k1": 4390.0, "c1": 37.1, "m1": 0.574, "k2": 553.0, "c2": 11.8, "m2": 0.394}

# thesis Table 17 (fas8, per posture); c_f = 0 in the thesis
TABLE17_K = {
    "neutral": [156000.0, 106.0, 4.52, 20760.0, 133300.0, 94590.0, 453.0, 19660.0],
    "forward": [156000.0, 106.0, 4.20, 23480.0, 125300.0, 77870.0, 602.4, 19660.0],
    "backward": [156000.0, 105.9, 4.02, 20300.0, 144900.0, 102800.0, 424.4, 19660.0],
}
TABLE17_C = {
    "neutral": [1319.0, 0.33, 0.39, 5608.0, 135.5, 0.0, 62.34, 419.5],
    "forward": [1319.0, 0.35, 0.25, 5612.0, 116.0, 0.0, 62.00, 419.5],
    "backward": [1319.0, 0.33, 0.42, 5594.0, 132.8, 0.0, 62.09, 419.5],
}

OUTPUTS = ("heel", "ankle", "midfoot", "forefoot", "toes")
_OUTPUT_POINT = {"heel": "H", "ankle": "A", "midfoot": "N", "forefoot": "Mt", "toes": "T"}


@dataclass(frozen=True)
class RefModel:
    """Static description of one model variant (MODEL.md §1-§3)."""

    name: str
    coords: tuple[str, ...]  # free coordinates, then "u" last
    elements: tuple[str, ...]  # element letters in parameter order
    body_fractions: dict  # coordinate name -> mass as a fraction of M/2

    @property
    def n_free(self) -> int:
        return len(self.coords) - 1

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(f"k_{e}" for e in self.elements) + tuple(f"c_{e}" for e in self.elements)


MODELS = {
    "fas8": RefModel(
        name="fas8",
        coords=("yA", "yB", "yC", "th1", "th2", "th3", "th4", "u"),
        elements=tuple("abcdefgh"),
        body_fractions={"yB": MG2A["m1"], "yC": MG2A["m2"]},
    ),
    "fas7": RefModel(
        name="fas7",
        coords=("yA", "yB", "th1", "th2", "th3", "th4", "u"),
        elements=tuple("abcdefg"),
        body_fractions={"yB": 1.0},
    ),
}


def carried_mass(model_name: str, body_mass: float) -> float:
    """Total static mass carried by one foot [kg]: body share + foot segments."""
    model = MODELS[model_name]
    return sum(model.body_fractions.values()) * body_mass / 2.0 + M_FOOT


# ------------------------------------------------------------- kinematics
def q0(model_name: str, posture: str) -> np.ndarray:
    """Static configuration: A at the origin, body/plate offsets 0, theta4 = 0."""
    model = MODELS[model_name]
    th1, th2, th3 = np.deg2rad(POSTURE_DEG[posture])
    values = {"th1": th1, "th2": th2, "th3": th3, "th4": 0.0}
    return np.array([values.get(c, 0.0) for c in model.coords], dtype=float)


def _named(model: RefModel, q):
    v = dict(zip(model.coords, q, strict=True))
    v.setdefault("yC", 0.0 * q[0])  # fas7 has no C
    return v


def points(model: RefModel, q) -> dict:
    """Nonlinear positions of the points of MODEL.md §1 as (x, y) pairs."""
    v = _named(model, q)
    L1, L2, L3, L4 = SEG_LENGTH
    A = (0.0 * v["yA"], v["yA"])
    H = (A[0] - L1 * np.sin(v["th1"]), A[1] - L1 * np.cos(v["th1"]))
    N = (A[0] + L2 * np.sin(v["th2"]), A[1] - L2 * np.cos(v["th2"]))
    Mt = (N[0] + L3 * np.sin(v["th3"]), N[1] - L3 * np.cos(v["th3"]))
    T = (Mt[0] + L4 * np.cos(v["th4"]), Mt[1] + L4 * np.sin(v["th4"]))
    return {"A": A, "H": H, "N": N, "Mt": Mt, "T": T}


def _mid(p, r):
    return ((p[0] + r[0]) / 2.0, (p[1] + r[1]) / 2.0)


def inertial_coords(model: RefModel, q) -> np.ndarray:
    """(xG1, yG1, th1, ..., xG4, yG4, th4, yB[, yC]) — MODEL.md §2."""
    v = _named(model, q)
    p = points(model, q)
    g = [_mid(p["A"], p["H"]), _mid(p["A"], p["N"]), _mid(p["N"], p["Mt"]), _mid(p["Mt"], p["T"])]
    out = []
    for gi, th in zip(g, ("th1", "th2", "th3", "th4"), strict=True):
        out += [gi[0], gi[1], v[th]]
    out += [v[c] for c in model.body_fractions]
    return np.array(out)


def inertia_diag(model: RefModel, body_mass: float) -> np.ndarray:
    d = []
    for m, J in zip(SEG_MASS, SEG_INERTIA, strict=True):
        d += [m, m, J]
    d += [frac * body_mass / 2.0 for frac in model.body_fractions.values()]
    return np.array(d)


def elongations(model: RefModel, q) -> np.ndarray:
    """Element elongations delta_j(q) of MODEL.md §3, in model.elements order."""
    v = _named(model, q)
    p = points(model, q)
    dx = p["Mt"][0] - p["H"][0]
    dy = p["Mt"][1] - p["H"][1]
    table = {
        "a": v["yB"] - v["yA"],
        "b": v["th3"] - v["th2"],
        "c": v["th4"] - v["th3"],
        "d": np.sqrt(dx * dx + dy * dy),  # analytic form, complex-step safe
        "e": p["H"][1] - v["u"],
        "f": p["Mt"][1] - v["u"],
        "g": p["T"][1] - v["u"],
        "h": v["yC"] - v["yB"],
    }
    return np.array([table[e] for e in model.elements])


def output_heights(model: RefModel, q) -> np.ndarray:
    p = points(model, q)
    return np.array([p[_OUTPUT_POINT[o]][1] for o in OUTPUTS])


def jacobian(fun, x0: np.ndarray, method: str = "complex") -> np.ndarray:
    """d fun / d x at x0, by complex step (default) or central differences."""
    x0 = np.asarray(x0, dtype=float)
    cols = []
    for k in range(x0.size):
        if method == "complex":
            h = 1e-30
            x = x0.astype(complex)
            x[k] += 1j * h
            cols.append(np.imag(fun(x)) / h)
        elif method == "central":
            h = 1e-6
            xp, xm = x0.copy(), x0.copy()
            xp[k] += h
            xm[k] -= h
            cols.append((fun(xp) - fun(xm)) / (2 * h))
        else:
            raise ValueError(method)
    return np.stack(cols, axis=1)


@dataclass(frozen=True)
class Linearised:
    M: np.ndarray  # (n, n) mass matrix incl. the constrained coordinate u (last)
    G: np.ndarray  # (n_el, n) element gradients g_j (rows)
    P: np.ndarray  # (5, n) output-height gradients dyP/dq (rows)
    n_free: int


def linearise(model_name: str, posture: str, body_mass: float, method: str = "complex"):
    model = MODELS[model_name]
    x0 = q0(model_name, posture)
    JG = jacobian(lambda q: inertial_coords(model, q), x0, method)
    M = JG.T @ np.diag(inertia_diag(model, body_mass)) @ JG
    G = jacobian(lambda q: elongations(model, q), x0, method)
    P = jacobian(lambda q: output_heights(model, q), x0, method)
    return Linearised(M=M, G=G, P=P, n_free=model.n_free)


# ------------------------------------------------------------- response
def _check_freqs(freqs):
    f = np.atleast_1d(np.asarray(freqs, dtype=float))
    if np.any(f <= 0) or np.any(np.diff(f) <= 0):
        raise ValueError("freqs must be positive and increasing")
    return f


def insole_impedance(omega, k, c, eta):
    """z_insole = k(1 + i eta) + i omega c, shape (n_freq, 3)."""
    omega = np.asarray(omega)[:, None]
    return np.asarray(k)[None, :] * (1 + 1j * np.asarray(eta)[None, :]) + 1j * omega * np.asarray(c)[None, :]


def reference_response(
    model_name: str,
    theta,
    posture: str = "neutral",
    body_mass: float = 70.0,
    freqs=None,
    insole=None,
    am_method: str = "reaction",
    return_both: bool = False,
):
    """Transmissibility (n_f, 5) and normalised apparent mass (n_f,).

    ``theta`` is log k (elements in letter order) then log c. ``insole`` is
    ``None`` or a tuple ``(k, c, eta)`` of length-3 arrays for pads e, f, g.
    With ``return_both`` the apparent mass is returned from both the
    reaction row and the pad forces: ``(T, am_reaction, am_pads)``.
    """
    model = MODELS[model_name]
    theta = np.asarray(theta, dtype=float)
    n_el = len(model.elements)
    if theta.shape != (2 * n_el,):
        raise ValueError(f"theta must have length {2 * n_el}")
    f = _check_freqs(freqs)
    k = np.exp(theta[:n_el])
    c = np.exp(theta[n_el:])
    lin = linearise(model_name, posture, body_mass)
    nF = lin.n_free
    omega = 2 * np.pi * f

    z = k[None, :] + 1j * omega[:, None] * c[None, :]  # (n_f, n_el)
    pads = [model.elements.index(e) for e in "efg"]
    if insole is not None:
        zi = insole_impedance(omega, *insole)
        z[:, pads] = 1.0 / (1.0 / z[:, pads] + 1.0 / zi)

    T = np.empty((f.size, len(OUTPUTS)), dtype=complex)
    am_r = np.empty(f.size, dtype=complex)
    am_p = np.empty(f.size, dtype=complex)
    for i, w in enumerate(omega):
        D = -(w**2) * lin.M + (lin.G.T * z[i]) @ lin.G
        X = np.empty(nF + 1, dtype=complex)
        X[nF] = 1.0  # U = 1
        X[:nF] = np.linalg.solve(D[:nF, :nF], -D[:nF, nF])
        T[i] = lin.P @ X
        am_r[i] = (D[nF] @ X) / (-(w**2))
        am_p[i] = np.sum(-z[i, pads] * (lin.G[pads] @ X)) / (-(w**2))
    norm = body_mass / 2.0
    am_r /= norm
    am_p /= norm
    if return_both:
        return T, am_r, am_p
    if am_method == "reaction":
        return T, am_r
    if am_method == "pads":
        return T, am_p
    raise ValueError(am_method)


def default_log_params(model_name: str, posture: str = "neutral", c_f: float = 1.0):
    """log of thesis Table 17 (fas7: elements a..g of it); c_f (0 there) set to ``c_f``."""
    n_el = len(MODELS[model_name].elements)
    k = np.array(TABLE17_K[posture][:n_el])
    c = np.array(TABLE17_C[posture][:n_el])
    c[5] = c_f
    return np.log(np.concatenate([k, c]))


def mg2a_reference(freqs, k1=None, c1=None, m1=None, k2=None, c2=None, m2=None):
    """Model 2a normalised apparent mass by a 2-DOF solve: ground-(k1,c1)-m1-(k2,c2)-m2."""
    p = dict(MG2A)
    for name, val in (("k1", k1), ("c1", c1), ("m1", m1), ("k2", k2), ("c2", c2), ("m2", m2)):
        if val is not None:
            p[name] = val
    out = []
    for w in 2 * np.pi * np.atleast_1d(np.asarray(freqs, dtype=float)):
        z1 = p["k1"] + 1j * w * p["c1"]
        z2 = p["k2"] + 1j * w * p["c2"]
        D = np.array([[z1 + z2 - w**2 * p["m1"], -z2], [-z2, z2 - w**2 * p["m2"]]])
        x = np.linalg.solve(D, np.array([z1, 0.0]))  # base U = 1
        # Newton: base force = sum of m_i * acceleration_i (better conditioned
        # at low frequency than z1 * (U - x1), which cancels)
        out.append(p["m1"] * x[0] + p["m2"] * x[1])
    return np.array(out)
