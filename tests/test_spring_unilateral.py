"""The spring criterion honours unilateral supports."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from problems import equilibrium_defect, hinge_dict, vertical_muscle

import invstat
from invstat import InfeasibleError

BALL = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def _default_unilateral(directions=BALL) -> invstat.Model:
    d = invstat.load_model("default").to_dict()
    for s in d["supports"].values():
        s["unilateral"] = True
        s["directions"] = directions
    return invstat.model_from_dict(d)


def _displacement(res, model, point) -> np.ndarray:
    """Small rigid displacement (mm) of a point from the result's translation and rotation."""
    t = np.asarray(res.info["translation_mm"])
    c0 = np.asarray(res.info["translation_point_mm"])
    theta = np.radians(res.info["rotation_deg"])
    return t + np.cross(theta, np.asarray(point) - c0)


def test_pulling_supports_are_released_and_no_reaction_pulls():
    m = _default_unilateral()
    bilateral = invstat.solve("default", "spring")
    # the case: with both condyles held, the z reactions pull (-151 N, -287 N)
    assert bilateral.support_reactions["condyle_right"][2] == pytest.approx(-151.01, abs=0.01)
    assert bilateral.support_reactions["condyle_left"][2] == pytest.approx(-287.05, abs=0.01)
    res = invstat.solve(m, "spring")
    assert res.status == "optimal" and res.residual < 1e-12
    assert equilibrium_defect(res, m) < 1e-12  # independent of invstat's statics
    released = set(res.info["released_supports"])
    assert released == {"condyle_right[1]", "condyle_right[2]", "condyle_left[1]",
                        "condyle_left[2]"}
    assert any("released" in w and "condyle_right[2]" in w for w in res.warnings)
    for name, s in m.supports.items():
        u = _displacement(res, m, s.point)
        for j, d in enumerate(s.directions):
            r = float(np.dot(res.support_reactions[name], d))
            gap = float(np.dot(u, d))
            assert r >= -1e-9  # push only
            assert gap >= -1e-9  # the support point never moves into its support
            if f"{name}[{j}]" in released:
                assert abs(r) < 1e-9 and gap > 1e-6  # lifted off: no reaction
            else:
                assert abs(gap) < 1e-9  # in contact: held
    # every spring force is its stiffness times its elongation from the same displacement
    for name, mu in m.muscles.items():
        u = _displacement(res, m, mu.insertion)
        line = np.subtract(mu.origin, mu.insertion) / mu.line_length
        assert res.muscle_forces[name] == pytest.approx(mu.stiffness * -(u @ line),
                                                        rel=1e-9, abs=1e-9)


def test_supports_that_push_give_the_bilateral_answer():
    """Push directions chosen as the condyles really are loaded (down): nothing released."""
    m = _default_unilateral([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    a = invstat.solve("default", "spring")
    b = invstat.solve(m, "spring")
    assert b.info["released_supports"] == []
    np.testing.assert_allclose(b.x, a.x, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(b.reactions, a.reactions, rtol=1e-9, atol=1e-8)


def test_batch_and_cli_agree_with_solve(tmp_path):
    m = _default_unilateral()
    one = invstat.solve(m, "spring", plan={"dtr": 2.0})
    import pandas as pd

    F = invstat.solve_batch(m, "spring", pd.DataFrame({"dtr": [0.0, 2.0]}))
    np.testing.assert_allclose(F.iloc[1].to_numpy(), one.x, rtol=1e-12)
    path = m.save(tmp_path / "uni.toml")
    proc = subprocess.run([sys.executable, "-m", "invstat", "solve", str(path), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0
    out = json.loads(proc.stdout)
    assert out["support_reactions"]["condyle_right"][1:] == [0.0, 0.0]
    assert "released" in proc.stderr and "condyle_left[2]" in proc.stderr


def test_finite_rotation_refuses_when_a_support_would_pull():
    with pytest.raises(InfeasibleError, match=r"finite=true .* condyle_right\[1\]"):
        invstat.solve(_default_unilateral(), "spring", options={"finite": True})


def test_no_equilibrium_names_the_pulling_support():
    d = hinge_dict([vertical_muscle(30.0, stiffness=10.0), vertical_muscle(20.0, x=10.0,
                                                                           stiffness=5.0)])
    for s in d["supports"].values():
        s["directions"] = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    d["supports"]["stop_x"] = {"segment": "body", "point": [50.0, 0.0, 0.0],
                               "directions": [[1.0, 0.0, 0.0]], "unilateral": True}
    d["loads"]["side"] = {"segment": "body", "point": [0.0, 60.0, 0.0],
                          "direction": [1.0, 0.0, 0.0], "magnitude": 10.0}
    m = invstat.model_from_dict(d)
    with pytest.raises(InfeasibleError, match=r"no spring resists.*stop_x\[0\] \(-10\.0 N\) "
                       r"would pull"):
        invstat.solve(m, "spring")
    # pushing the other way the stop holds, and the answer is the bilateral one
    d["loads"]["side"]["direction"] = [-1.0, 0.0, 0.0]
    d["supports"]["stop_x"]["unilateral"] = False
    bil = invstat.solve(invstat.model_from_dict(d), "spring")
    d["supports"]["stop_x"]["unilateral"] = True
    uni = invstat.solve(invstat.model_from_dict(d), "spring")
    assert uni.info["released_supports"] == []
    np.testing.assert_allclose(uni.x, bil.x, rtol=1e-10)
    assert uni.support_reactions["stop_x"][0] == pytest.approx(10.0)
