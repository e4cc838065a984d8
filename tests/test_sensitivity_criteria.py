"""Sensitivities of every optimisation criterion against central differences of full re-solves,
the nlpsol/KKT agreement, one-sided derivatives at a degenerate bound, and ties."""

from __future__ import annotations

import json

import numpy as np
import pytest
from problems import hinge_dict, vertical_muscle

import invstat
from invstat.cli.app import main

MPR = "muscles.medial_pterygoid_right"
SMR = "muscles.superficial_masseter_right"
BITE = "loads.bite_right_first_molar"
PARAMS = ["dtr", "drot", "pitch_right", f"{MPR}.insertion.y", f"{BITE}.magnitude",
          f"{SMR}.pcsa"]
POINTS = [{}, {"dtr": 4.0, "drot": -2.0}]

# Central differences of re-solves, step H = 1e-2 (mm, deg, N, cm^2). Truncation error
# h^2 |F'''| / 6 is ~1e-5 N/unit here; the other error is the re-solves' own accuracy delta over
# 2h. Closed forms, strictly convex QPs (Clarabel) and Ipopt (tol 1e-12) reproduce forces to
# ~1e-10 relative: measured max |J - FD| / (1 + |FD|) = 4.6e-6, tolerance 2e-5. Linear and
# reaction-only objectives (min_force, min_max_activation, min_joint_reaction, weighted) go
# through an LP/QP whose forces are pinned only by active constraints or a tie-break stage
# with slack tolerances.FACE_RTOL = 1e-9 of the objective, so the re-solves carry ~1e-7
# relative noise: measured max 5e-4, tolerance 2e-3. An error in the derivative itself (a
# wrong active set, a missed term) is O(1) relative and fails both. Friction cones (SOC) are
# solved to ~3e-7 relative stationarity only; that offset drifts smoothly with p and biases the
# differences by ~1e-3 relative at any step (differences of KKT-polished re-solves agree with
# the derivative to 1e-5): measured 2.7e-3, tolerance 6e-3.
H = 1e-2
SMOOTH, ROUGH, CONE = 2e-5, 2e-3, 6e-3
CASES = [
    ("min_energy", {}, SMOOTH),
    ("min_force_squared", {}, SMOOTH),
    ("min_force_squared", {"upper_bounds": True}, SMOOTH),
    ("polynomial", {"upper_bounds": True}, SMOOTH),
    ("polynomial", {"p": 3}, SMOOTH),
    ("min_stress_cubed", {}, SMOOTH),
    ("min_max_activation", {}, ROUGH),
    ("min_joint_reaction", {}, ROUGH),
    ("weighted", {}, ROUGH),
    ("min_force", {}, ROUGH),
    ("min_joint_reaction", {"friction": 0.2}, CONE),
]


@pytest.fixture(scope="module")
def default():
    return invstat.load_model("default")


def _fd(model, crit, opts, plan, name, h=H):
    if name in invstat.PLAN_KEYS:
        up = invstat.solve(model, crit, plan={**plan, name: plan.get(name, 0.0) + h},
                           options=opts)
        dn = invstat.solve(model, crit, plan={**plan, name: plan.get(name, 0.0) - h},
                           options=opts)
    else:
        v = model.parameters()[name]
        up = invstat.solve(model, crit, plan=plan, params={name: v + h}, options=opts)
        dn = invstat.solve(model, crit, plan=plan, params={name: v - h}, options=opts)
    return ((up.x - dn.x) / (2 * h),
            (np.asarray(up.reactions) - np.asarray(dn.reactions)).ravel() / (2 * h))


@pytest.mark.parametrize("crit,opts,rtol", CASES, ids=lambda v: str(v))
@pytest.mark.parametrize("plan", POINTS, ids=["nominal", "dtr4_drot-2"])
def test_jacobian_matches_central_differences(default, crit, opts, rtol, plan):
    s = invstat.sensitivity(default, crit, plan=plan, params=PARAMS, options=opts)
    assert s.criterion == crit
    ref = invstat.solve(default, crit, plan=plan, options=opts)
    np.testing.assert_allclose(s.forces, ref.x, atol=1e-9)
    checked = 0
    for j, name in enumerate(PARAMS):
        col = s.jacobian[:, j]
        if np.isnan(col).all():  # a parameter that splits a tie: no derivative (tested below)
            assert crit == "min_force" and name == "pitch_right"
            continue
        dF, dR = _fd(default, crit, opts, plan, name)
        np.testing.assert_array_less(np.abs(col - dF), rtol * (1 + np.abs(dF)),
                                     err_msg=f"{crit} {opts} d/d{name}")
        np.testing.assert_array_less(np.abs(s.reaction_jacobian[:, j] - dR),
                                     rtol * (1 + np.abs(dR)), err_msg=f"reactions d/d{name}")
        checked += 1
    assert checked >= len(PARAMS) - 1
    assert not s.any_one_sided
    if "friction" in opts and not plan:  # cones on their boundary (inside them at the other)
        assert any(c.startswith("friction:") for c in s.info["active_constraints"])


@pytest.mark.parametrize("crit,opts", [("min_stress_cubed", {}), ("polynomial", {"p": 3})])
def test_ipopt_criteria_use_nlpsol_and_agree_with_kkt(default, crit, opts):
    # the KKT derivative is the answer (as in jacobian_batch); the parametric sensitivity of
    # casadi's nlpsol is an independent check of it
    s = invstat.sensitivity(default, crit, params=PARAMS, plan={"dtr": 3.0}, options=opts)
    assert s.method == "kkt_active_set"
    assert s.info["nlpsol_vs_kkt"] < 1e-9


def test_active_upper_bound_has_the_bound_derivative(default):
    # polynomial p=2 with bounds: both superficial masseters sit at Fmax = max_stress * pcsa
    s = invstat.sensitivity(default, "polynomial", options={"upper_bounds": True},
                            params=[f"{SMR}.pcsa", f"{SMR}.max_stress"])
    assert "upper_bounds:superficial_masseter_right" in s.info["active_constraints"]
    m = default.muscles["superficial_masseter_right"]
    np.testing.assert_allclose(s.jacobian[0], [m.max_stress, m.pcsa], rtol=1e-9)
    assert s.forces[0] == pytest.approx(m.fmax, rel=1e-8)


def test_hessian_of_an_optimisation_criterion(default):
    params = ["dtr", "drot", f"{MPR}.insertion.y"]
    for crit, opts in (("min_force_squared", {"upper_bounds": True}),
                       ("min_stress_cubed", {})):
        s = invstat.sensitivity(default, crit, params=params, hessian=True, options=opts)
        h = 1e-3
        for k, name in enumerate(params):
            if name in invstat.PLAN_KEYS:
                up = invstat.sensitivity(default, crit, plan={name: h}, params=params,
                                         options=opts)
                dn = invstat.sensitivity(default, crit, plan={name: -h}, params=params,
                                         options=opts)
            else:
                v = default.parameters()[name]
                up = invstat.sensitivity(default, crit, values={name: v + h}, params=params,
                                         options=opts)
                dn = invstat.sensitivity(default, crit, values={name: v - h}, params=params,
                                         options=opts)
            fd = (up.jacobian - dn.jacobian) / (2 * h)
            np.testing.assert_allclose(s.hessian[:, :, k], fd, atol=1e-5, rtol=1e-4,
                                       err_msg=f"{crit} d/d{name}")


def _degenerate_model():
    # muscle "z" pulls straight up through the hinge axis: moment arm 0, so under
    # min_force_squared (F_i proportional to m_i) it sits at F = 0 with a zero multiplier
    ms = [vertical_muscle(30.0, name="a"), vertical_muscle(20.0, x=10.0, name="b"),
          vertical_muscle(0.0, x=-10.0, name="z")]
    return invstat.model_from_dict(hinge_dict(ms, bite_y=60.0, bite=100.0))


def test_one_sided_flag_at_a_degenerate_bound():
    m = _degenerate_model()
    name = "muscles.z.insertion.y"
    s = invstat.sensitivity(m, "min_force_squared", params=[name, "loads.bite.magnitude"])
    # known answer: F_i = M m_i / sum m^2 with M = 6000 N mm, m = (30, 20, 0); moving z's
    # insertion forward by d gives it the moment arm 80 d / sqrt(80^2 + d^2) (dm/dd = 1)
    M, S = 6000.0, 30.0**2 + 20.0**2
    # (the interior-point solver reaches a degenerate bound only to ~sqrt of its tolerance)
    np.testing.assert_allclose(s.forces, [M * 30 / S, M * 20 / S, 0.0], atol=1e-3)
    assert s.one_sided.tolist() == [False, False, True]
    assert s.any_one_sided
    assert s.one_sided_params["z"] == (name,)
    assert np.isnan(s.jacobian[2, 0])  # no number that is wrong on one side
    assert s.jacobian_plus[2, 0] == pytest.approx(M / S, rel=1e-9)  # d > 0: z engages
    assert s.jacobian_minus[2, 0] == pytest.approx(0.0, abs=1e-12)  # d < 0: z stays at 0
    # along the bite magnitude (M = 60 mm x bite) the bound stays put on both sides:
    # two-sided, dF_i/dbite = 60 m_i / sum m^2
    np.testing.assert_allclose(s.jacobian[:, 1], [60 * 30 / S, 60 * 20 / S, 0.0], atol=1e-9)
    # the other muscles' derivatives along `name` are two-sided (z carries no load at d = 0)
    assert np.isfinite(s.jacobian[:2, 0]).all()
    # one-sided finite differences of re-solves agree with each side; h = 0.05 mm because the
    # interior-point solve leaves F_z ~ 5e-4 N of fuzz at d = 0 (error ~ fuzz / h ~ 1e-2)
    # while F_z'' ~ 0 there (truncation h F'' / 2 negligible)
    h = 0.05
    F0 = invstat.solve(m, "min_force_squared").x
    Fp = invstat.solve(m, "min_force_squared", params={name: h}).x
    Fm = invstat.solve(m, "min_force_squared", params={name: -h}).x
    np.testing.assert_allclose((Fp - F0) / h, s.jacobian_plus[:, 0], atol=2e-2)
    np.testing.assert_allclose((F0 - Fm) / h, s.jacobian_minus[:, 0], atol=2e-2)
    # and a two-sided difference would be wrong on both sides (the average of the two)
    assert abs((Fp[2] - Fm[2]) / (2 * h) - s.jacobian_plus[2, 0]) > 1.0
    assert any("degenerate active set" in w for w in s.warnings)
    d = s.to_dict()
    assert d["one_sided"] == {"z": [name]}
    assert d["jacobian"]["z"][name] is None
    assert d["one_sided_jacobian"]["z"][name]["plus"] == pytest.approx(M / S)


def test_one_sided_flag_in_the_cli(tmp_path, capsys):
    path = tmp_path / "degenerate.toml"
    _degenerate_model().save(path)
    code = main(["sensitivity", str(path), "--criterion", "min_force_squared", "--params",
                 "muscles.z.insertion.y", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["one_sided"] == {"z": ["muscles.z.insertion.y"]}
    assert main(["sensitivity", str(path), "-c", "min_force_squared", "--params",
                 "muscles.z.insertion.y", "--out", str(tmp_path / "out")]) == 0
    assert "one-sided" in capsys.readouterr().out
    assert (tmp_path / "out" / "jacobian.png").read_bytes()[:4] == b"\x89PNG"
    saved = json.loads((tmp_path / "out" / "sensitivity.json").read_text())
    assert saved["jacobian"]["z"]["muscles.z.insertion.y"] is None


def test_min_force_tie_is_split_by_an_asymmetric_parameter(default):
    # min_force puts the load on the two superficial masseters (equal moment arms, a tie
    # broken by minimum norm): dtr keeps the tie, pitch_right (a right proximal rotation)
    # splits it, so the solution jumps and has no derivative along it
    s = invstat.sensitivity(default, "min_force", params=["dtr", "pitch_right"])
    assert s.method == "kkt_tie_break"
    assert np.isfinite(s.jacobian[:, 0]).all()
    assert s.jacobian[0, 0] == pytest.approx(s.jacobian[6, 0], rel=1e-9)
    assert np.isnan(s.jacobian[:, 1]).all()
    assert any("breaks the structure of the optimum" in w for w in s.warnings)
    a = invstat.solve(default, "min_force", plan={"pitch_right": 1e-3}).x
    b = invstat.solve(default, "min_force", plan={"pitch_right": -1e-3}).x
    assert abs(a[0] - b[0]) > 10.0  # the load jumps from one side to the other
