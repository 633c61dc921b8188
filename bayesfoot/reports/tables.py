"""Report tables from a run file: parameters, contraction, diagnostics, thesis error ε, coverage.

All functions take groups of one posture (:class:`~bayesfoot.reports.runfile.PostureView`)
or the whole InferenceData and return pandas DataFrames; nothing is refitted.
"""

from __future__ import annotations

import warnings

import arviz as az
import numpy as np
import pandas as pd

from bayesfoot.inference.labels import readable_labels
from bayesfoot.inference.lsq import thesis_epsilon
from bayesfoot.inference.sampling import POPULATION_SITES as INFERENCE_POPULATION_SITES
from bayesfoot.inference.sampling import population_summary
from bayesfoot.models import get_model
from bayesfoot.reports.runfile import SAMPLE_DIMS, PostureView, band_index, complex_var, draws

#: Central interval shown everywhere in the report.
LEVEL = 0.90
Q_LO, Q_HI = (1 - LEVEL) / 2, 1 - (1 - LEVEL) / 2
#: z of the central 90 % interval of a normal distribution.
Z90 = 1.6448536269514722
#: Population-level sites a run may hold (diagnosed in the R-hat/ESS table).
POPULATION_SITES = INFERENCE_POPULATION_SITES + ("change_pct",)
#: sd of HalfNormal(1): a HalfNormal(s) prior on τ has sd s·HALFNORMAL_SD.
HALFNORMAL_SD = float(np.sqrt(1 - 2 / np.pi))


def contraction(post_sd: np.ndarray, prior_sd: np.ndarray) -> np.ndarray:
    """Prior-to-posterior contraction 1 − var_post/var_prior (1: data decide it, 0: prior only)."""
    return 1.0 - np.asarray(post_sd) ** 2 / np.asarray(prior_sd) ** 2


def thesis_log_values(constant) -> np.ndarray:
    """log of the thesis Table 17 values of the posture (``thesis_log_value`` of a joint run, whose prior
    is centred on the reference posture; else the prior centre, which is the thesis value)."""
    name = "thesis_log_value" if "thesis_log_value" in constant else "prior_mu_loc"
    return constant[name].values


def population_table(view: PostureView, model: str) -> pd.DataFrame:
    """Per parameter: thesis value and prior 90 % interval, posterior median and 90 % interval of exp(μ),
    τ (subject spread, log units), the contraction of μ and τ, and whether the data inform μ (the least-squares
    start's judgement, ``mu_informed``; runs made before it was recorded say "not recorded"). A joint run with
    ``posture_deviation`` adds ω, the spread of a subject's deviation from posture to posture (log units)."""
    m = get_model(model)
    mu = draws(view.posterior["mu"])  # (n, P) log scale
    tau = draws(view.posterior["tau"])
    thesis = np.exp(thesis_log_values(view.constant))
    loc = view.constant["prior_mu_loc"].values
    scale = view.constant["prior_mu_scale"].values
    tau_scale = view.constant["prior_tau_scale"].values
    varying = (view.constant["random_effect"].values.astype(bool) if "random_effect" in view.constant
               else np.std(tau, axis=0) > 0)
    informed = (np.where(view.constant["mu_informed"].values.astype(bool), "yes", "no")
                if "mu_informed" in view.constant else np.full(len(m.parameters), "not recorded"))
    q_mu = np.exp(np.quantile(mu, [Q_LO, 0.5, Q_HI], axis=0))
    q_tau = np.quantile(tau, [Q_LO, 0.5, Q_HI], axis=0)
    tau_contr = np.where(varying, contraction(tau.std(axis=0), tau_scale * HALFNORMAL_SD), np.nan)
    rows = []
    for j, p in enumerate(m.parameters):
        rows.append({
            "parameter": p.name, "alias": p.alias, "units": p.units,
            "thesis V0": thesis[j],
            "prior 5%": np.exp(loc[j] - Z90 * scale[j]), "prior 95%": np.exp(loc[j] + Z90 * scale[j]),
            "median": q_mu[1, j], "5%": q_mu[0, j], "95%": q_mu[2, j],
            "median / V0": q_mu[1, j] / thesis[j],
            "contraction mu": contraction(mu[:, j].std(), scale[j]),
            "data inform mu": informed[j],
            "tau median": q_tau[1, j] if varying[j] else np.nan,
            "tau 5%": q_tau[0, j] if varying[j] else np.nan,
            "tau 95%": q_tau[2, j] if varying[j] else np.nan,
            "contraction tau": tau_contr[j],
            "subject effect": "random" if varying[j] else "pooled",
        })
        if "omega" in view.posterior:
            q_omega = np.quantile(draws(view.posterior["omega"])[:, j], [Q_LO, 0.5, Q_HI])
            rows[-1] |= {f"omega {k}": q if varying[j] else np.nan for k, q in zip(("5%", "median", "95%"), q_omega)}
    return pd.DataFrame(rows)


#: columns of :func:`population_table` in the page's table of population medians; the rest go to the spread table
MEDIAN_COLUMNS = ["parameter", "alias", "units", "thesis V0", "prior 5%", "prior 95%", "median", "5%", "95%",
                  "median / V0", "contraction mu", "data inform mu"]


def split_population_table(pop: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(population medians, subject spread) halves of :func:`population_table`, each narrow enough for a page;
    the spread half has τ, its contraction and (joint runs with posture deviations) ω."""
    spread = ["parameter", "subject effect"] + [c for c in pop.columns if c.startswith(("tau", "contraction tau",
                                                                                         "omega"))]
    return pop[MEDIAN_COLUMNS], pop[spread]


def readable_number(x: float, digits: int = 4) -> str:
    """``x`` to ``digits`` significant figures without an exponent between 0.001 and 10⁷ (thousands separated by
    thin spaces: 164 600), else in scientific notation."""
    x = float(x)
    if not np.isfinite(x):
        return "–"
    if x == 0 or not 1e-3 <= abs(x) < 1e7:
        return f"{x:.{digits - 1}e}" if x else "0"
    decimals = digits - 1 - int(np.floor(np.log10(abs(x))))
    return f"{round(x, decimals):,.{max(0, decimals)}f}".replace(",", "\u2009")


def _g(x: float) -> str:
    return readable_number(x)


def _interval(lo: float, hi: float) -> str:
    return f"[{_g(lo)}, {_g(hi)}]"


def answer_table(pops: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The first screen's population table from :func:`population_table` of each posture: per parameter the
    population median exp(μ) with its 90 % interval (one column per posture of a joint run), the thesis value,
    and the subject spread τ (median and 90 % interval, or pooled)."""
    first = next(iter(pops.values()))
    out = pd.DataFrame({"parameter": first["parameter"], "units": first["units"]})
    for p, pop in pops.items():
        head = "" if len(pops) == 1 else f"{p}: "
        out[f"{head}median"] = [_g(x) for x in pop["median"]]
        out[f"{head}90 % interval"] = [_interval(lo, hi) for lo, hi in zip(pop["5%"], pop["95%"])]
        if len(pops) == 1:
            out["thesis V0"] = [_g(x) for x in pop["thesis V0"]]
    out["subject spread τ"] = [f"{_g(m)} {_interval(lo, hi)}" if e == "random" else "pooled"
                               for m, lo, hi, e in zip(first["tau median"], first["tau 5%"], first["tau 95%"],
                                                       first["subject effect"])]
    free = first["data inform mu"] == "no"
    out["parameter"] = [f"{n} *" if f else n for n, f in zip(out["parameter"], free)]
    return out


def noise_table(view: PostureView) -> pd.DataFrame:
    """Noise scales (real/imaginary sd of a transmissibility residual) per area, and of the apparent mass."""
    post = view.posterior
    sig = draws(post["sigma_t"])
    rows = [_quantile_row(f"sigma_t {a}", sig[:, i]) for i, a in enumerate(post["area"].values)]
    rows += [_quantile_row(name, draws(post[name]).ravel())  # scalars: AM noise, toe soft-tissue resonance
             for name in ("sigma_am", "toe_fr_hz", "toe_zeta", "toe_fr_sd", "toe_zeta_sd") if name in post]
    return pd.DataFrame(rows)


def _quantile_row(name: str, values: np.ndarray) -> dict:
    return {"quantity": name, "median": float(np.median(values)), "5%": float(np.quantile(values, Q_LO)),
            "95%": float(np.quantile(values, Q_HI))}


def reference_posture(idata: az.InferenceData) -> str:
    """The baseline of ``change_pct``: the run's posture that is not a contrast (neutral when present)."""
    contrasts = {str(c) for c in idata.posterior["contrast"].values}
    rest = [p for p in (str(x) for x in idata.posterior["posture"].values) if p not in contrasts]
    return rest[0] if rest else "neutral"


def change_table(idata: az.InferenceData) -> pd.DataFrame | None:
    """``--posture all`` runs: % change of each population median vs the reference posture (median, 90 %,
    P(change > 0)), next to the change between the thesis Table 17 values; None for single-posture runs."""
    post = idata.posterior
    if "change_pct" not in post:
        return None
    ch = post["change_pct"]
    ref = reference_posture(idata)
    cd = idata.constant_data
    loc = cd["thesis_log_value"] if "thesis_log_value" in cd else cd["prior_mu_loc"]
    rows = []
    for c in ch["contrast"].values:
        for p in ch["parameter"].values:
            x = draws(ch.sel(contrast=c, parameter=p)).ravel()
            thesis = np.nan
            if "posture" in loc.dims:
                thesis = 100 * np.expm1(float(loc.sel(posture=c, parameter=p) - loc.sel(posture=ref, parameter=p)))
            rows.append({"contrast": f"{c} vs {ref}", "parameter": str(p), "median %": np.median(x),
                         "5% %": np.quantile(x, Q_LO), "95% %": np.quantile(x, Q_HI),
                         "P(change > 0)": float(np.mean(x > 0)), "thesis %": thesis})
    return pd.DataFrame(rows)


def diagnostics_table(idata: az.InferenceData) -> pd.DataFrame:
    """R-hat, bulk/tail ESS and MCSE of every population-level quantity (pooled τ ≡ 0 left out),
    worst first (highest R-hat): ``quantity`` the ArviZ label, ``label`` as people read it
    (:func:`bayesfoot.inference.labels.readable_labels`), ``site`` the variable."""
    summ = population_summary(idata, POPULATION_SITES, kind="diagnostics")
    summ = summ.rename(columns={"r_hat": "R-hat", "ess_bulk": "ESS bulk", "ess_tail": "ESS tail",
                                "mcse_mean": "MCSE mean", "mcse_sd": "MCSE sd"})
    summ.index.name = "quantity"
    summ = summ[["R-hat", "ESS bulk", "ESS tail", "MCSE mean", "MCSE sd"]]
    out = summ.sort_values("R-hat", ascending=False, na_position="first").reset_index()
    out.insert(1, "label", readable_labels(out["quantity"], idata))
    out.insert(2, "site", [q.partition("[")[0] for q in out["quantity"]])
    return out


def diagnostics_by_site(dt: pd.DataFrame) -> pd.DataFrame:
    """Per site (variable) of :func:`diagnostics_table`: how many quantities, the worst R-hat and lowest bulk and
    tail ESS with the quantity at which each occurs; worst R-hat first."""
    rows = []
    for site, g in dt.groupby("site", sort=False):  # dt is worst R-hat first, NaN first: a group's first row
        low = g.sort_values("ESS bulk", na_position="first").iloc[0]
        rows.append({"site": site, "quantities": len(g),
                     "worst R-hat": g["R-hat"].iloc[0], "worst R-hat at": g["label"].iloc[0],
                     "lowest ESS bulk": low["ESS bulk"], "lowest ESS bulk at": low["label"],
                     "lowest ESS tail": g["ESS tail"].min()})
    return pd.DataFrame(rows).sort_values("worst R-hat", ascending=False, na_position="first").reset_index(drop=True)


def worst_quantities(dt: pd.DataFrame, n: int = 8) -> pd.DataFrame:
    """The ``n`` quantities of :func:`diagnostics_table` with the highest R-hat, labelled as people read them."""
    return dt.head(n).drop(columns=["quantity", "site"]).rename(columns={"label": "quantity"})


def subject_diagnostics(idata: az.InferenceData) -> dict:
    """Worst R-hat and lowest bulk ESS over all subject-level values θ (varying parameters only)."""
    theta = idata.posterior[["theta"]]
    spread = theta["theta"].std(SAMPLE_DIMS) > 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rhat = az.rhat(theta)["theta"].where(spread)
        ess = az.ess(theta, method="bulk")["theta"].where(spread)
    return {"max R-hat": float(rhat.max()), "min ESS bulk": float(ess.min())}


def sampler_table(idata: az.InferenceData, max_tree_depth: int | None) -> pd.DataFrame:
    """Per chain: draws, divergences, mean acceptance, share at the maximum tree depth, E-BFMI."""
    st = idata.sample_stats
    bfmi = np.atleast_1d(az.bfmi(idata))
    rows = []
    for i, c in enumerate(st["chain"].values):
        s = st.sel(chain=c)
        depth = np.log2(s["n_steps"].values + 1)
        rows.append({
            "chain": int(c), "draws": int(s.sizes["draw"]), "divergences": int(s["diverging"].sum()),
            "mean acceptance": float(s["acceptance_rate"].mean()) if "acceptance_rate" in s else np.nan,
            "at max tree depth": float(np.mean(depth >= max_tree_depth - 1e-9)) if max_tree_depth else np.nan,
            "E-BFMI": float(bfmi[i]),
        })
    return pd.DataFrame(rows)


def epsilon_table(view: PostureView) -> pd.DataFrame:
    """Thesis error ε = sqrt(mean_f |T̃ − T|²) per area in the band (thesis §2.4.4).

    Cohort: the posterior-mean cohort-mean curve against the data's cohort mean, and ε's posterior
    distribution over draws (median, 90 %). Subjects: each subject's posterior-mean curve against its
    own data, averaged over subjects (comparable to the thesis's per-subject fits), and over draws.
    """
    pp, obs = view.predictive, view.observed
    t_obs = complex_var(obs, "transmissibility").transpose("subject", "frequency", "area").values
    idx = band_index(pp["frequency_full"].values, obs["frequency"].values)
    cohort = draws(complex_var(pp, "t_cohort_mean").transpose(*SAMPLE_DIMS, "frequency_full", "area"))[:, idx]
    subj = draws(complex_var(pp, "t_subject").transpose(*SAMPLE_DIMS, "subject", "frequency_full", "area"))
    subj = subj[:, :, idx]  # (n, S, F, A)
    data_mean = t_obs.mean(axis=0)
    eps_mean = thesis_epsilon(cohort.mean(axis=0), data_mean, axis=0)  # (A,)
    eps_draws = thesis_epsilon(cohort, data_mean[None], axis=1)  # (n, A)
    eps_subj_mean = thesis_epsilon(subj.mean(axis=0), t_obs, axis=1).mean(axis=0)  # (A,)
    eps_subj_draws = thesis_epsilon(subj, t_obs[None], axis=2).mean(axis=1)  # (n, A)
    rows = []
    for i, a in enumerate(obs["area"].values):
        rows.append({
            "area": str(a),
            "cohort: eps of posterior mean": eps_mean[i],
            "cohort: eps median": np.median(eps_draws[:, i]),
            "cohort: eps 5%": np.quantile(eps_draws[:, i], Q_LO),
            "cohort: eps 95%": np.quantile(eps_draws[:, i], Q_HI),
            "subjects: mean eps of posterior mean": eps_subj_mean[i],
            "subjects: mean eps median": np.median(eps_subj_draws[:, i]),
            "subjects: mean eps 5%": np.quantile(eps_subj_draws[:, i], Q_LO),
            "subjects: mean eps 95%": np.quantile(eps_subj_draws[:, i], Q_HI),
        })
    am_obs = complex_var(obs, "apparent_mass")
    am_pp = complex_var(pp, "am_cohort_mean")
    if am_obs is not None and am_pp is not None:
        data_am = am_obs.values if "subject" not in am_obs.dims else am_obs.mean("subject").values
        am = draws(am_pp)
        e = thesis_epsilon(am, data_am[None], axis=1)
        rows.append({"area": "apparent mass", "cohort: eps of posterior mean": thesis_epsilon(am.mean(0), data_am),
                     "cohort: eps median": np.median(e), "cohort: eps 5%": np.quantile(e, Q_LO),
                     "cohort: eps 95%": np.quantile(e, Q_HI)})
    return pd.DataFrame(rows)


def coverage(observed: np.ndarray, replicated: np.ndarray, level: float) -> np.ndarray:
    """Indicator that each observed value lies inside the central ``level`` interval of its replicates.

    ``replicated`` has a leading draw axis; the rest matches ``observed``.
    """
    lo, hi = np.quantile(replicated, [(1 - level) / 2, 1 - (1 - level) / 2], axis=0)
    return (observed >= lo) & (observed <= hi)


def coverage_table(view: PostureView, levels: tuple[float, ...] = (0.5, 0.9)) -> pd.DataFrame:
    """Share of observed band points (real and imaginary parts, all subjects and frequencies) inside the
    central posterior predictive interval of the replicated observations, per area and overall."""
    pp, obs = view.predictive, view.observed
    dims = ("subject", "frequency", "area")
    parts = []
    for part in ("re", "im"):
        o = obs[f"transmissibility_{part}"].transpose(*dims).values
        r = draws(pp[f"transmissibility_{part}"].transpose(*SAMPLE_DIMS, *dims)).astype(np.float64)
        parts.append({lv: coverage(o, r, lv) for lv in levels})
    areas = [str(a) for a in obs["area"].values]
    rows = []
    for i, a in enumerate(areas + ["all areas"]):
        sl = slice(None) if a == "all areas" else slice(i, i + 1)
        row = {"area": a, "points": int(sum(p[levels[0]][..., sl].size for p in parts))}
        for lv in levels:
            hits = np.concatenate([p[lv][..., sl].ravel() for p in parts])
            row[f"coverage {int(round(100 * lv))}%"] = float(hits.mean())
        rows.append(row)
    return pd.DataFrame(rows)


def strongest_correlations(view: PostureView, top: int = 6) -> pd.DataFrame:
    """Largest |correlation| between population-level posterior quantities (μ, log τ of varying parameters)."""
    names, cols = population_draws(view)
    r = np.corrcoef(cols, rowvar=False)
    iu = np.triu_indices(len(names), k=1)
    order = np.argsort(-np.abs(r[iu]))[:top]
    return pd.DataFrame([{"a": names[iu[0][k]], "b": names[iu[1][k]], "correlation": float(r[iu][k])}
                         for k in order])


def population_draws(view: PostureView) -> tuple[list[str], np.ndarray]:
    """(names, draws (n, K)) of μ_j and log τ_j (varying parameters only), spread > 0."""
    mu = draws(view.posterior["mu"])
    tau = draws(view.posterior["tau"])
    pars = [str(p) for p in view.posterior["parameter"].values]
    names = [f"mu[{p}]" for p in pars]
    cols = [mu]
    keep = tau.std(axis=0) > 0
    names += [f"log tau[{p}]" for p, k in zip(pars, keep) if k]
    cols.append(np.log(tau[:, keep]))
    x = np.concatenate(cols, axis=1)
    ok = x.std(axis=0) > 0
    return [n for n, k in zip(names, ok) if k], x[:, ok]
