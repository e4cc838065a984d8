"""One answer, one path: the batch equals the single solve and its Jacobians equal the
sensitivities, for every registered criterion, over generated models (hypothesis), degenerate
ones included; and the mechanism lever gets the same status by every route.

Generated models: a hinge (two condyles at (+-50, 0, 0): the x axis) with 3 or 5 muscles, or 4
muscles on condyles whose vertical reactions may only push (unilateral supports that unload),
each case a full set of model-parameter values (every muscle's insertion and origin, PCSA and
stiffness, the bite's point, direction and magnitude), with optional friction cones or upper
bounds. Each example draws 4 cases, one solve_batch call; degenerate modes: a muscle whose line
meets the hinge axis (zero moment arm), one of 0.05-0.2 mm moment arm, every muscle through the
axis (a mechanism), a bite that lifts the jaw (infeasible for tension-only criteria). 50
examples x 4 cases = 200 generated models per run (``HYPOTHESIS_PROFILE=long``: more).
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from problems import hinge_dict, lever_model, vertical_muscle

import invstat
from invstat import InfeasibleError, InvstatWarning, MechanismError, OptionError, PlanError
from invstat.batch.batch import iter_batches, jacobian_batch, solve_batch
from invstat.cli.app import main

CRITERIA = invstat.available_criteria()
CASES_PER_EXAMPLE = 4
EXAMPLES = max(50, settings.default.max_examples)
FORCE_RTOL = 1e-10
JACOBIAN_RTOL = 1e-8
WRT = ("loads.bite.magnitude", "muscles.m0.insertion.y", "muscles.m1.pcsa")


def _structure(n: int, unilateral: bool) -> invstat.Model:
    muscles = [vertical_muscle(10.0 + 8.0 * i, x=-20.0 + 10.0 * i, pcsa=2.0, stiffness=10.0,
                               max_stress=40.0) for i in range(n)]
    data = copy.deepcopy(hinge_dict(muscles))
    if unilateral:
        sup = {}
        for name, x in (("a", 50.0), ("b", -50.0)):
            sup[f"{name}_vertical"] = {"segment": "body", "point": [x, 0.0, 0.0],
                                       "directions": [[0.0, 0.0, -1.0]], "unilateral": True}
            sup[f"{name}_horizontal"] = {"segment": "body", "point": [x, 0.0, 0.0],
                                         "directions": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]}
        data["supports"] = sup
    return invstat.model_from_dict(data)


#: The structures, built once (their compiled problems are shared by every example).
STRUCTURES = {"hinge3": _structure(3, False), "hinge5": _structure(5, False),
              "unilateral4": _structure(4, True)}
OPTIONS = ({}, {"friction": 0.3}, {"upper_bounds": True})
MODES = ("regular", "regular", "regular", "zero_arm", "small_arm", "mechanism", "lift")


def finite(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def cases(draw, n: int) -> dict[str, float]:
    """The parameter values of one generated model (see the module docstring)."""
    mode = draw(st.sampled_from(MODES))
    out: dict[str, float] = {}
    for i in range(n):
        ins = [draw(finite(-40.0, 40.0)), draw(finite(5.0, 50.0)), draw(finite(-15.0, 10.0))]
        pull = [draw(finite(-15.0, 15.0)), draw(finite(-20.0, 10.0)), draw(finite(40.0, 80.0))]
        if mode == "mechanism" or (i == 0 and mode in ("zero_arm", "small_arm")):
            # the line lies in the plane y = const through the axis: moment arm y
            ins[1] = draw(finite(0.05, 0.2)) if mode == "small_arm" else 0.0
            ins[2], pull[1] = 0.0, 0.0
        for axis, a, b in zip("xyz", ins, pull, strict=True):
            out[f"muscles.m{i}.insertion.{axis}"] = a
            out[f"muscles.m{i}.origin.{axis}"] = a + b
        out[f"muscles.m{i}.pcsa"] = draw(finite(0.5, 6.0))
        out[f"muscles.m{i}.stiffness"] = draw(finite(2.0, 25.0))
    out["loads.bite.point.x"] = draw(finite(-40.0, 40.0))
    out["loads.bite.point.y"] = draw(finite(40.0, 70.0))
    out["loads.bite.point.z"] = draw(finite(-10.0, 10.0))
    out["loads.bite.direction.x"] = draw(finite(-0.2, 0.2))
    out["loads.bite.direction.y"] = draw(finite(-0.3, 0.3))
    out["loads.bite.direction.z"] = 1.0 if mode == "lift" else -1.0
    out["loads.bite.magnitude"] = draw(finite(10.0, 1000.0))
    return out


@st.composite
def examples(draw):
    name = draw(st.sampled_from(sorted(STRUCTURES)))
    n = len(STRUCTURES[name].muscles)
    options = draw(st.sampled_from(OPTIONS))
    rows = [draw(cases(n)) for _ in range(CASES_PER_EXAMPLE)]
    return name, options, rows


def _options_for(criterion: str, options: dict) -> dict:
    table = {o.name for o in invstat.get_criterion(criterion).option_table()}
    return {k: v for k, v in options.items() if k in table}


def _one_at_a_time(model, criterion, options, values):
    """(status, forces) of invstat.solve; the batch status of the error it raises."""
    try:
        res = invstat.solve(model, criterion, params=values, options=options)
    except PlanError:
        return "plan_error", np.full(len(model.muscles), np.nan), None
    except MechanismError:
        return "mechanism", np.full(len(model.muscles), np.nan), None
    except InfeasibleError:  # e.g. the spring's contact problem: the load lifts the jaw off
        return "infeasible", np.full(len(model.muscles), np.nan), None
    return res.status, res.x, res


@settings(max_examples=EXAMPLES)
@given(examples())
def test_batch_equals_solve_and_jacobians_equal_sensitivities(example):
    name, options, rows = example
    model = STRUCTURES[name]
    plans = pd.DataFrame(rows)
    for criterion in CRITERIA:
        opts = _options_for(criterion, options)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InvstatWarning)
            forces, diag = solve_batch(model, criterion, plans, options=opts,
                                       diagnostics=True)
            try:
                _, jac = jacobian_batch(model, criterion, plans, wrt=list(WRT), options=opts)
                J = jac.to_numpy().reshape(len(plans), len(model.muscles), len(WRT))
            except OptionError:  # no exact derivative here: then sensitivity() has none
                J = None
        for i, values in enumerate(rows):
            where = f"{criterion} {opts} on {name}, case {i}: {values}"
            status, x, res = _one_at_a_time(model, criterion, opts, values)
            assert diag.table["status"].iloc[i] == status, (where, diag.table.iloc[i].tolist())
            F = forces.iloc[i].to_numpy()
            scale = float(np.nanmax(np.abs(x), initial=0.0))
            np.testing.assert_allclose(F, x, rtol=FORCE_RTOL, atol=FORCE_RTOL * scale,
                                       err_msg=where)
            assert diag.table["nonunique"].iloc[i] == (res.nonunique if res else False), where
            if J is None:
                if res is not None:
                    with pytest.raises(OptionError, match="offers no exact derivative"):
                        invstat.sensitivity(model, criterion, params=list(WRT),
                                            values=values, options=opts)
                continue
            if res is None or not res.has_solution:
                assert np.isnan(J[i]).all(), where
                continue
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", InvstatWarning)
                    s = invstat.sensitivity(model, criterion, params=list(WRT), values=values,
                                            options=opts)
            except invstat.InvstatError:
                assert np.isnan(J[i]).all(), where
                continue
            jscale = max(1.0, float(np.nanmax(np.abs(s.jacobian), initial=0.0)))
            np.testing.assert_allclose(J[i], s.jacobian, rtol=JACOBIAN_RTOL,
                                       atol=JACOBIAN_RTOL * jscale, err_msg=where)


# -- the mechanism lever ------------------------------------------------------------------------
class _LoopSpring(invstat.Criterion):
    """The spring solved case by case (no closed form): the loop batch path."""

    name = "_one_path_loop_spring"
    description = "spring solved case by case"

    def solve(self, eq, p):
        return invstat.make_criterion("spring").solve(eq, p)


def _lever():
    """The lever whose only muscle's line passes through the hinge axis."""
    return lever_model(arm=0.0)


@pytest.mark.parametrize(("criterion", "kw"), [
    ("spring", {"jit": False}), ("spring", {"jit": True}), (_LoopSpring.name, {}),
    ("min_force_squared", {}), ("min_stress_cubed", {}), ("min_force", {}),
    ("min_force_squared", {"options": {"backend": "ipopt"}}),
])
def test_mechanism_lever_same_status_everywhere(criterion, kw):
    invstat.register_criterion(_LoopSpring, replace=True)
    m = _lever()
    with pytest.raises(MechanismError, match="the model is a mechanism") as exc:
        invstat.solve(m, criterion, options=kw.get("options"))
    expected = f"MechanismError: {' '.join(str(exc.value).split())}"
    X = np.array([[100.0], [250.0]])
    key = ["loads.bite.magnitude"]
    forces, diag = solve_batch(m, criterion, X, keys=key, diagnostics=True, **kw)
    assert diag.table["status"].tolist() == ["mechanism", "mechanism"]
    assert diag.table["message"].tolist() == [expected, expected]
    assert np.isnan(forces.to_numpy()).all()  # never a huge finite number
    with pytest.warns(InvstatWarning, match=r"2 case\(s\) rejected .*MechanismError"):
        assert np.isnan(solve_batch(m, criterion, X, keys=key, **kw).to_numpy()).all()
    if criterion != _LoopSpring.name:
        f, j, d = jacobian_batch(m, criterion, X, keys=key, wrt=key, diagnostics=True, **kw)
        assert d.table["status"].tolist() == ["mechanism", "mechanism"]
        assert np.isnan(f.to_numpy()).all() and np.isnan(j.to_numpy()).all()
    (_, out), = list(iter_batches(m, criterion, X, keys=key, **kw))
    assert out["status"].tolist() == ["mechanism", "mechanism"]
    assert out["rejected"] == {0: expected, 1: expected}


def test_mechanism_lever_sweep_exits_3(tmp_path, capsys):
    path = tmp_path / "lever.toml"
    _lever().save(path)
    code = main(["sweep", str(path), "--grid", "loads.bite.magnitude=100,200", "--out", "-",
                 "--no-progress"])
    captured = capsys.readouterr()
    assert code == MechanismError.exit_code == 3
    assert ",mechanism," in captured.out
    assert "2 mechanism" in captured.err and "MechanismError: the model is a mechanism" \
        in captured.err


def test_near_mechanism_is_still_solved():
    """A 1e-3 mm moment arm is small, not a mechanism: the screen passes it to the solve and
    the batch equals solve()."""
    m = lever_model(arm=1e-3)
    r = invstat.solve(m, "spring")
    assert r.success and r.x[0] == pytest.approx(100.0 * 60.0 / 1e-3, rel=1e-9)
    f, d = solve_batch(m, "spring", np.array([[100.0]]), keys=["loads.bite.magnitude"],
                       diagnostics=True)
    assert d.table["status"].tolist() == ["optimal"]
    np.testing.assert_allclose(f.to_numpy()[0], r.x, rtol=1e-10)


# -- the criterion hooks, honoured by every route --------------------------------------------
class _HookedLever(invstat.Criterion):
    """The spring solved case by case, with its own derivative (the jacobian hook): on the
    lever ``F = bite * bite_y / arm``, so ``dF/dbite = F / bite``."""

    name = "_one_path_hooked_lever"
    description = "spring with a jacobian() hook"

    def solve(self, eq, p):
        return invstat.make_criterion("spring").solve(eq, p)

    def jacobian(self, eq, p, result, wrt):
        bite = p[eq.index("loads.bite.magnitude")]
        return np.column_stack([result.x / bite if w == "loads.bite.magnitude"
                                else np.full(result.x.size, np.nan) for w in wrt])


def test_jacobian_hook_is_honoured_by_sensitivity_and_jacobian_batch():
    invstat.register_criterion(_HookedLever, replace=True)
    m = lever_model(arm=30.0)
    key = "loads.bite.magnitude"
    s = invstat.sensitivity(m, _HookedLever.name, params=[key], values={key: 250.0})
    assert s.method == "criterion_jacobian"
    np.testing.assert_allclose(s.jacobian, [[60.0 / 30.0]], rtol=1e-12)
    # the reactions follow from the forces: the same as the spring's closed form
    ref = invstat.sensitivity(m, "spring", params=[key], values={key: 250.0})
    np.testing.assert_allclose(s.reaction_jacobian, ref.reaction_jacobian, rtol=1e-10,
                               atol=1e-12)
    X = np.array([[100.0], [250.0]])
    forces, jac = jacobian_batch(m, _HookedLever.name, X, keys=[key], wrt=[key])
    np.testing.assert_allclose(jac.to_numpy(), [[2.0], [2.0]], rtol=1e-12)
    np.testing.assert_allclose(forces.to_numpy()[:, 0], X[:, 0] * 2.0, rtol=1e-12)
