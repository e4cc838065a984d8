"""Condylar loads: joint normals in the model file, the quantities and their balance, what is
statically determinate and how a criterion splits the rest, and their derivatives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from problems import SEVERAL, equilibrium_defect, hinge_dict, mirror_model

import invstat
from invstat.condylar import QUANTITIES, condylar_load_jacobian, load_quantities
from invstat.statics.determinacy import (
    condylar_loads,
    joint_normals,
    null_directions,
    reactions_of_solutions,
    split_of_solution,
    splits_of_solutions,
)

THETA = 35.0


def _hinge(**support_extra) -> invstat.Model:
    d = hinge_dict(SEVERAL, bite_x=12.0)
    for name, extra in support_extra.items():
        d["supports"][name].update(extra)
    return invstat.model_from_dict(d)


@pytest.fixture(scope="module")
def default():
    return invstat.load_model("default")


# -- the model file ---------------------------------------------------------------------------
def test_eminence_angle_defines_normal_and_path():
    m = _hinge(joint_a={"eminence_angle": THETA})
    s = m.supports["joint_a"]
    A, S = np.asarray(m.frame.anterior), np.asarray(m.frame.superior)
    t = math.radians(THETA)
    np.testing.assert_allclose(s.joint_normal(m.frame), math.sin(t) * A + math.cos(t) * S,
                               atol=1e-15)
    path = s.eminence_path(m.frame)
    np.testing.assert_allclose(path, math.cos(t) * A - math.sin(t) * S, atol=1e-15)
    assert abs(float(path @ s.joint_normal(m.frame))) < 1e-15  # the path is tangential
    # default: the superior direction; an explicit normal is normalised
    np.testing.assert_array_equal(m.supports["joint_b"].joint_normal(m.frame), S)
    assert m.supports["joint_b"].eminence_path(m.frame) is None
    m2 = _hinge(joint_b={"normal": [0.0, 1.0, 2.0]})
    np.testing.assert_allclose(m2.supports["joint_b"].joint_normal(m2.frame),
                               np.array([0.0, 1.0, 2.0]) / math.sqrt(5.0), atol=1e-15)


def test_joint_normals_round_trip():
    m = _hinge(joint_a={"eminence_angle": THETA}, joint_b={"normal": [0.0, 0.6, 0.8]})
    again = invstat.model_from_toml(m.to_toml())
    assert again == m
    assert again.supports["joint_a"].eminence_angle == THETA
    assert again.supports["joint_a"].normal is None
    assert again.supports["joint_b"].normal == (0.0, 0.6, 0.8)
    assert "normal" not in m.to_dict()["supports"]["joint_a"]
    # the mirror image keeps the angle and mirrors an explicit normal
    mm = mirror_model(_hinge(joint_b={"normal": [0.3, 0.6, 0.8]}))
    np.testing.assert_allclose(mm.supports["joint_b"].normal, np.array([-0.3, 0.6, 0.8])
                               / np.linalg.norm([0.3, 0.6, 0.8]))


@pytest.mark.parametrize("extra,match", [
    ({"normal": [0.0, 0.0, 1.0], "eminence_angle": 20.0},
     r"\[supports.joint_a\] key 'normal': give either 'normal' or 'eminence_angle', not both"),
    ({"normal": [0.0, 0.3, -1.0]},
     r"key 'normal': the joint normal points from the condyle towards the skull"),
    ({"normal": [0.0, 0.0, 0.0]}, r"key 'normal': direction has zero length"),
    ({"normal": [0.0, 1.0]}, r"key 'normal': expected a list of 3 finite numbers, got a list"),
    ({"eminence_angle": 90.0}, r"key 'eminence_angle': expected a finite number of degrees "
                               r"strictly between -90 and 90, got 90.0"),
    ({"eminence_angle": "steep"}, r"key 'eminence_angle': expected .* got a string"),
    ({"eminence_angle": True}, r"key 'eminence_angle': expected .* got a boolean"),
])
def test_bad_joint_normals_are_rejected(extra, match):
    d = hinge_dict(SEVERAL)
    d["supports"]["joint_a"].update(extra)
    with pytest.raises(invstat.ModelFileError, match=match):
        invstat.model_from_dict(d, file="bad.toml")


# -- the quantities and the balance --------------------------------------------------------------
def _balance_defect(model, res, loads) -> float:
    """|sum of forces and moments| of muscles, condylar-load vectors and loads, relative to the
    load, from the model's own geometry (independent of invstat's statics)."""
    return equilibrium_defect(res, model, {n: ld.vector for n, ld in loads.items()})


CRITERIA = [("spring", {}), ("min_force_squared", {}), ("min_joint_reaction", {}),
            ("min_stress_cubed", {}), ("min_force_squared", {"friction": 0.3}),
            ("min_max_activation", {})]


@pytest.mark.parametrize("crit,opts", CRITERIA, ids=lambda v: str(v))
def test_loads_balance_muscles_and_bite(default, crit, opts):
    """Force and moment balance of muscles, condylar loads and bite to 1e-9 of the load, and
    each quantity against its definition."""
    eq = invstat.equilibrium(default)
    p = eq.parameter_vector()
    res = invstat.make_criterion(crit, **opts).solve(eq, p)
    assert res.status == "optimal"
    loads = condylar_loads(eq, p, res.reactions)
    assert _balance_defect(default, res, loads) < 1e-9
    for i, (name, ld) in enumerate(loads.items()):
        R = np.asarray(res.reactions[i])
        n = default.supports[name].joint_normal(default.frame)
        np.testing.assert_array_equal(ld.vector, R)
        assert ld.compressive == pytest.approx(-R @ n, abs=1e-12)
        assert ld.magnitude == pytest.approx(np.linalg.norm(R), abs=1e-12)
        cos = -R @ n / np.linalg.norm(R)
        assert ld.angle_deg == pytest.approx(math.degrees(math.acos(cos)), abs=1e-6)
        assert ld.compressive > 0  # the skull presses on both condyles in a clench


def test_working_side_compressive_load_rises_with_advancement(default):
    """The issue's measured numbers: 151 N -> 194 N (+28 %) for dtr = 5 under spring."""
    eq = invstat.equilibrium(default)
    out = []
    for dtr in (0.0, 5.0):
        p = eq.parameter_vector({"dtr": dtr})
        res = invstat.make_criterion("spring").solve(eq, p)
        out.append(condylar_loads(eq, p, res.reactions)["condyle_right"].compressive)
    assert out[0] == pytest.approx(151.01, abs=0.01)
    assert out[1] == pytest.approx(193.80, abs=0.01)
    assert 100 * (out[1] / out[0] - 1) == pytest.approx(28.3, abs=0.1)


def test_quantities_of_hand_made_vectors():
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.6, 0.8]])
    R = np.array([[[0.0, 0.0, -10.0], [0.0, -6.0, -8.0]],      # pure compression
                  [[3.0, 0.0, -4.0], [0.0, 8.0, -6.0]],        # 36.87 deg; pure shear
                  [[0.0, 0.0, 2.0], [0.0, 0.0, 0.0]]])         # distraction; zero load
    q = load_quantities(R, n)
    np.testing.assert_allclose(q[0], [[10, 10, 0], [10, 10, 0]], atol=1e-12)
    np.testing.assert_allclose(q[1, 0], [4, 5, math.degrees(math.atan2(3, 4))], atol=1e-12)
    np.testing.assert_allclose(q[1, 1], [0, 10, 90], atol=1e-12)
    np.testing.assert_allclose(q[2, 0], [-2, 2, 180], atol=1e-12)
    assert q[2, 1, 0] == 0 and q[2, 1, 1] == 0 and np.isnan(q[2, 1, 2])


# -- determinacy ---------------------------------------------------------------------------------
def test_two_ball_condyles_axial_split_is_indeterminate(default):
    eq = invstat.equilibrium(default)
    p = eq.parameter_vector()
    res = invstat.solve(default, "spring")
    loads = condylar_loads(eq, p, res.reactions)
    e = np.array([1.0, 0.0, 0.0])  # the line through both condyles, to the patient's left
    for ld in loads.values():
        assert not ld.determinate and ld.compressive_determinate
        assert ld.split == "minimum_norm"
        np.testing.assert_allclose(ld.indeterminate_axis, e, atol=1e-12)
    total = sum(float(ld.vector @ e) for ld in loads.values())
    assert loads["condyle_right"].axial_sum == pytest.approx(total, abs=1e-12)
    assert "only their sum along it is determined: +3.20 N" in loads.note
    assert "the compressive loads do not" in loads.note
    # any other split balances as well, with the same compressive loads and axial sum
    R = np.asarray(res.reactions, float).copy()
    R[0] += 40.0 * e
    R[1] -= 40.0 * e
    other = condylar_loads(eq, p, R)
    assert _balance_defect(default, res, other) < 1e-9
    for a, b in zip(loads.values(), other.values(), strict=True):
        assert a.compressive == pytest.approx(b.compressive, abs=1e-12)
        assert a.axial_sum == pytest.approx(b.axial_sum, abs=1e-12)
        assert abs(a.magnitude - b.magnitude) > 1.0  # what the split decides


def test_normal_with_an_axial_part_makes_the_compressive_load_indeterminate():
    m = _hinge(joint_a={"normal": [0.2, 0.0, 1.0]})
    eq = invstat.equilibrium(m)
    p = eq.parameter_vector()
    res = invstat.solve(m, "spring")
    loads = condylar_loads(eq, p, res.reactions)
    assert not loads["joint_a"].compressive_determinate
    assert loads["joint_b"].compressive_determinate
    assert "and so do the compressive loads of joint_a" in loads.note


def test_statically_determinate_supports():
    """A ball joint and a two-direction support (y, z) leave the hinge with no internal force:
    every quantity is determinate."""
    d = hinge_dict(SEVERAL)
    d["supports"]["joint_b"]["directions"] = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    m = invstat.model_from_dict(d)
    eq = invstat.equilibrium(m)
    p = eq.parameter_vector()
    assert all(U.size == 0 for U in null_directions(eq, p).values())
    loads = condylar_loads(eq, p, invstat.solve(m, "spring").reactions)
    assert loads.all_determinate and loads.note is None
    assert all(ld.split == "statics" and ld.axial_sum is None for ld in loads.values())


@pytest.mark.parametrize("crit,opts,split", [
    ("spring", {}, "minimum_norm"),
    ("min_force_squared", {}, "minimum_norm"),
    ("min_joint_reaction", {}, "criterion"),         # strictly convex in the reactions
    ("min_force_squared", {"friction": 0.0}, "criterion"),   # frictionless: cones pin it
    ("min_force_squared", {"friction": 0.3}, "solver"),      # inside the cones: free
])
def test_how_a_criterion_splits_the_reactions(default, crit, opts, split):
    eq = invstat.equilibrium(default)
    p = eq.parameter_vector()
    c = invstat.make_criterion(crit, **opts)
    res = c.solve(eq, p)
    if res.info.get("reactions_eliminated", True):
        got = "minimum_norm"
    else:
        x = res.decision_vector
        got = split_of_solution(eq, c.formulate(eq), x, p)
    assert got == split
    loads = condylar_loads(eq, p, res.reactions, split=got)
    assert all(ld.determinate == (got == "criterion") for ld in loads.values())
    assert all(ld.compressive_determinate for ld in loads.values())


def test_splits_and_reactions_of_many_cases_equal_one_at_a_time(default):
    """The mapped split and reactions of a batch of optima are the one-case ones, case by case,
    with "solver" and "criterion" splits in one batch (cases of different criteria share the
    parameter vectors; the cone criterion at two friction coefficients)."""
    eq = invstat.equilibrium(default)
    plans = [{"dtr": 0.0}, {"dtr": 5.0, "pitch_right": 2.0}, {"drot": -3.0, "dtr": -3.0}]
    P = np.column_stack([eq.parameter_vector(pl) for pl in plans])
    seen = set()
    for crit, opts in [("min_joint_reaction", {}), ("min_force_squared", {"friction": 0.0}),
                       ("min_force_squared", {"friction": 0.3})]:
        c = invstat.make_criterion(crit, **opts)
        form = c.formulate(eq)
        res = [c.solve(eq, P[:, j]) for j in range(P.shape[1])]
        X = np.array([r.decision_vector for r in res])
        one = [split_of_solution(eq, form, X[j], P[:, j]) for j in range(P.shape[1])]
        # the mapped rule with the cases mixed: a split that mixes up cases would differ
        mix = np.array([0, 2, 1, 1, 0])
        assert splits_of_solutions(eq, form, X[mix], P[:, mix]) == [one[j] for j in mix]
        seen.update(one)
        R = reactions_of_solutions(eq, X[:, form.reaction_index], P)
        for j, r in enumerate(res):
            np.testing.assert_allclose(R[j], r.reactions, rtol=1e-12, atol=1e-9)
    assert seen == {"solver", "criterion"}
    assert splits_of_solutions(eq, form, np.zeros((0, form.nx)), P[:, :0]) == []


def test_joint_normals_and_to_dict(default):
    np.testing.assert_array_equal(joint_normals(default), [[0, 0, 1], [0, 0, 1]])
    eq = invstat.equilibrium(default)
    p = eq.parameter_vector()
    d = condylar_loads(eq, p, invstat.solve(default).reactions).to_dict()
    assert set(d) == {"condyle_right", "condyle_left"}
    for entry in d.values():
        assert {"vector", "compressive", "magnitude", "angle_deg", "determinate"} <= set(entry)
        assert isinstance(entry["determinate"], bool) and len(entry["vector"]) == 3


# -- derivatives ---------------------------------------------------------------------------------
PARAMS = ["dtr", "drot", "pitch_right", "muscles.medial_pterygoid_right.insertion.y",
          "loads.bite_right_first_molar.magnitude", "supports.condyle_left.point.z"]


def _quantities(model, crit, plan, params=None):
    eq = invstat.equilibrium(model)
    p = eq.parameter_vector(plan, params)
    res = invstat.make_criterion(crit).solve(eq, p)
    return condylar_loads(eq, p, res.reactions).values_array


@pytest.mark.parametrize("crit", ["spring", "min_force_squared", "min_stress_cubed"])
def test_condylar_load_jacobian_matches_central_differences(default, crit):
    """d(compressive, magnitude, angle)/dp by the chain rule against central differences of
    re-solves: |J - FD| <= 2e-5 (1 + |FD|)."""
    plan = {"dtr": 4.0, "drot": -2.0}
    s = invstat.sensitivity(default, crit, plan=plan, params=PARAMS)
    eq = invstat.equilibrium(default)
    p = eq.parameter_vector(plan)
    loads = condylar_loads(eq, p, np.asarray(s.reactions).reshape(-1, 3))
    cj = condylar_load_jacobian(s, loads)
    np.testing.assert_allclose(cj.values, _quantities(default, crit, plan), atol=1e-9)
    h = 1e-2
    worst = 0.0
    for j, name in enumerate(PARAMS):
        if name in invstat.PLAN_KEYS:
            up = _quantities(default, crit, {**plan, name: plan.get(name, 0.0) + h})
            dn = _quantities(default, crit, {**plan, name: plan.get(name, 0.0) - h})
        else:
            v = default.parameters()[name]
            up = _quantities(default, crit, plan, {name: v + h})
            dn = _quantities(default, crit, plan, {name: v - h})
        fd = (up - dn) / (2 * h)
        err = np.abs(cj.jacobian[:, :, j] - fd) / (1.0 + np.abs(fd))
        worst = max(worst, float(err.max()))
    assert worst < 2e-5
    d = cj.to_dict()
    assert set(d["condyle_right"]) == {*QUANTITIES, "vector", "determinate"}
    assert d["units"]["compressive"]["dtr"] == "N/mm"
    assert d["units"]["angle_deg"]["drot"] == "deg/deg"


def test_condylar_load_hessian_matches_differences_of_the_jacobian(default):
    params = ["dtr", "drot", "pitch_left"]
    s = invstat.sensitivity(default, "spring", params=params, hessian=True)
    eq = invstat.equilibrium(default)
    p = eq.parameter_vector()
    cj = condylar_load_jacobian(s, condylar_loads(eq, p, np.asarray(s.reactions).reshape(-1, 3)))
    h = 1e-3
    for k, name in enumerate(params):
        js = []
        for sign in (1, -1):
            sk = invstat.sensitivity(default, "spring", plan={name: sign * h}, params=params)
            pk = eq.parameter_vector({name: sign * h})
            lk = condylar_loads(eq, pk, np.asarray(sk.reactions).reshape(-1, 3))
            js.append(condylar_load_jacobian(sk, lk).jacobian)
        fd = (js[0] - js[1]) / (2 * h)
        np.testing.assert_allclose(cj.hessian[:, :, :, k], fd, rtol=1e-5, atol=1e-6)


# -- where every answer is built -----------------------------------------------------------------
def test_result_carries_the_condylar_loads(default):
    import json

    res = invstat.solve(default, "spring", plan={"dtr": 5.0})
    d = json.loads(json.dumps(res.to_dict()))
    assert set(d["condylar_loads"]) == {"condyle_right", "condyle_left"}
    right = d["condylar_loads"]["condyle_right"]
    assert right["vector"] == pytest.approx(d["support_reactions"]["condyle_right"], abs=1e-12)
    assert right["compressive"] == pytest.approx(193.80, abs=0.01)
    assert right["determinate"] is False and right["compressive_determinate"] is True
    # the rest of the JSON contract is unchanged
    assert {"criterion", "status", "muscle_forces", "support_reactions", "loads"} <= set(d)
    # a criterion with reaction variables reports its own split
    mj = invstat.solve(default, "min_joint_reaction")
    assert all(ld.split == "criterion" and ld.determinate for ld in mj.condylar_loads.values())
    # the exact finite rotation too
    fin = invstat.solve(default, "spring", options={"finite": True})
    eq = invstat.equilibrium(default)
    again = condylar_loads(eq, eq.parameter_vector(), fin.reactions)
    np.testing.assert_allclose(fin.condylar_loads.values_array, again.values_array)


def test_no_loads_without_an_answer():
    d = hinge_dict(SEVERAL, bite=1e6)
    m = invstat.model_from_dict(d)
    res = invstat.solve(m, "min_force_squared", options={"upper_bounds": True})
    assert res.status == "infeasible"
    assert res.condylar_loads is None and res.to_dict()["condylar_loads"] is None


@pytest.mark.parametrize("crit,opts", [("spring", {}), ("min_force_squared", {}),
                                       ("min_joint_reaction", {}), ("weighted", {}),
                                       ("min_force_squared", {"friction": 0.3}),
                                       ("min_force_squared", {"friction": 0.0})],
                         ids=lambda v: str(v))
def test_solve_batch_condylar_loads_equal_solve(default, crit, opts):
    import pandas as pd

    plans = pd.DataFrame({"dtr": [0.0, 5.0, -3.0], "pitch_right": [0.0, 2.0, -1.0],
                          "muscles.medial_pterygoid_right.insertion.z": [31.289, 33.0, 30.0]})
    F, L = invstat.solve_batch(default, crit, plans, options=opts,
                               outputs=("forces", "condylar_loads"))
    F2 = invstat.solve_batch(default, crit, plans, options=opts)  # the default return kept
    assert list(F2.columns) == list(F.columns)
    np.testing.assert_allclose(F.to_numpy(), F2.to_numpy(), rtol=1e-9, atol=1e-9)
    assert list(L.columns.get_level_values("field")[:7]) == list(
        invstat.batch.batch.CONDYLAR_FIELDS)
    for i, row in plans.iterrows():
        r = invstat.solve(default, crit, plan={"dtr": row["dtr"],
                                               "pitch_right": row["pitch_right"]},
                          params={"muscles.medial_pterygoid_right.insertion.z":
                                  row["muscles.medial_pterygoid_right.insertion.z"]},
                          options=opts)
        for s, ld in r.condylar_loads.items():
            got = [L.loc[i, (s, f)] for f in ("Rx", "Ry", "Rz")]
            np.testing.assert_allclose(got, ld.vector, rtol=1e-7, atol=1e-7)
            np.testing.assert_allclose([L.loc[i, (s, q)] for q in QUANTITIES],
                                       [ld.compressive, ld.magnitude, ld.angle_deg],
                                       rtol=1e-7, atol=1e-6)
            assert bool(L.loc[i, (s, "determinate")]) == ld.determinate
    with pytest.raises(invstat.OptionError, match="outputs must be"):
        invstat.solve_batch(default, crit, plans, outputs=("reactions",))


def test_batch_tables_share_no_column_index(default):
    """The column index of the condylar table is built once and copied for every table:
    renaming one table's levels leaves the next one's alone."""
    import pandas as pd

    plans = pd.DataFrame({"dtr": [0.0, 2.0]})
    _, first = invstat.solve_batch(default, "spring", plans, outputs=("forces", "condylar_loads"))
    first.columns.names = ["a", "b"]
    _, second = invstat.solve_batch(default, "spring", plans,
                                    outputs=("forces", "condylar_loads"))
    assert list(second.columns.names) == ["support", "field"]


def test_compare_and_sensitivity_report_condylar_loads(default, tmp_path, capsys):
    import json

    from invstat.cli.app import main

    cmp = invstat.compare(default, ["spring", "min_joint_reaction"])
    t = cmp.condylar_loads
    assert t.loc[("condyle_right", "compressive"), "spring"] == pytest.approx(151.01, abs=0.01)
    assert t.loc[("condyle_right", "determinate"), "min_joint_reaction"] is True
    assert main(["compare", "--criteria", "spring,min_joint_reaction", "--out",
                 str(tmp_path)]) == 0
    assert "condylar loads (compressive N along the joint normal" in capsys.readouterr().out
    assert (tmp_path / "compare_condylar_loads.csv").stat().st_size > 0
    assert main(["sensitivity", "--params", "dtr,drot", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    cj = out["condylar_load_jacobian"]
    assert cj["condyle_right"]["compressive"]["dtr"] == pytest.approx(8.568, abs=1e-3)
    assert cj["condyle_right"]["determinate"]["magnitude"] is False
    assert cj["units"]["compressive"]["drot"] == "N/deg"


def test_bsso_study_condylar_tables(default, tmp_path):
    from invstat.studies.bsso import run_bsso

    s = run_bsso(default, "spring", n_random=0)
    ct = s.condylar_table3
    assert list(ct.columns) == ["condyle_right compressive", "condyle_right magnitude",
                                "condyle_left compressive", "condyle_left magnitude"]
    assert ct.index.equals(s.table3.index)
    # the number: +28.3 % at dtr = 5 lies between the +4 and +6 grid rows
    assert ct.loc[("dtr", 4.0), "condyle_right compressive"] == pytest.approx(22.68, abs=0.01)
    loads0 = s.condylar_loads.iloc[0]
    assert loads0[("condyle_right", "compressive")] == pytest.approx(151.01, abs=0.01)
    # a row of the table against a direct solve
    r = invstat.solve(default, "spring", plan={"pitch_left": 3.0})
    q = r.condylar_loads["condyle_left"].magnitude
    assert ct.loc[("pitch_left", 3.0), "condyle_left magnitude"] == pytest.approx(
        100 * (q / loads0[("condyle_left", "magnitude")] - 1), abs=1e-9)
    assert s.condylar_error.shape == (10, 4)
    assert float(s.condylar_error.abs().max().max()) < 2.0
    assert "percentage change of the condylar loads" in s.summary()
    assert "minimum-norm one" in s.condylar_note
    s.write(tmp_path, figures=True)
    for name in ("condylar_table3.csv", "condylar_loads.csv", "condylar_superposition.csv",
                 "condylar_sweep.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_diagonal_hessian_equals_the_full_one(default):
    params = ["dtr", "pitch_right", "muscles.medial_pterygoid_left.insertion.y"]
    for crit in ("spring", "min_force_squared"):
        full = invstat.sensitivity(default, crit, plan={"dtr": 3.0}, params=params,
                                   hessian=True)
        diag = invstat.sensitivity(default, crit, plan={"dtr": 3.0}, params=params,
                                   hessian="diagonal")
        assert diag.hessian is None and diag.reaction_hessian is None
        np.testing.assert_allclose(diag.hessian_diagonal, np.einsum("ijj->ij", full.hessian),
                                   rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(diag.reaction_hessian_diagonal,
                                   np.einsum("ijj->ij", full.reaction_hessian),
                                   rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(diag.condylar_load_jacobian.hessian_diagonal,
                                   np.einsum("skjj->skj", full.condylar_load_jacobian.hessian),
                                   rtol=1e-9, atol=1e-12)
        assert "hessian_diagonal" in diag.to_dict()
    with pytest.raises(invstat.OptionError, match="hessian must be true, false or 'diagonal'"):
        invstat.sensitivity(default, params=["dtr"], hessian="full")
