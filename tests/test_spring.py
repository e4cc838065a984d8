"""The spring criterion against analytic reference cases, the energy theorem and invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from problems import (
    SEVERAL,
    bite_moment,
    hinge_dict,
    lever_model,
    mirror_model,
    moment_arms,
    several_model,
    swap_side,
    vertical_muscle,
)

import invstat
from invstat.errors import MechanismError, ModelFileError, OptionError


def test_planar_lever_one_muscle():
    # F * arm = bite * bite_y about the hinge; reactions carry the rest
    res = invstat.solve(lever_model(arm=30.0, bite_y=60.0, bite=100.0))
    assert res.status == "optimal"
    assert res.x[0] == pytest.approx(200.0, rel=1e-12)
    total = res.reactions.sum(axis=0)
    # vertical: muscle 200 up, bite 100 down -> supports push 100 down
    np.testing.assert_allclose(total, [0.0, 0.0, -100.0], atol=1e-9)
    assert res.residual < 1e-12
    # ball joints share the reaction symmetrically (minimum norm)
    np.testing.assert_allclose(res.reactions[0], res.reactions[1], atol=1e-9)


def test_hinge_several_muscles_f_equals_c_m_theta():
    model = several_model(bite=120.0)
    m = moment_arms(model)  # independent of invstat
    c = np.array([mu["stiffness"] for mu in SEVERAL])
    M = bite_moment(model)  # negative: the bite opens (about +x)
    theta = -M / np.sum(c * m**2)
    res = invstat.solve(model)
    np.testing.assert_allclose(res.x, c * m * theta, rtol=1e-10)
    # the reported rotation is that hinge angle (rad -> deg); the jaw opens
    assert res.info["hinge_opening_deg"] == pytest.approx(math.degrees(theta), rel=1e-10)
    np.testing.assert_allclose(res.info["moment_arms_mm"]["a"], m[0], rtol=1e-10)
    np.testing.assert_allclose(np.abs(res.info["hinge_axis"]), [1.0, 0.0, 0.0], atol=1e-12)


def test_energy_theorem_equals_constrained_minimiser():
    # the spring forces minimise sum F^2/(2c) subject to equilibrium (F free in sign), solved
    # here independently by the KKT system of that QP on the hand-computed moment balance
    model = several_model(bite=80.0)
    m = moment_arms(model)
    c = np.array([mu["stiffness"] for mu in SEVERAL])
    M = -bite_moment(model)
    K = np.block([[np.diag(1 / c), m[:, None]], [m[None, :], np.zeros((1, 1))]])
    sol = np.linalg.solve(K, np.concatenate([np.zeros(len(c)), [M]]))
    res = invstat.solve(model)
    np.testing.assert_allclose(res.x, sol[:-1], rtol=1e-10)


def test_compressed_spring_is_reported_negative():
    # muscle "d" pulls behind the axis (negative arm) -> compressed by the opening rotation
    muscles = [vertical_muscle(30.0, stiffness=10.0, name="front"),
               vertical_muscle(-20.0, stiffness=10.0, name="back")]
    res = invstat.solve(invstat.model_from_dict(hinge_dict(muscles)))
    assert res.muscle_forces["back"] < 0
    assert res.info["compressed"] == ["back"]
    assert any("compressed" in w and "back" in w for w in res.warnings)


def test_stiffness_scaling_changes_no_force_only_displacement():
    model = invstat.load_model("default")
    k = 3.7
    scaled = model.with_parameters({f"muscles.{n}.stiffness": k * mu.stiffness
                                    for n, mu in model.muscles.items()})
    a, b = invstat.solve(model), invstat.solve(scaled)
    np.testing.assert_allclose(b.x, a.x, rtol=1e-12)
    assert b.info["hinge_opening_deg"] == pytest.approx(a.info["hinge_opening_deg"] / k,
                                                        rel=1e-12)


@pytest.mark.parametrize("factor", [0.25, 2.0, 10.0])
def test_forces_scale_linearly_with_the_bite(factor):
    model = invstat.load_model("default")
    name = "loads.bite_right_first_molar.magnitude"
    base = invstat.solve(model)
    res = invstat.solve(model, params={name: factor * model.parameters()[name]})
    np.testing.assert_allclose(res.x, factor * base.x, rtol=1e-12)
    np.testing.assert_allclose(res.reactions, factor * base.reactions, rtol=1e-9, atol=1e-9)


def test_mirrored_model_gives_mirrored_forces():
    model = invstat.load_model("default")
    mirrored = mirror_model(model)
    a, b = invstat.solve(model), invstat.solve(mirrored)
    fa, fb = a.muscle_forces, b.muscle_forces
    for name, f in fa.items():
        assert fb[swap_side(name)] == pytest.approx(f, rel=1e-10)
    ra, rb = a.support_reactions, b.support_reactions
    for name, r in ra.items():
        np.testing.assert_allclose(rb[swap_side(name)], [-r[0], r[1], r[2]], atol=1e-8)
    # working/balancing roles follow the bite
    assert mirrored.bite_side() == "left"
    assert mirrored.muscle_roles()["superficial_masseter_left"] == "working"


def test_pachnicz2021_reproduces_table1_and_reports_rotation():
    res = invstat.solve("default")
    from problems import TABLE1

    for base, (w, b) in TABLE1.items():
        assert res.muscle_forces[f"{base}_right"] == pytest.approx(w, abs=0.01)
        assert res.muscle_forces[f"{base}_left"] == pytest.approx(b, abs=0.01)
    assert res.info["hinge_opening_deg"] == pytest.approx(21.3, abs=0.05)
    assert any("21.3 deg" in w for w in res.warnings)
    assert res.indeterminate and "indeterminate" in res.indeterminate
    assert res.residual < 1e-12


def test_finite_rotation_variant():
    res = invstat.solve("default", options={"finite": True})
    lin = invstat.solve("default")
    assert res.status == "optimal" and res.solver == "ipopt"
    assert res.residual < 1e-8
    # exact geometry: a somewhat smaller rotation and forces a few to ~20 % lower
    assert abs(res.info["finite_rotation_deg"]) < abs(lin.info["hinge_opening_deg"])
    rel = res.info["max_relative_difference_from_linear"]
    assert 0.01 < rel < 0.3
    np.testing.assert_allclose(list(res.info["linear_forces"].values()), lin.x, rtol=1e-12)


def test_finite_rotation_agrees_with_linear_for_a_small_load():
    model = invstat.load_model("default")
    name = "loads.bite_right_first_molar.magnitude"
    small = {name: 1e-3 * model.parameters()[name]}
    res = invstat.solve(model, params=small, options={"finite": True})
    lin = invstat.solve(model, params=small)
    np.testing.assert_allclose(res.x, lin.x, rtol=2e-3)


def test_finite_needs_a_hinge():
    data = hinge_dict([vertical_muscle(30.0, stiffness=5.0), vertical_muscle(20.0, x=10.0,
                                                                              stiffness=5.0)])
    data["supports"] = {"ball": {"segment": "body", "point": [0.0, 0.0, 0.0]}}
    model = invstat.model_from_dict(data)
    with pytest.raises((OptionError, MechanismError)):
        invstat.solve(model, options={"finite": True})


def test_spring_requires_stiffness_with_a_fix_in_the_message():
    with pytest.raises(ModelFileError, match=r"needs a stiffness.*invstat calibrate"):
        invstat.solve("dynjaw", "spring")


def test_mechanism_is_a_clear_error():
    # every muscle line passes through the hinge axis: zero moment arms
    muscles = [{"insertion": [10.0, 0.0, -20.0], "origin": [10.0, 0.0, 60.0], "stiffness": 1.0},
               {"insertion": [-10.0, 0.0, -20.0], "origin": [-10.0, 0.0, 60.0],
                "stiffness": 1.0}]
    model = invstat.model_from_dict(hinge_dict(muscles))
    with pytest.raises(MechanismError, match=r"mechanism.*rotation about axis.*moment arms"):
        invstat.solve(model)


def test_unknown_option_lists_the_valid_ones():
    with pytest.raises(OptionError, match=r"no option 'finit'.*finite"):
        invstat.solve("default", options={"finit": True})
    with pytest.raises(OptionError, match=r"option 'finite' must be true or false"):
        invstat.solve("default", options={"finite": "yes"})


def test_closed_form_expression_matches_numeric_solve():
    import casadi as ca

    eq = invstat.equilibrium(invstat.load_model("default"))
    expr = invstat.get_criterion("spring")().forces_expression(eq)
    f = ca.Function("F", [eq.p], [expr])
    p = eq.parameter_vector({"dtr": 4.0, "yaw_left": 2.0})
    res = invstat.solve("default", plan={"dtr": 4.0, "yaw_left": 2.0})
    np.testing.assert_allclose(np.asarray(f(p)).ravel(), res.x, rtol=1e-12)
