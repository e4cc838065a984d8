"""The Table 3 fitting example runs, reduces its residual, and its Jacobian is right."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "fit_table3.py"


@pytest.fixture(scope="module")
def ex():
    return runpy.run_path(str(EXAMPLE))


def test_bundled_table3_matches_reference(ex):
    t = ex["load_table3"]("translation")
    assert t.shape == (11, 12)
    assert t.loc[10, "SMw"] == pytest.approx(26.11)
    assert t.loc[-10, "MPb"] == pytest.approx(-16.31)
    r = ex["load_table3"]("rotation")
    assert r.loc[5, "MPw"] == pytest.approx(3.15)


def test_percent_change_jacobian_matches_differences(ex):
    import invstat

    m = invstat.load_model("default")
    params = list(ex["DEFAULT_PARAMS"])
    vals = {p: m.parameters()[p] for p in params}
    _, dpct = ex["percent_changes"](m, "dtr", [6.0], vals, params)
    h = 1e-4
    for j, p in enumerate(params):
        up = dict(vals, **{p: vals[p] + h})
        dn = dict(vals, **{p: vals[p] - h})
        fd = (ex["percent_changes"](m, "dtr", [6.0], up, params, jac=False)[0]
              - ex["percent_changes"](m, "dtr", [6.0], dn, params, jac=False)[0]) / (2 * h)
        np.testing.assert_allclose(dpct[0, :, j], fd[0], atol=1e-6, err_msg=p)


def test_fit_runs_and_reports_residual(ex, tmp_path, capsys):
    assert ex["main"](["--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "rms residual" in out and "fitted parameters" in out
    res = ex["fit"](verbose=False)
    # measured: 4.44 -> 0.41 percentage points over the 120 translation numbers
    assert res["rms_initial"] == pytest.approx(4.437, abs=0.01)
    assert res["rms_fitted"] < 0.45
    assert np.all(np.diff(res["history"]) <= 1e-12)  # damped steps never increase it
    assert set(res["fitted"]) == set(ex["DEFAULT_PARAMS"])
    fit_csv = pd.read_csv(tmp_path / "translation_fit.csv")
    assert len(fit_csv) == 120
    assert np.sqrt(np.mean(fit_csv.error_pct**2)) == pytest.approx(res["rms_fitted"], rel=1e-4)
    rot = pd.read_csv(tmp_path / "rotation_prediction.csv")
    assert len(rot) == 120 and {"paper_pct", "model_pct", "error_pct"} <= set(rot.columns)
