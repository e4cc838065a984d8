"""Jaw poses: kinematics of open / glide / gape, the zero pose, posed solves, derivatives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from problems import TABLE1

import invstat
from invstat.statics.pose import GLIDE_PER_DEGREE, POSE_KEYS, on_eminence, pose_geometry

INFRADENTALE = [0.0, -47.96, 41.76]
ANGLE = 40.0


def posable(kind: str = "ball", *, angle_left: float = ANGLE, landmarks: bool = True,
            base: str = "default") -> invstat.Model:
    """The bundled model with eminence angles on both condyles and the infradentale landmark;
    ``kind="eminence"`` makes the condyles eminence supports."""
    d = invstat.load_model(base).to_dict()
    for name, a in (("condyle_right", ANGLE), ("condyle_left", angle_left)):
        s = d["supports"][name]
        if kind == "eminence":
            d["supports"][name] = {"segment": s["segment"], "point": s["point"],
                                   "kind": "eminence", "eminence_angle": a}
        else:
            s["eminence_angle"] = a
    if landmarks:
        d["landmarks"] = {"infradentale": INFRADENTALE}
    return invstat.model_from_dict(d)


def moved(eq, p, x):
    T = eq.pose_transform(p)
    x = np.asarray(x, float)
    return x + (x - T["centre"]) @ (T["R"] - np.eye(3)).T + T["t"]


def test_open_rotates_about_the_intercondylar_axis():
    m = posable()
    eq = invstat.equilibrium(m)
    s0 = eq.numeric(eq.p0)
    cr, cl = s0.support_points
    e = (cl - cr) / np.linalg.norm(cl - cr)
    for angle in (5.0, 17.5, 30.0):
        s = eq.numeric(eq.parameter_vector(pose={"open": angle}))
        # the condyle centres are on the axis: they stay
        np.testing.assert_allclose(s.support_points, s0.support_points, atol=1e-12)
        # every mandibular point keeps its distance from the axis and turns by the angle
        for a, b in zip(s0.insertion, s.insertion, strict=True):
            ra, rb = a - cr - ((a - cr) @ e) * e, b - cr - ((b - cr) @ e) * e
            assert np.linalg.norm(rb) == pytest.approx(np.linalg.norm(ra), rel=1e-12)
            cosang = ra @ rb / (np.linalg.norm(ra) * np.linalg.norm(rb))
            assert math.degrees(math.acos(min(cosang, 1.0))) == pytest.approx(angle, abs=1e-9)
        # positive = opening: the bite point (in front of and below the axis) goes down
        assert s.load_points[0, 2] < s0.load_points[0, 2]
        # the bite direction turns with the mandible
        f0, f1 = s0.load_forces[0], s.load_forces[0]
        assert math.degrees(math.acos(f0 @ f1 / (f0 @ f0))) == pytest.approx(angle, abs=1e-9)


def test_open_axis_from_condyle_landmarks():
    d = posable().to_dict()
    d["supports"]["bite_stop"] = {"segment": "distal", "point": [0.0, -20.4, 47.0],
                                  "directions": [[0.0, 0.0, 1.0]], "unilateral": True}
    d["landmarks"].update(condyle_centre_right=[-51.78, 31.45, 79.64],
                          condyle_centre_left=[51.78, 31.45, 79.64])
    m = invstat.model_from_dict(d)
    assert pose_geometry(m).condyles[0] == "landmarks"
    eq = invstat.equilibrium(m)
    s = eq.numeric(eq.parameter_vector(pose={"open": 12.0}))
    np.testing.assert_allclose(s.support_points[:2], [[-51.78, 31.45, 79.64],
                                                      [51.78, 31.45, 79.64]], atol=1e-12)


@pytest.mark.parametrize("kind", ["ball", "eminence"])
def test_glide_moves_along_the_eminence_path(kind):
    m = posable(kind)
    eq = invstat.equilibrium(m)
    g = np.array([0.0, -math.cos(math.radians(ANGLE)), -math.sin(math.radians(ANGLE))])
    s0 = eq.numeric(eq.p0)
    for glide in (2.0, 7.5):
        s = eq.numeric(eq.parameter_vector(pose={"glide": glide}))
        np.testing.assert_allclose(s.support_points - s0.support_points,
                                   np.tile(glide * g, (2, 1)), atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(s.support_points - s0.support_points, axis=1),
                                   glide, rtol=1e-13)
        np.testing.assert_allclose(s.insertion - s0.insertion, np.tile(glide * g, (12, 1)),
                                   atol=1e-12)
        np.testing.assert_array_equal(s.origin, s0.origin)  # the skull does not move
    # rotation first, then the glide: the condyles still end on the path
    s = eq.numeric(eq.parameter_vector(pose={"open": 20.0, "glide": 5.0}))
    np.testing.assert_allclose(s.support_points - s0.support_points, np.tile(5.0 * g, (2, 1)),
                               atol=1e-12)


def test_glide_path_is_the_mean_of_two_different_sides():
    m = posable(angle_left=30.0)
    g = pose_geometry(m).path
    gr = np.array([0, -math.cos(math.radians(40)), -math.sin(math.radians(40))])
    gl = np.array([0, -math.cos(math.radians(30)), -math.sin(math.radians(30))])
    np.testing.assert_allclose(g, (gr + gl) / np.linalg.norm(gr + gl), atol=1e-15)


@pytest.mark.parametrize("plan", [{}, {"dtr": 5.0, "pitch_right": 2.0}])
def test_gape_is_the_incisal_opening(plan):
    m = posable()
    eq = invstat.equilibrium(m)
    p_closed = eq.parameter_vector(plan)
    # infradentale moves with the distal segment under the plan, then with the pose
    x0 = moved(eq, p_closed, np.asarray(INFRADENTALE) + (5.0 * np.array([0, -1.0, 0])
                                                        if plan else 0.0))
    for gape in (0.5, 10.0, 23.7, 40.0, 50.0):
        p = eq.parameter_vector(plan, pose={"gape": gape})
        x = moved(eq, p, x0)
        assert np.linalg.norm(x - x0) == pytest.approx(gape, abs=1e-9)
        T = eq.pose_transform(p)
        assert T["glide_mm"] == pytest.approx(GLIDE_PER_DEGREE * T["open_deg"], rel=1e-13)
        # the same pose written as open and glide
        q = eq.parameter_vector(plan, pose={"open": T["open_deg"], "glide": T["glide_mm"]})
        np.testing.assert_allclose(eq.numeric(q).insertion, eq.numeric(p).insertion,
                                   atol=1e-11)


def test_gape_coupling_from_the_model_file():
    d = posable().to_dict()
    d["pose"] = {"glide_per_degree": 0.25, "max_gape": 60.0}
    eq = invstat.equilibrium(invstat.model_from_dict(d))
    T = eq.pose_transform(eq.parameter_vector(pose={"gape": 55.0}))
    assert T["glide_mm"] == pytest.approx(0.25 * T["open_deg"], rel=1e-13)


def test_zero_pose_is_todays_model_exactly():
    """open = glide = gape = 0 with fixed balls: the unposed statics and answers."""
    m = posable()
    eq = invstat.equilibrium(m)
    zero = eq.parameter_vector(pose=dict.fromkeys(POSE_KEYS, 0.0))
    np.testing.assert_array_equal(zero, eq.p0)
    s = eq.numeric(zero)
    T = eq.pose_transform(zero)
    np.testing.assert_array_equal(T["R"], np.eye(3))
    np.testing.assert_array_equal(T["t"], np.zeros(3))
    np.testing.assert_array_equal(s.insertion, [mu.insertion for mu in m.muscles.values()])
    np.testing.assert_array_equal(s.support_points, [sp.point for sp in m.supports.values()])
    np.testing.assert_array_equal(s.load_forces, [ld.force for ld in m.loads.values()])
    # wrenches against a plain numpy construction from the file's numbers
    c0, L = m.midline_point(), eq.L
    u = np.array([np.subtract(mu.origin, mu.insertion) / mu.line_length
                  for mu in m.muscles.values()])
    A_F = np.vstack([u.T, np.cross(np.array([mu.insertion for mu in m.muscles.values()]) - c0,
                                   u).T / L])
    np.testing.assert_allclose(s.A_F, A_F, rtol=0, atol=1e-14)
    # the answers: Table 1 of the paper under spring (the calibration targets) to 1e-12
    res = invstat.solve(m, "spring", pose={"open": 0.0, "glide": 0.0})
    for name, f in res.muscle_forces.items():
        base, side = name.rsplit("_", 1)
        target = TABLE1[base][0 if side == "right" else 1]
        assert f == pytest.approx(target, rel=1e-12)
    for crit in invstat.available_criteria():
        a = invstat.solve(m, crit)
        b = invstat.solve(m, crit, pose={"open": 0.0, "glide": 0.0, "gape": 0.0})
        np.testing.assert_array_equal(b.x, a.x)
        np.testing.assert_array_equal(b.reactions, a.reactions)


def _written_out(eq, p) -> invstat.Model:
    """The model with every point already moved by the plan and pose of ``p``."""
    s = eq.numeric(p)
    d = eq.model.to_dict()
    for i, name in enumerate(eq.model.muscles):
        d["muscles"][name]["insertion"] = s.insertion[i].tolist()
    for i, name in enumerate(eq.model.supports):
        d["supports"][name]["point"] = s.support_points[i].tolist()
    for i, name in enumerate(eq.model.loads):
        f = s.load_forces[i]
        d["loads"][name]["point"] = s.load_points[i].tolist()
        d["loads"][name]["direction"] = (f / np.linalg.norm(f)).tolist()
    d.pop("landmarks", None)
    return invstat.model_from_dict(d)


@pytest.mark.parametrize("kind", ["ball", "eminence"])
def test_posed_solve_equals_the_written_out_model(kind):
    # the 12 closers cannot hold a gliding mandible: eminence supports need the 24 muscles
    m = posable() if kind == "ball" else on_eminence(invstat.load_model("dynjaw24"))
    eq = invstat.equilibrium(m)
    for pose in ({"gape": 18.0}, {"open": 8.0, "glide": 3.0}):
        p = eq.parameter_vector(pose=pose)
        w = _written_out(eq, p)
        for crit in invstat.available_criteria():
            # on the eminence the muscles can balance the bite with zero joint reactions: a
            # degenerate QP on which Clarabel stops far from the optimum (KKT residual 0.4);
            # Ipopt finds it
            opts = ({"backend": "ipopt"} if kind == "eminence" and crit == "min_joint_reaction"
                    else {})
            a = invstat.solve(m, crit, pose=pose, options=opts)
            b = invstat.solve(w, crit, options=opts)
            solved = ("optimal", "optimal_inaccurate")
            assert (a.status in solved) == (b.status in solved), (crit, a.status, b.status)
            if kind == "ball":
                assert a.status == "optimal", (crit, a.message)
            elif crit != "min_energy":  # the 12 springs alone cannot hold the glide at 18 mm
                assert a.status in solved, (crit, a.message)
            if a.status not in solved:
                continue
            scale = max(float(np.max(np.abs(b.x))), 1.0)
            np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-8 * scale, err_msg=crit)
            # (the mediolateral guides of the two eminence supports share one reaction,
            # reported split equally in both)
            np.testing.assert_allclose(a.reactions, b.reactions, rtol=0, atol=1e-8 * scale,
                                       err_msg=crit)
            assert dict(a.pose)["gape"] == pose.get("gape", 0.0)


@pytest.mark.parametrize(("crit", "pose", "kind"), [
    ("spring", {"gape": 20.0}, "ball"), ("spring", {"open": 10.0, "glide": 3.0}, "ball"),
    ("min_max_activation", {"gape": 25.0}, "ball"),
    ("min_stress_cubed", {"open": 6.0, "glide": 2.0}, "ball"),
    ("min_force_squared", {"gape": 20.0}, "eminence"),
])
def test_pose_jacobians_against_central_differences(crit, pose, kind):
    # on the eminence: the 24 muscles (the closers alone cannot hold the glide)
    m = posable() if kind == "ball" else on_eminence(invstat.load_model("dynjaw24"))
    keys = ["open", "glide", "gape"]
    s = invstat.sensitivity(m, crit, params=keys, pose=pose)
    h = {"open": 1e-3, "glide": 1e-3, "gape": 1e-3}
    for j, k in enumerate(keys):
        up, down = dict(pose), dict(pose)
        up[k] = up.get(k, 0.0) + h[k]
        down[k] = down.get(k, 0.0) - h[k]
        if down[k] < 0:  # gape >= 0: at a zero gape the derivative is one-sided
            continue
        fd = (invstat.solve(m, crit, pose=up).x - invstat.solve(m, crit, pose=down).x) / (2 * h[k])
        scale = np.maximum(np.abs(fd), 1.0)
        assert np.max(np.abs(s.jacobian[:, j] - fd) / scale) < 2e-5, (k, s.jacobian[:, j], fd)


def test_pose_keys_as_batch_columns():
    import pandas as pd

    m = posable()
    cases = pd.DataFrame({"gape": [5.0, 20.0, 35.0]})
    F, J = invstat.jacobian_batch(m, "spring", cases, wrt=["gape", "open"])
    for i, g in enumerate(cases["gape"]):
        one = invstat.sensitivity(m, "spring", params=["gape", "open"], pose={"gape": g})
        np.testing.assert_allclose(F.iloc[i].to_numpy(), one.forces, rtol=1e-12)
        np.testing.assert_allclose(J.iloc[i].to_numpy().reshape(12, 2), one.jacobian,
                                   rtol=1e-10, atol=1e-12)
    F2 = invstat.solve_batch(m, "min_force", cases, pose={"glide": 1.0})
    r = invstat.solve(m, "min_force", pose={"gape": 20.0, "glide": 1.0})
    np.testing.assert_allclose(F2.iloc[1].to_numpy(), r.x, rtol=1e-9, atol=1e-9)


# -- bad input: exit 2 with a message naming the key ---------------------------------------------
def _cli(argv, capsys):
    from invstat.cli.app import main

    code = main(argv)
    return code, capsys.readouterr()


@pytest.mark.parametrize(("model", "pose", "pattern"), [
    ("dynjaw", "glide=2", r"pose key 'glide' needs eminence data \(eminence_angle"),
    ("NOLANDMARKS", "gape=10", r"pose key 'gape' needs the landmark infradentale"),
    ("dynjaw24", "gape=55", r"pose key 'gape' = 55 mm is past the maximum 50 mm"),
    ("dynjaw24", "gape=-1", r"pose key 'gape' must be >= 0, got -1"),
    ("dynjaw24", "open=nan", r"pose key 'open' must be finite"),
    ("dynjaw24", "gape=inf", r"pose key 'gape' must be finite"),
    ("dynjaw24", "yaw=3", r"unknown pose key 'yaw'; valid keys are open, glide, gape"),
    ("dynjaw24", "open=wide", r"--pose open: expected a number"),
])
def test_bad_pose_exits_2_naming_it(model, pose, pattern, capsys, tmp_path):
    import re

    if model == "NOLANDMARKS":
        d = invstat.load_model("dynjaw24").to_dict()
        d.pop("landmarks")
        model = str(tmp_path / "m.toml")
        invstat.model_from_dict(d).save(model)
    for argv in (["solve", model], ["compare", model, "--no-files"],
                 ["sensitivity", model, "--params", "dtr"], ["capacity", model],
                 ["sweep", model, "--grid", "dtr=0,1"],
                 ["show", model, "--out", str(tmp_path / "f.png")],
                 ["mesh", model]):
        code, out = _cli([*argv, "--pose", pose], capsys)
        assert code == 2, (argv, out.err)
        assert re.search(pattern, out.err), (argv, out.err)
        assert out.out == ""
    key, value = pose.split("=")
    if value != "wide":
        with pytest.raises(invstat.PoseError, match=pattern):
            invstat.solve(model, "min_force", pose={key: float(value)})


def test_bad_pose_in_a_grid_or_batch(capsys):
    import pandas as pd

    code, out = _cli(["sweep", "dynjaw24", "--grid", "gape=0:60:20"], capsys)
    assert code == 2 and "pose key 'gape' = 60 mm is past the maximum" in out.err
    code, out = _cli(["sweep", "dynjaw", "--grid", "glide=0,1"], capsys)
    assert code == 2 and "pose key 'glide' needs eminence data" in out.err
    with pytest.raises(invstat.PoseError, match="'gape' must be >= 0, got"):
        invstat.solve_batch("dynjaw24", "spring", pd.DataFrame({"gape": [1.0, -2.0]}))
    with pytest.raises(invstat.PlanError, match="'open' needs two condyles"):
        d = invstat.load_model("dynjaw24").to_dict()
        d["supports"]["bite_stop"] = {"segment": "distal", "point": [0.0, -20.4, 47.0]}
        d["landmarks"].pop("condyle_centre_right")
        invstat.sensitivity(invstat.model_from_dict(d), "spring", params=["open"])


def test_eminence_guides_share_one_reaction_split_equally():
    m = on_eminence(invstat.load_model("dynjaw24"))
    eq = invstat.equilibrium(m)
    assert eq.column_shares == {("condyle_right", 1): ["condyle_right", "condyle_left"]}
    assert eq.n_reactions == 3 and eq.k == 3  # two normals + one guide; rotation, glide, swing
    for crit in ("min_max_activation", "min_joint_reaction", "spring"):
        r = invstat.solve(m, crit, pose={"gape": 20.0})
        R = r.reactions
        assert R[0, 0] == pytest.approx(R[1, 0], rel=1e-12)  # the mediolateral split: equal
        for ld in r.condylar_loads.values():
            assert ld.split == "minimum_norm" and not ld.determinate
            assert ld.compressive_determinate and ld.compressive >= -1e-9
        assert "split equally" in r.indeterminate
