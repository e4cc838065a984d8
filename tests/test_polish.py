"""The active-set polish of inaccurate optima (invstat.problem.kkt.polish) and the uniqueness test
that decides the minimum-norm tie-break (invstat.problem.uniqueness.may_be_nonunique)."""

from __future__ import annotations

import numpy as np
import pytest
from problems import hinge_dict, several_model, vertical_muscle

import invstat
from invstat import tolerances as tol
from invstat.problem import kkt, uniqueness


def _exact(model, name, **options):
    """(compiled problem, formulation, its functions, p, the backend's solution) of a
    criterion."""
    crit = invstat.make_criterion(name, **options)
    eq = invstat.equilibrium(model)
    cp = invstat.compile_problem(crit, eq)
    p = eq.p0
    return cp, cp.form, cp.functions, p, cp.backend_problem.solve(p)


@pytest.mark.parametrize("name", ["min_force_squared", "min_stress_cubed", "min_energy",
                                  "polynomial"])
def test_polish_recovers_the_optimum_from_a_perturbed_point(name):
    model = several_model()
    cp, form, fns, p, sol = _exact(model, name)
    x = sol.x
    rng = np.random.default_rng(3)
    x0 = x + 1e-6 * np.max(np.abs(x)) * rng.standard_normal(x.size)
    out = kkt.polish(form, fns, p, x0)
    assert out is not None
    np.testing.assert_allclose(out.x, x, rtol=1e-8, atol=1e-8 * np.max(np.abs(x)))
    assert out.kkt_residual < tol.POLISH_KKT_RTOL
    # equilibrium exact (G F = h with the reactions eliminated)
    assert cp.balance(p, out.x) < 1e-13
    # the polish's multipliers are the backend's (one convention, by constraint block)
    np.testing.assert_allclose(out.multipliers, sol.multipliers, rtol=1e-6,
                               atol=1e-6 * np.max(np.abs(sol.multipliers)))


def test_polish_corrects_a_wrong_active_guess():
    # m1 has a tiny moment arm: its min_force_squared force is ~1e-5 of the others, below
    # POLISH_ACTIVE_RTOL, so it is first guessed at its bound; its negative multiplier drops it
    model = invstat.model_from_dict(hinge_dict([vertical_muscle(30.0), vertical_muscle(3e-4),
                                                vertical_muscle(20.0)]))
    _, form, fns, p, sol = _exact(model, "min_force_squared")
    x = sol.x
    assert 0 < x[1] < tol.POLISH_ACTIVE_RTOL * np.max(x)
    out = kkt.polish(form, fns, p, x * (1 + 1e-7))
    assert out is not None and out.active == []
    arms = np.array([30.0, 3e-4, 20.0])  # F_i = h m_i / sum m^2 (hinge, equal Fmax)
    np.testing.assert_allclose(out.x, 100.0 * 60.0 * arms / np.sum(arms ** 2), rtol=1e-12)


def test_polish_sets_an_active_bound_exactly():
    # m1 pulls the wrong way (negative arm): at the optimum F_m1 = 0 with a positive multiplier
    model = invstat.model_from_dict(hinge_dict([vertical_muscle(30.0), vertical_muscle(-10.0)]))
    _, form, fns, p, sol = _exact(model, "min_force_squared")
    out = kkt.polish(form, fns, p, sol.x + np.array([1e-7, 3e-6]))
    assert out is not None and out.active == ["tension:m1"]
    assert abs(out.x[1]) < 1e-13  # the reported force is then clipped to exactly 0
    assert out.x[0] == pytest.approx(100.0 * 60.0 / 30.0, rel=1e-14)
    # its multiplier: d(sum F^2)/dF_m1 - y_eq G_m1 = -y_eq * (-10 / 100) > 0
    y = form.split_multipliers(out.multipliers)
    assert y["tension"][1] > 0 and y["tension"][0] == 0.0


def test_polish_declines_a_non_unique_optimum():
    # two identical muscles under min_force: every split of the force is optimal (singular KKT)
    model = invstat.model_from_dict(hinge_dict([vertical_muscle(30.0), vertical_muscle(30.0)]))
    _, form, fns, p, sol = _exact(model, "min_force")
    assert kkt.polish(form, fns, p, sol.x) is None
    assert uniqueness.may_be_nonunique(form, fns, p, sol.x, sol.multipliers)


def test_polish_declines_cones():
    model = several_model()
    _, form, fns, p, sol = _exact(model, "min_force_squared", friction=0.5)
    assert kkt.polish(form, fns, p, sol.x) is None


def test_uniqueness_uses_the_equalities():
    # min_joint_reaction: no force term in the objective, but three independent lines of action
    # pin F (unique); the default model's 12 muscles leave a null space in F along the
    # equalities and the Hessian, which the strongly active tension bounds close (unique
    # without a tie-break stage; with the equalities alone the stage would run and find
    # narrow force ranges)
    model = invstat.model_from_dict(hinge_dict([vertical_muscle(30.0), vertical_muscle(10.0),
                                                vertical_muscle(20.0, x=5.0)]))
    _, form, fns, p, sol = _exact(model, "min_joint_reaction")
    x = sol.x
    H = np.asarray(fns.H(x, p), float)
    assert np.linalg.matrix_rank(H) < form.nx  # the Hessian alone would suggest a tie
    assert not uniqueness.may_be_nonunique(form, fns, p, x, sol.multipliers)
    res = invstat.solve(model, "min_joint_reaction")
    assert res.status == "optimal" and res.tie_break is None
    cp, form, fns, p, sol = _exact(invstat.load_model("default"), "min_joint_reaction")
    unknown = np.full_like(sol.multipliers, np.nan)  # the equalities and Hessian only
    assert uniqueness.may_be_nonunique(form, fns, p, sol.x, unknown)
    assert not uniqueness.may_be_nonunique(form, fns, p, sol.x, sol.multipliers)
    _, lo, hi = cp.tie_break_stage.solve(p, sol.x, sol.fun)
    assert np.nanmax(hi - lo) < tol.NONUNIQUE_RTOL * np.max(sol.x)  # narrow: unique indeed
    default = invstat.solve("default", "min_joint_reaction")
    assert default.tie_break is None and not default.nonunique


# -- batch path (invstat/batch.py, owned elsewhere): matching changes still to make ------------
def _batch_vs_one(data, name):
    from invstat.batch.batch import solve_batch

    model = invstat.model_from_dict(data)
    key = "loads.bite.magnitude"
    X = np.array([[10.0], [50.0], [300.0]])
    forces = solve_batch(model, name, X, keys=[key])
    for i, v in enumerate(X[:, 0]):
        r = invstat.solve(model, name, params={key: v})
        np.testing.assert_allclose(forces.iloc[i].to_numpy(), r.x, rtol=1e-10,
                                   atol=1e-10 * np.max(np.abs(r.x)))


def test_batch_uniqueness_test_matches_solve():
    model = hinge_dict([vertical_muscle(30.0), vertical_muscle(10.0),
                        vertical_muscle(20.0, x=5.0)])
    _batch_vs_one(model, "min_joint_reaction")


def test_batch_min_stress_cubed_zero_arm_matches_solve():
    from test_criteria_regressions import ZERO_ARM_SC

    _batch_vs_one(ZERO_ARM_SC, "min_stress_cubed")
