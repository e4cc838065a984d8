"""One error vocabulary: every bad input raises invstat's own class, naming what and where."""

from __future__ import annotations

import copy
import math

import pytest
from problems import SEVERAL, hinge_dict, several_model

import invstat
from invstat import errors
from invstat.cli.app import EXIT_CODES


def good() -> dict:
    return copy.deepcopy(hinge_dict(SEVERAL))


def load(data, file="m.toml"):
    return invstat.model_from_dict(data, file=file)


# -- the vocabulary ----------------------------------------------------------------------------
def test_hierarchy_and_exit_codes():
    assert issubclass(errors.InputError, errors.InvstatError)
    assert issubclass(errors.InputError, ValueError)
    for cls in (errors.ModelFileError, errors.PlanError, errors.OptionError,
                errors.UnknownCriterionError):
        assert issubclass(cls, errors.InputError)
        assert cls.exit_code == 2
    assert errors.MechanismError.exit_code == 3
    assert errors.InfeasibleError.exit_code == 4
    assert errors.SolverError.exit_code == 5
    codes = [c.exit_code for c in (errors.InputError, errors.MechanismError,
                                   errors.InfeasibleError, errors.SolverError)]
    assert len(set(codes)) == len(codes)
    assert EXIT_CODES == {"optimal": 0, "optimal_inaccurate": 6, "infeasible": 4,
                          "iteration_limit": 5, "solver_error": 5, "plan_error": 2,
                          "mechanism": 3}
    assert set(EXIT_CODES) == set(invstat.status.CASE_STATUSES)
    assert set(invstat.STATUSES) < set(EXIT_CODES)
    # the batch-only statuses exit like the errors invstat.solve raises for them
    assert EXIT_CODES["plan_error"] == errors.PlanError.exit_code
    assert EXIT_CODES["mechanism"] == errors.MechanismError.exit_code


def test_model_file_error_carries_where():
    with pytest.raises(errors.ModelFileError) as ei:
        d = good()
        d["muscles"]["a"]["pcsa"] = -1.0
        load(d)
    e = ei.value
    assert (e.file, e.table, e.key) == ("m.toml", "muscles.a", "pcsa")
    assert str(e).startswith("m.toml [muscles.a] key 'pcsa': expected a finite number > 0")


# -- model files: (mutation, table/key in the message, what is allowed) -------------------------
def _set(path, value):
    def mutate(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return mutate


def _drop(path):
    def mutate(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
    return mutate


MODEL_CASES = [
    ("missing muscles", _drop(["muscles"]), r"key 'muscles': missing required key; expected a "
     r"table"),
    ("missing origin", _drop(["muscles", "a", "origin"]),
     r"\[muscles\.a\] key 'origin': missing required key; expected a list of 3 finite numbers"),
    ("unknown key", _set(["muscles", "a", "stifness"], 3.0),
     r"\[muscles\.a\] key 'stifness': unknown key; allowed keys are segment, origin"),
    ("unknown top table", _set(["musles"], {}), r"key 'musles': unknown key"),
    ("string pcsa", _set(["muscles", "b", "pcsa"], "2"),
     r"\[muscles\.b\] key 'pcsa': expected a finite number > 0, got a string"),
    ("bool pcsa", _set(["muscles", "b", "pcsa"], True), r"got a boolean"),
    ("zero pcsa", _set(["muscles", "b", "pcsa"], 0.0), r"key 'pcsa': expected a finite number > 0"),
    ("nan stiffness", _set(["muscles", "c", "stiffness"], math.nan),
     r"\[muscles\.c\] key 'stiffness'.*non-finite number nan"),
    ("inf coordinate", _set(["muscles", "c", "origin"], [0.0, math.inf, 1.0]),
     r"\[muscles\.c\] key 'origin'.*non-finite number inf"),
    ("huge coordinate", _set(["muscles", "c", "origin"], [0.0, 1e300, 1.0]),
     r"key 'origin'.*implausibly large"),
    ("short vector", _set(["muscles", "d", "insertion"], [1.0, 2.0]),
     r"\[muscles\.d\] key 'insertion': expected a list of 3 finite numbers, got a list of "
     r"length 2"),
    ("long vector", _set(["supports", "joint_a", "point"], [1.0, 2.0, 3.0, 4.0]),
     r"\[supports\.joint_a\] key 'point'.*length 4"),
    ("vector of strings", _set(["loads", "bite", "point"], ["0", "60", "0"]),
     r"\[loads\.bite\] key 'point'.*got a string"),
    ("negative bite", _set(["loads", "bite", "magnitude"], -5.0),
     r"\[loads\.bite\] key 'magnitude': expected a finite number >= 0"),
    ("zero direction", _set(["loads", "bite", "direction"], [0.0, 0.0, 0.0]),
     r"\[loads\.bite\] key 'direction': direction has zero length"),
    ("unknown segment", _set(["muscles", "a", "segment"], "bdy"),
     r"\[muscles\.a\] key 'segment': unknown segment 'bdy'; defined segments are body"),
    ("coincident points", _set(["muscles", "a", "origin"], [20.0, 30.0, 0.0]),
     r"\[muscles\.a\] key 'insertion': origin and insertion coincide"),
    ("dependent directions",
     _set(["supports", "joint_a", "directions"], [[1, 0, 0], [2, 0, 0]]),
     r"\[supports\.joint_a\] key 'directions': directions must be linearly independent"),
    ("four directions",
     _set(["supports", "joint_a", "directions"], [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]]),
     r"key 'directions': expected a list of one to three lists"),
    ("unilateral not bool", _set(["supports", "joint_a", "unilateral"], "yes"),
     r"key 'unilateral': expected true or false"),
    ("frame not orthogonal", _set(["frame"], {"anterior": [0, 1, 0], "superior": [0, 1, 1]}),
     r"\[frame\] key 'superior': superior must be orthogonal"),
    ("no muscles", _set(["muscles"], {}), r"\[muscles\]: at least one muscle is required"),
    ("no supports", _set(["supports"], {}), r"\[supports\]: at least one support is required"),
    ("no segments", _set(["segments"], {}), r"\[segments\]: at least one segment"),
    ("muscle not a table", _set(["muscles", "a"], 3), r"\[muscles\.a\]: expected a table"),
    ("dotted name", _set(["muscles", "a.b"], dict(good()["muscles"]["a"])),
     r"\[muscles\]: invalid name 'a\.b'"),
    ("name not a string", _set(["name"], 3), r"key 'name': expected a string, got an integer"),
]


@pytest.mark.parametrize("label,mutate,pattern", MODEL_CASES, ids=[c[0] for c in MODEL_CASES])
def test_model_file_errors(label, mutate, pattern):
    d = good()
    mutate(d)
    with pytest.raises(errors.ModelFileError, match=pattern) as ei:
        load(d)
    assert str(ei.value).startswith("m.toml")


def test_broken_toml_names_line():
    with pytest.raises(errors.ModelFileError, match=r"^x\.toml: not valid TOML: .*line 2"):
        invstat.model_from_toml("name = 'a'\n[muscles.a\n", file="x.toml")


def test_missing_file_lists_bundled(tmp_path):
    with pytest.raises(errors.ModelFileError, match=r"no such model file.*dynjaw"):
        invstat.load_model(tmp_path / "nope.toml")


def test_unreadable_file(tmp_path):
    f = tmp_path / "bin.toml"
    f.write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(errors.ModelFileError, match=r"bin\.toml: not UTF-8 text"):
        invstat.load_model(f)


def test_top_level_not_a_table():
    with pytest.raises(errors.ModelFileError, match="expected a table, got a list"):
        invstat.model_from_dict([1, 2])


def test_spring_needs_stiffness():
    d = good()
    del d["muscles"]["b"]["stiffness"]
    with pytest.raises(errors.ModelFileError, match=r"needs a stiffness for every muscle; "
                       r"missing for b"):
        invstat.solve(load(d), "spring", options={"without_stiffness": "error"})
    # by default a muscle without a stiffness is slack, and the result says so
    res = invstat.solve(load(d), "spring")
    assert res.muscle_forces["b"] == 0.0 and res.info["slack"] == ["b"]
    for name in d["muscles"]:
        d["muscles"][name].pop("stiffness", None)
    with pytest.raises(errors.ModelFileError, match=r"missing for .*b"):
        invstat.solve(load(d), "spring")


# -- plans, parameters, options, criteria ------------------------------------------------------
@pytest.mark.parametrize("plan,pattern", [
    ({"dtrr": 1.0}, r"unknown plan key 'dtrr'; valid keys are dtr, drot"),
    ({"dtr": "5"}, r"plan key 'dtr' must be a number \(mm\)"),
    ({"dtr": True}, r"plan key 'dtr' must be a number"),
    ({"drot": math.nan}, r"plan key 'drot' must be finite"),
    ({"drot": math.inf}, r"plan key 'drot' must be finite"),
    ({"dtr": 1e300}, r"plan key 'dtr' is implausibly large \(1e\+300 mm; at most 1e\+09"),
    ([("dtr", 1.0)], r"a plan must be a mapping"),
])
def test_plan_errors(plan, pattern):
    with pytest.raises(errors.PlanError, match=pattern):
        invstat.solve("default", plan=plan)


def test_plan_needs_segment_and_pivot():
    with pytest.raises(errors.PlanError, match=r"moves segment 'distal', which the model does "
                       r"not have; its segments are body"):
        invstat.solve(several_model(), plan={"dtr": 2.0})
    d = invstat.load_model("default").to_dict()
    d["segments"]["distal"] = {}
    m = invstat.model_from_dict(d)
    with pytest.raises(errors.PlanError, match=r"\[segments\.distal\] has no 'pivot'"):
        invstat.solve(m, plan={"drot": 2.0})
    # a translation needs no pivot
    assert invstat.solve(m, plan={"dtr": 2.0}).success


@pytest.mark.parametrize("params,pattern", [
    ({"muscles.zz.pcsa": 1.0}, r"unknown parameter 'muscles\.zz\.pcsa'"),
    ({"dtr": 1.0}, r"'dtr' is a plan key; pass it in the plan"),
    ({"muscles.a.stiffness": math.nan}, r"parameter 'muscles\.a\.stiffness' must be finite"),
    ({"muscles.a.stiffness": 0.0}, r"parameter 'muscles\.a\.stiffness' must be > 0"),
    ({"muscles.a.pcsa": -2.0}, r"'muscles\.a\.pcsa' must be > 0"),
    ({"loads.bite.magnitude": -1.0}, r"'loads\.bite\.magnitude' must be >= 0"),
    ({"loads.bite.point.y": "3"}, r"'loads\.bite\.point\.y' must be a number"),
])
def test_parameter_override_errors(params, pattern):
    with pytest.raises(errors.PlanError, match=pattern):
        invstat.solve(several_model(), params=params)


def test_with_parameters_errors():
    m = several_model()
    with pytest.raises(errors.ModelFileError, match=r"unknown parameter name 'muscles\.q\.pcsa'"
                       r": no muscle named 'q'; known: a, b, c, d"):
        m.with_parameters({"muscles.q.pcsa": 1.0})
    with pytest.raises(errors.ModelFileError, match=r"\[muscles\.a\] key 'pcsa'"):
        m.with_parameters({"muscles.a.pcsa": -1.0})


def test_option_and_criterion_errors():
    with pytest.raises(errors.OptionError, match=r"criterion 'spring' has no option 'finit'; "
                       r"its options are: finite"):
        invstat.solve("default", "spring", options={"finit": True})
    with pytest.raises(errors.OptionError, match=r"option 'finite' must be true or false, "
                       r"got 'yes'"):
        invstat.solve("default", "spring", options={"finite": "yes"})
    with pytest.raises(errors.UnknownCriterionError, match=r"unknown criterion 'sprung'; "
                       r"available criteria are: .*spring"):
        invstat.solve("default", "sprung")
    with pytest.raises(errors.UnknownCriterionError, match=r"must be a name or an "
                       r"invstat\.Criterion, got int"):
        invstat.solve("default", 3)


def test_finite_spring_needs_a_hinge():
    d = good()
    d["supports"] = {"j": {"segment": "body", "point": [0.0, 0.0, 0.0]}}
    with pytest.raises(errors.OptionError, match=r"finite=true needs a one-degree-of-freedom "
                       r"hinge.*3 rigid-motion degree"):
        invstat.solve(load(d), "spring", options={"finite": True})
