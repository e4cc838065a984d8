"""Batch solves: equal to one-at-a-time solves, Jacobians against finite differences, JIT and
its fallback, the streaming iterator, input errors."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from problems import lever_model

import invstat
from invstat.batch.batch import iter_batches, jacobian_batch, solve_batch
from invstat.errors import InvstatWarning, OptionError, PlanError
from invstat.problem import jit
from invstat.problem.cases import CaseChunk

RTOL = 1e-10


@pytest.fixture(scope="module")
def model():
    return invstat.load_model("default")


def _one_at_a_time(model, plans: pd.DataFrame, criterion="spring", **kw):
    rows = []
    for _, row in plans.iterrows():
        plan = {k: float(v) for k, v in row.items() if k in invstat.PLAN_KEYS}
        params = {k: float(v) for k, v in row.items() if k not in invstat.PLAN_KEYS}
        rows.append(invstat.solve(model, criterion, plan=plan, params=params or None, **kw))
    return rows


def _plans(rng, n=12, keys=("dtr", "drot", "yaw_right", "roll_left")):
    lim = {"dtr": 10.0}
    return pd.DataFrame({k: rng.uniform(-lim.get(k, 5.0), lim.get(k, 5.0), n) for k in keys})


def test_spring_batch_equals_one_at_a_time(model):
    plans = _plans(np.random.default_rng(1))
    forces, diag = solve_batch(model, "spring", plans, diagnostics=True)
    ref = _one_at_a_time(model, plans)
    assert list(forces.columns) == list(model.muscles)
    assert forces.shape == (len(plans), len(model.muscles))
    for i, r in enumerate(ref):
        np.testing.assert_allclose(forces.iloc[i].to_numpy(), r.x, rtol=RTOL, atol=0)
        assert diag.table["status"].iloc[i] == r.status == "optimal"
        assert diag.table["residual"].iloc[i] == pytest.approx(r.residual, abs=1e-13)
    assert diag.all_optimal


def test_batch_with_model_parameters_and_known_answer():
    """Lever: F = bite * bite_y / arm; vary the bite magnitude and its anterior distance."""
    m = lever_model(arm=30.0)
    X = np.array([[100.0, 60.0], [250.0, 45.0], [10.0, 90.0]])
    forces = solve_batch(m, "spring", X, keys=["loads.bite.magnitude", "loads.bite.point.y"])
    np.testing.assert_allclose(forces["m0"], X[:, 0] * X[:, 1] / 30.0, rtol=1e-12)
    # a fixed override applies to every case, the plan columns still vary
    f2 = solve_batch(m, "spring", X[:, :1], keys=["loads.bite.magnitude"],
                     params={"loads.bite.point.y": 30.0})
    np.testing.assert_allclose(f2["m0"], X[:, 0], rtol=1e-12)


def test_base_plan_and_index_and_list_of_mappings(model):
    plans = pd.DataFrame({"dtr": [1.0, -3.0]}, index=["a", "b"])
    f = solve_batch(model, "spring", plans, plan={"drot": 2.0})
    assert list(f.index) == ["a", "b"]
    r = invstat.solve(model, "spring", plan={"dtr": -3.0, "drot": 2.0})
    np.testing.assert_allclose(f.loc["b"].to_numpy(), r.x, rtol=RTOL)
    g = solve_batch(model, "spring", [{"dtr": 1.0}, {"drot": -2.0}])
    r2 = invstat.solve(model, "spring", plan={"drot": -2.0})
    np.testing.assert_allclose(g.iloc[1].to_numpy(), r2.x, rtol=RTOL)


def test_chunks_do_not_change_results(model):
    plans = _plans(np.random.default_rng(2), n=50)
    a = solve_batch(model, "spring", plans)
    b = solve_batch(model, "spring", plans, chunk_size=7, threads=1)
    np.testing.assert_array_equal(a.to_numpy(), b.to_numpy())
    seen = []
    list(iter_batches(model, "spring", plans, chunk_size=20, progress=seen.append))
    assert seen == [20, 40, 50]


def test_jit_equals_virtual_machine(model):
    if jit.find_compiler() is None:
        pytest.skip("no C compiler: the fallback test covers this machine")
    plans = _plans(np.random.default_rng(3), n=40)
    vm, dvm = solve_batch(model, "spring", plans, jit=False, diagnostics=True)
    jt, djt = solve_batch(model, "spring", plans, jit=True, diagnostics=True)
    assert dvm.method == "casadi_vm" and djt.method == "jit"
    np.testing.assert_allclose(jt.to_numpy(), vm.to_numpy(), rtol=RTOL, atol=0)
    ref = _one_at_a_time(model, plans.iloc[:5])
    for i, r in enumerate(ref):
        np.testing.assert_allclose(jt.iloc[i].to_numpy(), r.x, rtol=RTOL, atol=0)


def test_jit_fallback_without_compiler(model, monkeypatch):
    monkeypatch.setattr(jit, "find_compiler", lambda: None)
    plans = pd.DataFrame({"dtr": [0.0, 4.0], "pitch_left": [1.0, -2.0]})
    with pytest.warns(InvstatWarning, match="no C compiler"):
        f, d = solve_batch(model, "spring", plans, jit=True, diagnostics=True)
    assert d.method == "casadi_vm"
    ref = _one_at_a_time(model, plans)
    for i, r in enumerate(ref):
        np.testing.assert_allclose(f.iloc[i].to_numpy(), r.x, rtol=RTOL, atol=0)
    # a compiler that fails also falls back, with the compiler's complaint in the warning
    monkeypatch.setattr(jit, "find_compiler", lambda: "false")
    with pytest.warns(InvstatWarning, match="JIT compilation"):  # new base: not cached
        f2, d2 = solve_batch(model, "spring", plans, plan={"drot": 1.5}, jit=True,
                             diagnostics=True)
    assert d2.method == "casadi_vm"
    r2 = invstat.solve(model, "spring", plan={"dtr": 4.0, "pitch_left": -2.0, "drot": 1.5})
    np.testing.assert_allclose(f2.iloc[1].to_numpy(), r2.x, rtol=RTOL, atol=0)


def test_jacobian_batch_against_finite_differences(model):
    plans = _plans(np.random.default_rng(4), n=3)
    forces, jac = jacobian_batch(model, "spring", plans)
    assert jac.columns.names == ["muscle", "wrt"]
    wrt = list(invstat.PLAN_KEYS)
    J = jac.to_numpy().reshape(len(plans), len(model.muscles), len(wrt))
    h = 1e-4
    for i in range(len(plans)):
        base = {k: float(v) for k, v in plans.iloc[i].items()}
        for j, key in enumerate(wrt):
            up, dn = dict(base), dict(base)
            up[key] = up.get(key, 0.0) + h
            dn[key] = dn.get(key, 0.0) - h
            fd = (invstat.solve(model, "spring", plan=up).x
                  - invstat.solve(model, "spring", plan=dn).x) / (2 * h)
            np.testing.assert_allclose(J[i, :, j], fd, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(forces.to_numpy(), solve_batch(model, "spring", plans).to_numpy(),
                               rtol=RTOL)


def test_jacobian_wrt_model_parameter_is_exact():
    """F is linear in the bite magnitude: dF/dmagnitude = F / magnitude."""
    m = lever_model()
    mag = np.array([[200.0], [50.0]])
    forces, jac = jacobian_batch(m, "spring", mag, keys=["loads.bite.magnitude"],
                                 wrt=["loads.bite.magnitude", "loads.bite.point.y"])
    np.testing.assert_allclose(jac[("m0", "loads.bite.magnitude")], 60.0 / 30.0, rtol=1e-12)
    np.testing.assert_allclose(jac[("m0", "loads.bite.point.y")], mag[:, 0] / 30.0,
                               rtol=1e-12)
    np.testing.assert_allclose(forces["m0"], mag[:, 0] * 2.0, rtol=1e-12)


class _LoopSpring(invstat.Criterion):
    """The spring closed form without forces_expression: exercises the case-by-case path."""

    name = "_test_loop_spring"
    description = "spring solved case by case"

    def solve(self, eq, p):
        from invstat.criteria.spring import Spring

        return Spring().solve(eq, p)


def test_case_by_case_path_for_criteria_without_closed_form(model):
    invstat.register_criterion(_LoopSpring, replace=True)
    plans = _plans(np.random.default_rng(5), n=4)
    f, d = solve_batch(model, "_test_loop_spring", plans, diagnostics=True)
    assert d.method == "loop"
    g = solve_batch(model, "spring", plans)
    np.testing.assert_allclose(f.to_numpy(), g.to_numpy(), rtol=RTOL, atol=0)
    assert (d.table["status"] == "optimal").all()
    with pytest.raises(OptionError, match="offers no exact derivative"):
        jacobian_batch(model, "_test_loop_spring", plans)


@pytest.mark.parametrize(("plans", "kw", "match"), [
    (pd.DataFrame({"dtx": [1.0]}), {}, "unknown parameter 'dtx'"),
    (np.zeros((3, 2)), {}, "need keys="),
    (np.zeros((3, 2)), {"keys": ["dtr"]}, r"shape \(N, 1\)"),
    (pd.DataFrame({"dtr": [1.0, np.nan]}), {}, "case 1: 'dtr' is nan"),
    ({"dtr": 1.0}, {}, "for one plan use invstat.solve"),
    (pd.DataFrame({"dtr": ["a"]}), {}, "must be numeric"),
])
def test_input_errors(model, plans, kw, match):
    with pytest.raises(PlanError, match=match):
        solve_batch(model, "spring", plans, **kw)


def test_plan_key_needs_segment():
    with pytest.raises(PlanError, match="segment 'distal'"):
        solve_batch(lever_model(), "spring", pd.DataFrame({"dtr": [1.0]}))


def test_scheduler_errors(model):
    with pytest.raises(OptionError, match="local:N"):
        solve_batch(model, "spring", pd.DataFrame({"dtr": [1.0]}), scheduler="local:0")


OPTIMISATION = ["min_force", "min_force_squared", "min_stress_cubed", "polynomial",
                "min_max_activation", "min_energy", "min_joint_reaction"]


@pytest.mark.parametrize("name", OPTIMISATION)
def test_optimisation_batch_equals_one_at_a_time(model, name):
    if name not in invstat.available_criteria():
        pytest.skip(f"{name} not registered on this branch")
    plans = _plans(np.random.default_rng(11), n=5, keys=("dtr", "drot", "pitch_left"))
    forces, diag = solve_batch(model, name, plans, diagnostics=True)
    assert diag.method.startswith("batch_") or diag.method.endswith("dual_newton")
    for i, r in enumerate(_one_at_a_time(model, plans, name)):
        np.testing.assert_allclose(forces.iloc[i].to_numpy(), r.x, rtol=RTOL,
                                   atol=RTOL * np.max(np.abs(r.x)))
        assert diag.table["status"].iloc[i] == r.status


def test_optimisation_batch_reports_infeasible_cases(model):
    if "min_force_squared" not in invstat.available_criteria():
        pytest.skip("optimisation criteria not on this branch")
    key = "loads.bite_right_first_molar.magnitude"
    X = np.array([[439.29], [1e6], [300.0]])
    forces, diag = solve_batch(model, "min_force_squared", X, keys=[key],
                               options={"upper_bounds": True}, diagnostics=True)
    assert diag.table["status"].tolist() == ["optimal", "infeasible", "optimal"]
    assert np.isnan(forces.iloc[1]).all() and np.isfinite(forces.iloc[[0, 2]]).all().all()
    assert "upper bounds" in diag.table["message"].iloc[1]
    r = invstat.solve(model, "min_force_squared", params={key: 300.0},
                      options={"upper_bounds": True})
    np.testing.assert_allclose(forces.iloc[2].to_numpy(), r.x, rtol=RTOL,
                               atol=RTOL * np.max(r.x))


def test_map_blocks_with_padded_tail(model, monkeypatch):
    plans = _plans(np.random.default_rng(12), n=23)
    whole = jacobian_batch(model, "spring", plans, wrt=["dtr", "yaw_left"], diagnostics=True)
    monkeypatch.setattr(jit, "MAP_BLOCK", 5)  # 4 full blocks and a padded tail of 3
    blocks = jacobian_batch(model, "spring", plans, wrt=["dtr", "yaw_left"], diagnostics=True)
    for a, b in zip(whole[:2], blocks[:2], strict=True):
        np.testing.assert_array_equal(a.to_numpy(), b.to_numpy())
    np.testing.assert_array_equal(whole[2].table["residual"], blocks[2].table["residual"])


@pytest.mark.parametrize("name", ["min_force_squared", "min_stress_cubed"])
def test_optimisation_jacobian_batch_against_central_differences(model, name):
    """jacobian_batch of a Clarabel and an Ipopt criterion against central differences of
    batch re-solves (step 1e-2 mm / deg / N; truncation ~1e-5 N per unit, the re-solves
    accurate to ~1e-10 relative: the tolerance of tests/test_sensitivity_criteria.py)."""
    plans = _plans(np.random.default_rng(13), n=3, keys=("dtr", "drot"))
    bite = "loads.bite_right_first_molar.magnitude"
    wrt = ["dtr", "pitch_left", bite]
    forces, jac = jacobian_batch(model, name, plans, wrt=wrt)
    J = jac.to_numpy().reshape(len(plans), len(model.muscles), len(wrt))
    h = 1e-2
    base = pd.DataFrame({"dtr": plans["dtr"], "drot": plans["drot"], "pitch_left": 0.0,
                         bite: model.parameters()[bite]})
    shifted = [base.assign(**{w: base[w] + sign * h}) for w in wrt for sign in (1.0, -1.0)]
    F = solve_batch(model, name, pd.concat(shifted, ignore_index=True)).to_numpy()
    F = F.reshape(len(wrt), 2, len(plans), len(model.muscles))
    fd = ((F[:, 0] - F[:, 1]) / (2 * h)).transpose(1, 2, 0)  # (case, muscle, wrt)
    assert np.isfinite(J).all()
    np.testing.assert_array_less(np.abs(J - fd), 2e-5 * (1.0 + np.abs(fd)))
    np.testing.assert_allclose(forces.to_numpy(), solve_batch(model, name, plans).to_numpy(),
                               rtol=RTOL, atol=RTOL * forces.to_numpy().max())


TIE_BREAK = ["min_force", "min_max_activation", "min_joint_reaction"]


@pytest.mark.parametrize("name", TIE_BREAK)
def test_batch_nonunique_flag_equals_solve(model, name):
    """The per-case ``nonunique`` column equals invstat.solve's flag. min_force: non-unique
    at the nominal plan (force ranges ~750 N), unique at the other plans, and at cases 7 and 8
    unique but nearly tied (the superficial masseters are nearly parallel: the idle one's
    tension multiplier is only a few times tolerances.DEGENERATE_RTOL, so strict
    complementarity proves the optimum unique without a tie-break stage; a face relaxed by
    tolerances.FACE_RTOL would have made these thin ranges look non-unique), so both values
    and near-threshold cases occur."""
    if name not in invstat.available_criteria():
        pytest.skip(f"{name} not registered on this branch")
    rng = np.random.default_rng(7)
    plans = pd.DataFrame({"dtr": rng.uniform(-10, 10, 9), "drot": rng.uniform(-5, 5, 9),
                          "yaw_left": rng.uniform(-5, 5, 9)})
    plans.loc[0] = 0.0
    forces, diag = solve_batch(model, name, plans, diagnostics=True)
    rows = _one_at_a_time(model, plans, name)
    assert diag.table["nonunique"].tolist() == [r.nonunique for r in rows]
    if name == "min_force":
        assert np.flatnonzero(diag.table["nonunique"]).tolist() == [0]
        ratio = (max(b - a for a, b in rows[0].tie_break.force_ranges.values())
                 / (invstat.tolerances.NONUNIQUE_RTOL * max(np.max(rows[0].x), 1.0)))
        assert ratio > 1e6
        for i in (7, 8):
            # the two superficial masseters (0, 6): the idle one's multiplier share (|J| = 1,
            # gradient scale 1) is a few times the degeneracy threshold
            idle = float(rows[i].multipliers["tension"][[0, 6]].max())
            assert 1.0 < idle / invstat.tolerances.DEGENERATE_RTOL < 100.0, (i, idle)
            assert rows[i].tie_break is None and not rows[i].nonunique
    for i, r in enumerate(rows):
        np.testing.assert_allclose(forces.iloc[i].to_numpy(), r.x, rtol=RTOL,
                                   atol=RTOL * np.max(np.abs(r.x)))
        assert ("not unique" in diag.table["message"].iloc[i]) == r.nonunique


def test_nonunique_column_of_closed_form_and_loop_paths(model):
    invstat.register_criterion(_LoopSpring, replace=True)
    plans = pd.DataFrame({"dtr": [0.0, 2.0], "pitch_right": [170.0, 0.0]})
    for name in ("spring", "_test_loop_spring"):
        forces, diag = solve_batch(model, name, plans, diagnostics=True)
        assert diag.table["nonunique"].tolist() == [False, False]
        # the loop path rejects the plan past the origin like the compiled path
        assert diag.table["status"].tolist() == ["plan_error", "optimal"]
        assert "past its origin" in diag.table["message"].iloc[0]
        assert np.isnan(forces.iloc[0]).all()


def test_jacobian_batch_structural_zeros_are_zero():
    """A force that does not depend on a parameter (spring forces on a PCSA) has derivative
    exactly 0 in the batch, as in sensitivity() (the compiled output buffer is dense)."""
    name = "muscles.superficial_masseter_right.pcsa"
    plans = pd.DataFrame({"dtr": [0.0, 10.0, -4.0]})
    for wrt in ([name], [name, "dtr"]):
        _, J = invstat.jacobian_batch("default", "spring", plans, wrt=wrt)
        arr = J.to_numpy().reshape(3, 12, len(wrt))
        assert np.all(arr[:, :, 0] == 0.0)
        s = invstat.sensitivity("default", "spring", plan={"dtr": 10.0}, params=wrt)
        np.testing.assert_allclose(arr[1], s.jacobian, rtol=1e-12, atol=1e-12)


def test_a_chunk_builds_its_parameters_once_read_only():
    """``CaseChunk.P``: every case's parameter vector, column-major, built once (the solve and
    its derivatives share it, and the solver's caches recognise it by identity) and
    read-only, so that no one can change the cases behind those caches."""
    chunk = CaseChunk((1, 3), ("a", "b"), np.arange(5.0), np.array([[10.0, 30.0], [11.0, 31.0]]))
    P = chunk.P
    assert P is chunk.P and P.flags.f_contiguous
    np.testing.assert_array_equal(P, [[0, 0], [10, 11], [2, 2], [30, 31], [4, 4]])
    with pytest.raises(ValueError, match="read-only"):
        P[0, 0] = 1.0
