"""Solver failure is never silent; results above the residual tolerance are never "optimal"."""

from __future__ import annotations

import casadi
import numpy as np
import pytest
from problems import several_model

import invstat
from invstat import Criterion, SolverError, result_from_forces
from invstat import tolerances as tol


def exact(model):
    eq = invstat.equilibrium(model)
    p = eq.parameter_vector()
    return eq, p, invstat.solve(model, "spring").x


def test_exact_forces_stay_optimal():
    eq, p, F = exact(several_model())
    res = result_from_forces(eq, p, F, criterion="test")
    assert res.status == "optimal" and res.success
    assert res.residual < tol.EQUILIBRIUM_RTOL


@pytest.mark.parametrize("rel", [1e-6, 1e-3, 0.5])
def test_residual_above_tolerance_is_downgraded(rel):
    eq, p, F = exact(several_model())
    res = result_from_forces(eq, p, F * (1 + rel), criterion="test", message="solved")
    assert res.status == "optimal_inaccurate"
    assert not res.success
    assert res.residual > tol.EQUILIBRIUM_RTOL
    assert res.message.startswith("solved The equilibrium residual")
    assert f"{res.residual:.2e}" in res.message
    assert "exceeds the tolerance 1e-08; do not report these forces as exact" in res.message
    assert res.to_dict()["status"] == "optimal_inaccurate"


def test_just_below_tolerance_is_optimal():
    eq, p, F = exact(several_model())
    res = result_from_forces(eq, p, F * (1 + 1e-11), criterion="test")
    assert res.residual < tol.EQUILIBRIUM_RTOL
    assert res.status == "optimal"


def test_non_finite_forces_are_a_solver_error():
    eq, p, F = exact(several_model())
    bad = F.copy()
    bad[2] = np.nan
    res = result_from_forces(eq, p, bad, criterion="test")
    assert res.status == "solver_error"
    assert "non-finite forces for c" in res.message
    assert np.isnan(res.residual)
    assert res.to_dict()["residual"] is None


@pytest.mark.parametrize("status", ["infeasible", "iteration_limit", "solver_error"])
def test_failure_statuses_are_kept(status):
    eq, p, F = exact(several_model())
    res = result_from_forces(eq, p, F, criterion="test", status=status, message="why")
    assert res.status == status and res.message == "why" and not res.success


class Sloppy(Criterion):
    """A plug-in whose "optimal" forces are 1% off equilibrium."""

    name = "test_sloppy"
    description = "spring forces times 1.01 (test only)"

    def solve(self, eq, p):
        F = invstat.make_criterion("spring").solve(eq, p).x
        return result_from_forces(eq, p, 1.01 * F, criterion=self.name, solver="sloppy")


def test_plugin_claiming_optimal_is_downgraded_through_solve():
    res = invstat.solve(several_model(), Sloppy())
    assert res.status == "optimal_inaccurate"
    # the reactions absorb everything but the hinge moment: 1% of the bite moment
    # (100 N x 60 mm) over L = 100 mm, relative to the 100 N load
    assert res.residual == pytest.approx(0.01 * 100.0 * 60.0 / 100.0 / 100.0, rel=1e-9)
    assert "exceeds the tolerance" in res.message


def test_finite_spring_non_convergence_raises(monkeypatch):
    real = casadi.nlpsol

    def one_iteration(name, solver, problem, opts):
        return real(name, solver, problem, {**opts, "ipopt.max_iter": 1})

    monkeypatch.setattr(casadi, "nlpsol", one_iteration)
    with pytest.raises(SolverError, match=r"finite-rotation spring: Ipopt did not converge "
                       r"\(Maximum_Iterations_Exceeded\)"):
        invstat.solve("default", "spring", options={"finite": True})


def test_finite_spring_converges_normally():
    res = invstat.solve("default", "spring", options={"finite": True})
    assert res.status == "optimal" and res.residual < tol.EQUILIBRIUM_RTOL


@pytest.fixture
def fresh_problems():
    """Backend options are read when a problem is compiled: start and end with no compiled
    problem, so a patched option neither misses nor outlives the test."""
    invstat.problem.clear_cache()
    yield
    invstat.problem.clear_cache()


def test_clarabel_iteration_limit_is_reported(monkeypatch, fresh_problems):
    """An optimisation criterion whose conic solver hits its iteration limit (also on the
    rescaled retry) reports ``iteration_limit`` with no forces, never an answer."""
    from invstat.problem import backends

    monkeypatch.setitem(backends.CLARABEL_SETTINGS, "max_iter", 1)
    # the reference backend (the compiled solver is certified or falls back to it)
    res = invstat.solve(several_model(), "min_force_squared", options={"backend": "clarabel"})
    assert res.status == "iteration_limit" and not res.success
    assert "MaxIterations" in res.message
    assert np.isnan(res.x).all()
    assert res.to_dict()["muscle_forces"] is None


def test_ipopt_iteration_limit_is_reported(monkeypatch, fresh_problems):
    from invstat.problem import backends

    monkeypatch.setitem(backends.IPOPT_OPTIONS, "ipopt.max_iter", 1)
    res = invstat.solve(several_model(), "min_stress_cubed", options={"backend": "ipopt"})
    assert res.status == "iteration_limit" and not res.success
    assert res.message.startswith("the ipopt backend stopped with Maximum_Iterations_Exceeded")
    assert 'Try backend="ipopt"' not in res.message  # it is already ipopt
    assert np.isnan(res.x).all()
