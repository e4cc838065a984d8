"""Bites and the bite-force capacity LP, against an independent scipy linprog."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import linprog

import invstat
from invstat.cli.app import main
from invstat.problem.capacity import solve_capacity
from invstat.statics.bite import make_bite, occlusal_direction, with_bite
from invstat.statics.pose import on_eminence


def generated_model(seed: int, kind: str) -> invstat.Model:
    """dynjaw24 with every attachment moved up to 3 mm and every PCSA scaled by 0.7-1.3."""
    rng = np.random.default_rng(seed)
    m = invstat.load_model("dynjaw24")
    values = {}
    for name, mu in m.muscles.items():
        for field, x in (("origin", mu.origin), ("insertion", mu.insertion)):
            for a, v in zip("xyz", x, strict=True):
                values[f"muscles.{name}.{field}.{a}"] = v + rng.uniform(-3, 3)
        values[f"muscles.{name}.pcsa"] = mu.pcsa * rng.uniform(0.7, 1.3)
    m = m.with_parameters(values)
    return on_eminence(m) if kind == "eminence" else m


def linprog_capacity(eq, p, force_length: bool) -> float:
    """The same programme written independently for scipy's HiGHS."""
    s = eq.numeric(p)
    n, m = eq.n_muscles, eq.n_reactions
    pushes = [eq.model.supports[name].pushes_only[d] for name, d in eq.support_columns]
    fmax = s.fmax_active if force_length else s.fmax
    bounds = ([(0.0, f) for f in fmax] + [(0.0, None) if u else (None, None) for u in pushes]
              + [(0.0, None)])
    A = np.hstack([s.A_F, s.A_R, s.w[:, None]])
    lp = linprog(np.r_[np.zeros(n + m), -1.0], A_eq=A, b_eq=np.zeros(6), bounds=bounds,
                 method="highs", options={"primal_feasibility_tolerance": 1e-10,
                                          "dual_feasibility_tolerance": 1e-10})
    assert lp.status == 0, lp.message
    return -lp.fun


CASES = [(seed, kind, bite) for seed, kind in ((1, "ball"), (2, "eminence"), (3, "eminence"))
         for bite in ("incisal", "bilateral_molar", "molar_left")]


@pytest.mark.parametrize(("seed", "kind", "bite"), CASES)
def test_capacity_equals_linprog(seed, kind, bite):
    rng = np.random.default_rng(100 + seed)
    m0 = generated_model(seed, kind)
    eq = invstat.equilibrium(with_bite(m0, make_bite(m0, bite), 1.0))
    poses = [{}, {"gape": float(rng.uniform(5, 45))},
             {"open": float(rng.uniform(2, 25)), "glide": float(rng.uniform(0, 8))}]
    for pose in poses:
        for force_length in (False, True):
            p = eq.parameter_vector(pose=pose)
            cap = solve_capacity(eq, p, force_length=force_length)
            ref = linprog_capacity(eq, p, force_length)
            assert cap.status == "optimal"
            assert cap.magnitude == pytest.approx(ref, rel=1e-7), (pose, force_length)
            # the forces at the capacity hold the bite at the capacity, within their limits
            res = cap.result
            assert res.residual < 1e-8
            assert np.all(res.x <= cap.fmax * (1 + 1e-9)) and np.all(res.x >= 0)
            assert np.linalg.norm(res.load_vectors.sum(axis=0)) == pytest.approx(
                cap.magnitude, rel=1e-12)


def test_capacity_of_a_hinge_in_closed_form():
    """Two balls: the capacity is sum(Fmax_i m_i, m_i > 0) / m_bite about the axis."""
    m0 = invstat.load_model("dynjaw24")
    eq = invstat.equilibrium(with_bite(m0, make_bite(m0, "incisal"), 1.0))
    for pose in ({}, {"gape": 30.0}):
        p = eq.parameter_vector(pose=pose)
        s = eq.numeric(p)
        arms = s.G[0]  # moment arms / L about the hinge (muscles), bite: h
        expect = float(np.sum(s.fmax[arms > 0] * arms[arms > 0]) / s.h[0])
        cap = solve_capacity(eq, p)
        assert cap.magnitude == pytest.approx(expect, rel=1e-9)
        assert set(cap.limiting) == {n for n, a in zip(m0.muscles, arms, strict=True) if a > 0}


def test_bites():
    m = invstat.load_model("dynjaw24")
    up = -occlusal_direction(m)
    np.testing.assert_allclose(up, [0.0, -0.187, 0.982], atol=2e-3)  # the dynjaw occlusal plane
    b = make_bite(m, "bilateral_molar")
    assert b.points == (m.landmarks["first_molar_right"], m.landmarks["first_molar_left"])
    np.testing.assert_allclose(b.weights, [0.5, 0.5])
    bolus = make_bite(m, "first_molar_right+infradentale", direction=[0, 0, -2])
    assert bolus.direction == (0.0, 0.0, -1.0) and bolus.segments == ("distal", "distal")
    load = make_bite(m, "bite_right_first_molar")
    assert load.direction == m.loads["bite_right_first_molar"].direction
    wb = with_bite(m, b, 300.0)
    assert [ld.magnitude for ld in wb.loads.values()] == [150.0, 150.0]
    # a bilateral bite under the default spring: the same total as one 300 N load halfway
    mid = make_bite(m, [0.0, -20.4, 47.0])
    a = invstat.solve(wb, "spring")
    c = invstat.solve(with_bite(m, mid, 300.0), "spring")
    np.testing.assert_allclose(a.x, c.x, rtol=1e-10)
    with pytest.raises(invstat.PlanError, match="'nose' is not a landmark or load"):
        make_bite(m, "nose")
    bare = invstat.load_model("dynjaw").to_dict()
    bare.pop("landmarks")
    with pytest.raises(invstat.PlanError, match="needs the landmark"):
        make_bite(invstat.model_from_dict(bare), "incisal")


def test_the_bite_turns_with_the_pose():
    m0 = invstat.load_model("dynjaw24")
    eq = invstat.equilibrium(with_bite(m0, make_bite(m0, "incisal"), 1.0))
    f0 = eq.numeric(eq.p0).load_forces[0]
    p = eq.parameter_vector(pose={"open": 20.0})
    f1 = eq.numeric(p).load_forces[0]
    assert np.degrees(np.arccos(f0 @ f1)) == pytest.approx(20.0, abs=1e-9)
    np.testing.assert_allclose(eq.numeric(p).load_points[0],
                               eq.move_points(p, "distal", [m0.landmarks["infradentale"]])[0])


def test_capacity_verb_and_cli(capsys):
    cap = invstat.capacity("dynjaw24", "incisal", pose={"gape": 20.0}, force_length=True)
    assert cap.status == "optimal" and 0 < cap.magnitude < 448.3
    assert main(["capacity", "dynjaw24", "--bite", "incisal", "--pose", "gape=20",
                 "--force-length", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["magnitude"] == pytest.approx(cap.magnitude, rel=1e-12)
    assert out["at_capacity"]["pose"]["gape"] == 20.0
