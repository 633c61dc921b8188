"""CSV import: a lab's own tables into the schema, and clear messages for bad tables."""

import numpy as np
import pandas as pd
import pytest
from data_factories import make_dataset, write_tables

from bayesfoot.data import apparent_mass, import_csv, transmissibility
from bayesfoot.errors import BayesfootError


@pytest.mark.parametrize("form", ["polar_deg", "polar_rad", "cartesian"])
def test_import_round_trip(form, tmp_path):
    ds = make_dataset(n_subjects=2, postures=("neutral", "forward"), markers=("H1", "T1P1", "M4"))
    p = write_tables(ds, tmp_path, form)
    out = import_csv(p["t"], p["s"], p["a"], title="lab X")
    np.testing.assert_allclose(transmissibility(out), transmissibility(ds), rtol=1e-12,
                               atol=1e-14)
    np.testing.assert_allclose(out["coherence"], ds["coherence"], rtol=1e-12)
    np.testing.assert_allclose(apparent_mass(out), apparent_mass(ds), rtol=1e-12)
    assert list(out["location"].values) == ["H1", "T1P1", "M4"]
    assert list(out["area"].values) == ["heel", "toes", "ankle"]
    assert out["height_cm"].values[0] == 175 and np.isnan(out["height_cm"].values[1])
    assert out.attrs["synthetic"] == 0 and out.attrs["title"] == "lab X"


def test_cohort_mean_apparent_mass_and_none(tmp_path):
    ds = make_dataset(n_subjects=2, markers=("H1",), am=False)
    p = write_tables(ds, tmp_path, am=False)
    assert "apparent_mass_re" not in import_csv(p["t"], p["s"])
    pd.DataFrame({"posture": ["neutral"] * 3, "frequency_hz": [1.0, 2.0, 3.0],
                  "magnitude": [1.0, 1.2, 1.1], "phase_deg": [0.0, -10.0, -20.0]}
                 ).to_csv(tmp_path / "am.csv", index=False)
    out = import_csv(p["t"], p["s"], tmp_path / "am.csv")
    assert out["apparent_mass_re"].dims == ("posture", "frequency_am")


def _edit(path, fn):
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    fn(df).to_csv(path, index=False)


def _set(col, row, value):
    def fn(df):
        df.loc[row, col] = value
        return df
    return fn


BAD_T = {
    "unknown marker": (_set("marker", 0, "T9P9"), "column 'marker': row 2: unknown marker 'T9P9'"),
    "duplicate row": (lambda df: pd.concat([df, df.iloc[[3]]]), "duplicate transmissibility row"),
    "missing row": (lambda df: df.drop(index=5), "incomplete: no row for"),
    "missing column": (lambda df: df.drop(columns="coherence"), "column 'coherence': missing"),
    "text value": (_set("magnitude", 2, "abc"), "column 'magnitude': row 4 holds 'abc'"),
    "nan": (_set("phase_deg", 2, "nan"), "column 'phase_deg': row 4"),
    "coherence > 1": (_set("coherence", 1, "1.5"), "variable 'coherence': 1 value(s) outside"),
    "unknown posture": (_set("posture", 0, "sitting"), "unknown posture 'sitting'"),
    "negative magnitude": (_set("magnitude", 0, "-1"), "column 'magnitude': row 2 is negative"),
    "zero frequency": (lambda df: df.assign(frequency_hz=df["frequency_hz"].replace("10.0", "0")),
                       "variable 'frequency': frequencies must be positive"),
}

@pytest.mark.parametrize("kind", list(BAD_T))
def test_bad_transmissibility_table(kind, tmp_path):
    ds = make_dataset(n_subjects=2, markers=("H1", "M4"), am=False)
    p = write_tables(ds, tmp_path, am=False)
    edit, fault = BAD_T[kind]
    _edit(p["t"], edit)
    with pytest.raises(BayesfootError) as err:
        import_csv(p["t"], p["s"])
    assert str(err.value).startswith(str(p["t"])) and fault in str(err.value), str(err.value)


BAD_S = {
    "body mass 0": (_set("body_mass_kg", 0, "0"), "subjects.csv: column 'body_mass_kg': row 2 "
                    "(subject P00): 0 kg is outside the physical range"),
    "duplicate subject": (_set("subject", 1, "P00"), "duplicate subject 'P00'"),
    "missing body mass": (_set("body_mass_kg", 1, ""), "column 'body_mass_kg': row 3"),
    "subject not listed": (_set("subject", 1, "Q9"), "subject 'P01' is not in the subjects"),
}


@pytest.mark.parametrize("kind", list(BAD_S))
def test_bad_subjects_table(kind, tmp_path):
    ds = make_dataset(n_subjects=2, markers=("H1", "M4"), am=False)
    p = write_tables(ds, tmp_path, am=False)
    edit, fault = BAD_S[kind]
    _edit(p["s"], edit)
    with pytest.raises(BayesfootError) as err:
        import_csv(p["t"], p["s"])
    assert fault in str(err.value), str(err.value)
    assert "csv" in str(err.value)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(BayesfootError, match="file not found"):
        import_csv(tmp_path / "t.csv", tmp_path / "s.csv")
    (tmp_path / "t.csv").write_text("subject,posture,marker,frequency_hz,coherence\n")
    with pytest.raises(BayesfootError, match="has no data rows"):
        import_csv(tmp_path / "t.csv", tmp_path / "s.csv")
