"""The jaw-opening study: its tables agree with the verbs, its CLI writes them, bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import invstat
from invstat.cli.app import main
from invstat.studies.gape import optimal_lengths_at, run_gape


@pytest.fixture(scope="module")
def study():
    return run_gape("dynjaw24", "min_max_activation", gapes=[0.0, 12.0, 30.0],
                    supports="eminence")


def test_tables_agree_with_the_verbs(study):
    m = study.model
    for g in study.capacity.index:
        cap = invstat.capacity(m, "incisal", pose={"gape": g})
        assert study.capacity.loc[g, "capacity_N"] == pytest.approx(cap.magnitude, rel=1e-12)
        fl = invstat.capacity(m, "incisal", pose={"gape": g}, force_length=True)
        assert study.capacity.loc[g, "capacity_force_length_N"] == pytest.approx(
            fl.magnitude, rel=1e-12)
        shares = study.capacity.loc[g, ["temporalis_share", "masseter_share",
                                        "medial_pterygoid_share"]]
        assert float(shares.sum()) == pytest.approx(1.0, rel=1e-12)
    # the fixed bite, under the criterion: as invstat.solve on the same loads
    from invstat.statics.bite import make_bite, with_bite

    fixed = with_bite(m, make_bite(m, "incisal"), 100.0)
    for g in study.forces.index:
        r = invstat.solve(fixed, "min_max_activation", pose={"gape": g})
        np.testing.assert_allclose(study.forces.loc[g].to_numpy(), r.x, rtol=1e-9, atol=1e-9)
        n = np.asarray(m.supports["condyle_right"].joint_normal(m.frame))
        assert study.condylar_loads.loc[g, "condyle_right.compressive"] == pytest.approx(
            float(-np.asarray(r.reactions[0]) @ n), rel=1e-9)
    # the capacity falls with the gape on this model (docs/jaw-positions.md explains why)
    assert study.capacity["capacity_N"].is_monotonic_decreasing


def test_pose_jacobian_against_central_differences(study):
    from invstat.statics.bite import make_bite, with_bite

    fixed = with_bite(study.model, make_bite(study.model, "incisal"), 100.0)
    g, h = 12.0, 1e-3
    J = study.jacobian.xs(g, level="gape")
    up = invstat.solve(fixed, "min_max_activation", pose={"gape": g + h}).x
    down = invstat.solve(fixed, "min_max_activation", pose={"gape": g - h}).x
    fd = (up - down) / (2 * h)
    got = J.loc[list(study.model.muscles), "d/dgape"].to_numpy()
    assert np.max(np.abs(got - fd) / np.maximum(np.abs(fd), 1.0)) < 2e-5
    # and of the compressive condylar loads
    up = invstat.solve(fixed, "min_max_activation", pose={"gape": g + h}).condylar_loads
    down = invstat.solve(fixed, "min_max_activation", pose={"gape": g - h}).condylar_loads
    for name in study.model.supports:
        fd = (up[name].compressive - down[name].compressive) / (2 * h)
        got = J.loc[f"{name}.compressive", "d/dgape"]
        assert abs(got - fd) / max(abs(fd), 1.0) < 2e-5


def test_optimal_lengths_at_a_gape():
    m = optimal_lengths_at(invstat.load_model("dynjaw24"), 20.0)
    eq = invstat.equilibrium(m)
    s = eq.numeric(eq.parameter_vector(pose={"gape": 20.0}))
    np.testing.assert_allclose(s.fmax_active, s.fmax, rtol=1e-12)  # all at their optimum
    s0 = eq.numeric(eq.p0)
    assert np.all(s0.fmax_active <= s0.fmax) and np.any(s0.fmax_active < 0.99 * s0.fmax)


def test_cli_writes_tables_and_figures(tmp_path, capsys):
    out = tmp_path / "gape"
    code = main(["study", "gape", "dynjaw24", "--criterion", "spring", "--gape", "0:20:10",
                 "--out", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "bite-force capacity against gape" in text and "Paphangkorakit" in text
    for name in ("capacity.csv", "capacity_forces.csv", "forces.csv", "condylar_loads.csv",
                 "jacobian.csv", "capacity.png", "forces.png", "condylar_loads.png"):
        assert (out / name).stat().st_size > 0, name
    cap = pd.read_csv(out / "capacity.csv", index_col="gape")
    assert list(cap.index) == [0.0, 10.0, 20.0]
    assert cap.loc[0.0, "capacity_N"] == pytest.approx(
        invstat.capacity("dynjaw24", "incisal").magnitude, rel=1e-9)
    jac = pd.read_csv(out / "jacobian.csv")
    assert {"d/dopen", "d/dglide", "d/dgape"} <= set(jac.columns)


@pytest.mark.parametrize(("argv", "pattern"), [
    (["dynjaw24", "--gape", "0:60:20"], "pose key 'gape' = 60 mm is past the maximum"),
    (["dynjaw24", "--gape=-5,0"], "pose key 'gape' must be >= 0, got"),
    (["dynjaw24", "--gape", "0,nan"], "every value must be finite"),
    (["dynjaw", "--gape", "0:10:5"], "pose key 'gape' needs eminence data"),
    (["dynjaw24", "--supports", "eminence", "--bite", "nose"], "'nose' is not a landmark"),
])
def test_cli_bad_input_exits_2(argv, pattern, capsys):
    assert main(["study", "gape", *argv]) == 2
    assert pattern in capsys.readouterr().err
