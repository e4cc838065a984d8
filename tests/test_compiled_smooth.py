"""The compiled, certified dual Newton solver of the separable smooth criteria.

``min_force_squared``, ``min_stress_cubed``, ``polynomial`` (any p > 1), ``min_energy`` and
``weighted`` combinations of them, with and without the upper bounds, are solved by one compiled
CasADi function (``invstat.problem.backends.dual_newton``) in ``invstat.solve`` and in batches;
a case it does not certify is re-solved by the reference backend (Clarabel or Ipopt). Checked:

* compiled equals exact: on generated models (the generator of tests/test_one_path.py, whose
  degenerate modes give zero and tiny moment arms, mechanisms and lifting bites, and the random
  hinges of tests/test_properties.py) and on the 81-case BSSO sweep, statuses equal the
  reference backends' and forces agree to 1e-9 relative wherever the reference's own KKT
  residual (one definition, :func:`kkt_residual`, for both answers) is below 1e-10; elsewhere
  the compiled answer has the smaller KKT residual and an objective no larger (the assertion
  names the case);
* fallback counted and correct: cases built to fail the certificate (one Newton step, a muscle
  through the hinge axis: a degenerate bound, an infeasible lifting bite) are counted and equal
  ``invstat.solve`` with the reference backend;
* the batch Jacobians equal central finite differences and ``invstat.sensitivity``;
* a plug-in criterion that declares ``separable`` gets the compiled path, one that does not
  gets the reference backends.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_one_path import STRUCTURES, cases
from test_properties import hinge_models

import invstat
from invstat import InvstatWarning
from invstat.problem.compile import compile_problem
from invstat.statics.equilibrium import equilibrium
from invstat.statics.plan import PLAN_KEYS
from invstat.studies.bsso import single_displacements

#: The smooth separable criteria and options checked (name, options).
SMOOTH = (
    ("min_force_squared", {}),
    ("min_stress_cubed", {}),
    ("polynomial", {"p": 2}),
    ("polynomial", {"p": 3}),
    ("polynomial", {"p": 1.5}),
    ("polynomial", {"p": 2.5}),
    ("min_energy", {}),
    ("weighted", {"terms": {"min_force_squared": 1.0, "min_stress_cubed": 100.0}}),
)
FORCE_RTOL = 1e-9
EXACT_KKT = 1e-10
WRT = ("loads.bite.magnitude", "muscles.m0.insertion.y", "muscles.m1.pcsa")


def sweep() -> pd.DataFrame:
    """The 81 plans of the BSSO sweep (plan keys only)."""
    return single_displacements()[list(PLAN_KEYS)]


def reference_backend(cp) -> str:
    return "clarabel" if cp.form.conic else "ipopt"


def kkt_residual(cp, p, res) -> float:
    """One KKT residual of an answer (forces and multipliers), for the compiled and the
    reference answers alike: max of the stationarity (each row relative to its own terms),
    equilibrium rows, bound violation, multiplier signs and complementarity."""
    form, fns = cp.form, cp.functions
    x = np.asarray(res.decision_vector, float)
    y = form.stack_multipliers(res.multipliers)
    y_eq, z = form.kind_multipliers(y)
    g = np.asarray(fns.g(x, p), float).ravel()
    Je, e = (np.asarray(v, float) for v in fns.E(x, p))
    Jc, cvals = (np.asarray(v, float) for v in fns.C(x, p))
    e, cvals = e.ravel(), cvals.ravel()
    Je, Jc = Je.reshape(e.size, -1), Jc.reshape(cvals.size, -1)
    gscale = 1.0 + float(np.max(np.abs(g)))
    xscale = max(1.0, float(np.max(np.abs(x))))
    # stationarity row by row, relative to the row's own terms: a muscle of tiny moment arm
    # carries a small force whose error a residual scaled by the largest gradient would hide
    row = np.abs(g) + np.abs(Je.T) @ np.abs(y_eq) + np.abs(Jc.T) @ np.abs(z)
    row = row + 1e-14 * max(float(np.max(row)), 1e-300)  # (objectives of any units)
    stat = float(np.max(np.abs(g - Je.T @ y_eq - Jc.T @ z) / row))
    prim = float(np.max(np.abs(e))) / (1.0 + float(np.max(np.abs(Je) @ np.abs(x))))
    viol = float(np.max(np.maximum(-cvals, 0.0))) / xscale
    sign = float(np.max(np.maximum(-z, 0.0), initial=0.0)) / gscale
    # complementarity of each bound row, relative to its muscle's own terms as well
    var = np.argmax(np.abs(Jc), axis=1)
    comp = float(np.max(np.minimum(np.abs(z) / row[var], np.abs(cvals) / (1.0 + np.abs(x[var]))),
                        initial=0.0))
    return max(stat, prim, viol, sign, comp)


def reference_options(cp, options) -> dict:
    return {**options, "backend": reference_backend(cp)}


def compare_case(model, criterion, options, values, status, F, where, *, params=True):
    """Assert one batch row (status, forces F) against the reference backend's answer."""
    eq = equilibrium(model)
    cp = compile_problem(invstat.make_criterion(criterion, **options), eq)
    kw = {"params": values} if params else {"plan": values}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InvstatWarning)
            ref = invstat.solve(model, criterion, options=reference_options(cp, options), **kw)
            own = invstat.solve(model, criterion, options=options, **kw)
    except invstat.InvstatError as exc:
        assert status == invstat.status.status_of_error(exc), (where, status, exc)
        return None
    assert status == ref.status == own.status, (where, status, ref.status, own.message)
    if not ref.has_solution:
        assert np.isnan(F).all(), where
        return None
    np.testing.assert_allclose(F, own.x, rtol=1e-10, atol=1e-10 * max(1.0, np.max(own.x)),
                               err_msg=where)
    p = eq.parameter_vector(None if params else values, values if params else None)
    k_ref, k_own = kkt_residual(cp, p, ref), kkt_residual(cp, p, own)
    scale = max(1.0, float(np.max(np.abs(ref.x))))
    if k_ref < EXACT_KKT:
        np.testing.assert_allclose(own.x, ref.x, rtol=FORCE_RTOL, atol=FORCE_RTOL * scale,
                                   err_msg=f"{where}: reference KKT residual {k_ref:.1e}")
        return None
    # the reference stops short (e.g. Clarabel just inside an active bound): the compiled
    # answer must be at least as good
    assert own.solver != "dual_newton" or k_own <= k_ref, (where, k_own, k_ref)
    assert own.fun <= ref.fun + 1e-12 * max(1.0, abs(ref.fun)), (where, own.fun, ref.fun)
    return f"{where}: reference KKT residual {k_ref:.1e}, compiled {k_own:.1e}"


# -- compiled equals exact: generated models ---------------------------------------------------
@st.composite
def smooth_examples(draw):
    name = draw(st.sampled_from(["hinge3", "hinge5"]))
    n = len(STRUCTURES[name].muscles)
    criterion, options = draw(st.sampled_from(SMOOTH))
    if draw(st.booleans()):
        options = {**options, "upper_bounds": True}
    rows = [draw(cases(n)) for _ in range(4)]
    return name, criterion, options, rows


@settings(max_examples=120, deadline=None)
@given(smooth_examples())
def test_compiled_equals_reference_on_generated_models(example):
    name, criterion, options, rows = example
    model = STRUCTURES[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InvstatWarning)
        F, diag = invstat.solve_batch(model, criterion, pd.DataFrame(rows), options=options,
                                      diagnostics=True)
    assert diag.method in ("dual_newton", "jit_dual_newton")
    for i, values in enumerate(rows):
        where = f"{criterion} {options} on {name}, case {i}: {values}"
        compare_case(model, criterion, options, values, diag.table["status"].iloc[i],
                     F.iloc[i].to_numpy(), where)


@settings(max_examples=40, deadline=None)
@given(hinge_models(), st.sampled_from(SMOOTH), st.booleans())
def test_compiled_equals_reference_on_random_hinge_models(data, config, bounds):
    """The physics generator of tests/test_properties.py: 2-6 muscles with random lines."""
    criterion, options = config
    if bounds:
        options = {**options, "upper_bounds": True}
    model = invstat.model_from_dict(data)
    mag = data["loads"]["bite"]["magnitude"]
    rows = [{"loads.bite.magnitude": mag * f} for f in (0.5, 1.0, 1.5)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InvstatWarning)
        F, diag = invstat.solve_batch(model, criterion, rows, options=options,
                                      diagnostics=True)
    for i, values in enumerate(rows):
        compare_case(model, criterion, options, values, diag.table["status"].iloc[i],
                     F.iloc[i].to_numpy(), f"{criterion} {options} on {data}, case {values}")


# -- compiled equals exact: the BSSO sweep ------------------------------------------------------
@pytest.mark.parametrize(("criterion", "options"),
                         [*SMOOTH, ("min_stress_cubed", {"upper_bounds": True}),
                          ("min_force_squared", {"upper_bounds": True})])
def test_compiled_equals_reference_on_the_bsso_sweep(criterion, options):
    model = invstat.load_model("default")
    plans = sweep()
    F, diag = invstat.solve_batch(model, criterion, plans, options=options, diagnostics=True)
    assert diag.fallback == 0, diag.table["message"][diag.table["status"] != "optimal"]
    assert (diag.table["status"] == "optimal").all()
    short = []
    for i in range(len(plans)):
        values = {k: float(v) for k, v in plans.iloc[i].items()}
        note = compare_case(model, criterion, options, values, diag.table["status"].iloc[i],
                            F.iloc[i].to_numpy(), f"{criterion} {options}, plan {values}",
                            params=False)
        if note:
            short.append(note)
    # every case the reference leaves inexact is named (and checked above)
    print("\n".join(short))


def test_active_upper_bounds_compiled_is_exact_where_clarabel_stops_short():
    """A bite large enough to saturate muscles: the compiled answer sits on the bounds."""
    model = invstat.load_model("default")
    eq = equilibrium(model)
    key = "loads.bite_right_first_molar.magnitude"
    values = {key: 600.0}
    opts = {"upper_bounds": True}
    own = invstat.solve(model, "min_force_squared", params=values, options=opts)
    ref = invstat.solve(model, "min_force_squared", params=values,
                        options={**opts, "backend": "clarabel"})
    assert own.solver == "dual_newton" and ref.solver == "clarabel"
    p = eq.parameter_vector(None, values)
    fmax = np.asarray(eq.numeric(p).fmax)
    at_bound = np.isclose(own.x, fmax, rtol=0, atol=0)
    assert at_bound.any()  # exactly on the active bounds
    cp = compile_problem(invstat.make_criterion("min_force_squared", **opts), eq)
    assert kkt_residual(cp, p, own) <= kkt_residual(cp, p, ref)
    assert own.fun <= ref.fun + 1e-12 * ref.fun
    np.testing.assert_allclose(own.x, ref.x, rtol=1e-5)


# -- fallback ------------------------------------------------------------------------------------
def test_too_few_newton_steps_fall_back_to_the_reference_backend():
    model = invstat.load_model("default")
    plans = sweep().iloc[:12]
    opts = {"newton_steps": 1}
    F, diag = invstat.solve_batch(model, "min_stress_cubed", plans, options=opts,
                                  diagnostics=True)
    assert diag.fallback == len(plans)
    ref = invstat.solve_batch(model, "min_stress_cubed", plans, options={"backend": "ipopt"})
    np.testing.assert_allclose(F.to_numpy(), ref.to_numpy(), rtol=1e-10)
    one = invstat.solve(model, "min_stress_cubed", plan=dict(plans.iloc[3]), options=opts)
    assert one.solver == "ipopt"
    assert "not certified" in one.info["dual_newton"]
    np.testing.assert_allclose(F.iloc[3].to_numpy(), one.x, rtol=1e-12)
    # the default number of steps certifies all of them
    _, diag = invstat.solve_batch(model, "min_stress_cubed", plans, diagnostics=True)
    assert diag.fallback == 0 and diag.method in ("dual_newton", "jit_dual_newton")


#: hinge3 cases: regular, a muscle through the hinge axis (degenerate bound), a lifting bite
#: (infeasible for tension-only forces), a muscle of 0.1 mm moment arm, a heavy bite.
ZERO_ARM = {"muscles.m0.insertion.y": 0.0, "muscles.m0.origin.y": 0.0}
BUILT_CASES = [{}, ZERO_ARM, {"loads.bite.direction.z": 1.0},
               {"muscles.m0.insertion.y": 0.1, "muscles.m0.origin.y": 0.1},
               {"loads.bite.magnitude": 900.0}, {**ZERO_ARM, "loads.bite.magnitude": 50.0}]


def test_degenerate_and_infeasible_cases_are_counted_and_equal_the_reference():
    model = STRUCTURES["hinge3"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InvstatWarning)
        F, diag = invstat.solve_batch(model, "min_stress_cubed", BUILT_CASES,
                                      diagnostics=True)
    status = diag.table["status"].tolist()
    assert status[2] == "infeasible"
    solvers = []
    for i, values in enumerate(BUILT_CASES):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InvstatWarning)
            own = invstat.solve(model, "min_stress_cubed", params=values)
            ref = invstat.solve(model, "min_stress_cubed", params=values,
                                options={"backend": "ipopt"})
        solvers.append(own.solver)
        assert status[i] == own.status == ref.status, (i, own.message)
        x = F.iloc[i].to_numpy()
        scale = float(np.max(np.nan_to_num(x), initial=1.0))  # (all NaN when infeasible)
        np.testing.assert_allclose(x, own.x, rtol=1e-10, atol=1e-10 * scale)
        if own.solver != "dual_newton":
            assert "not certified" in own.info["dual_newton"], i
            np.testing.assert_array_equal(own.x, ref.x)
    # the degenerate cases (zero moment arm) and the infeasible one fall back; the rest not
    assert [s != "dual_newton" for s in solvers] == [False, True, True, False, False, True]
    assert diag.fallback == 3


def test_a_muscle_through_the_hinge_axis_is_degenerate_and_falls_back():
    model = STRUCTURES["hinge3"]
    # m0's line meets the hinge axis: zero moment arm, F = 0 with a zero multiplier
    values = {"muscles.m0.insertion.y": 0.0, "muscles.m0.insertion.z": 0.0,
              "muscles.m0.origin.y": 0.0, "muscles.m0.origin.z": 60.0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InvstatWarning)
        one = invstat.solve(model, "min_stress_cubed", params=values)
        ref = invstat.solve(model, "min_stress_cubed", params=values,
                            options={"backend": "ipopt"})
        F, diag = invstat.solve_batch(model, "min_stress_cubed", pd.DataFrame([values] * 3),
                                      diagnostics=True)
    assert one.solver == "ipopt" and "not certified" in one.info["dual_newton"]
    assert diag.fallback == 3
    np.testing.assert_array_equal(one.x, ref.x)
    np.testing.assert_allclose(F.to_numpy(), np.tile(ref.x, (3, 1)), rtol=1e-12)


def test_forced_backend_uses_the_reference():
    model = invstat.load_model("default")
    eq = equilibrium(model)
    for backend in ("clarabel", "ipopt"):
        cp = compile_problem(invstat.make_criterion("min_force_squared", backend=backend), eq)
        assert cp.dual_newton is None and "forced" in cp.dual_newton_reason
        res = invstat.solve(model, "min_force_squared", options={"backend": backend})
        assert res.solver == backend
    res = invstat.solve(model, "min_force_squared")
    assert res.solver == "dual_newton" and res.status == "optimal"
    # unilateral supports keep the reactions: the reference backends solve it
    uni = STRUCTURES["unilateral4"]
    cp = compile_problem(invstat.make_criterion("min_force_squared"), equilibrium(uni))
    assert cp.dual_newton is None and "reactions" in cp.dual_newton_reason
    cp = compile_problem(invstat.make_criterion("min_force_squared", friction=0.3), eq)
    assert cp.dual_newton is None


# -- Jacobians -------------------------------------------------------------------------------------
@pytest.mark.parametrize(("criterion", "options"), [
    ("min_force_squared", {}), ("min_stress_cubed", {}), ("polynomial", {"p": 2.5}),
    ("min_energy", {}), ("min_stress_cubed", {"upper_bounds": True}),
    ("weighted", {"terms": {"min_force_squared": 1.0, "min_stress_cubed": 100.0}}),
])
def test_batch_jacobians_equal_finite_differences_and_sensitivity(criterion, options):
    model = STRUCTURES["hinge5"]
    rng = np.random.default_rng(7)
    # with the upper bounds: bites that saturate some muscles but stay within their capacity
    bites = (60.0, 160.0) if options.get("upper_bounds") else (50.0, 3000.0)
    rows = [{"muscles.m0.insertion.y": float(rng.uniform(10, 40)),
             "muscles.m1.pcsa": float(rng.uniform(1, 4)),
             "loads.bite.magnitude": float(rng.uniform(*bites))} for _ in range(6)]
    plans = pd.DataFrame(rows)
    _, jac, diag = invstat.jacobian_batch(model, criterion, plans, wrt=list(WRT),
                                          options=options, diagnostics=True)
    J = jac.to_numpy().reshape(len(rows), len(model.muscles), len(WRT))
    certified = 0
    for i, values in enumerate(rows):
        s = invstat.sensitivity(model, criterion, params=list(WRT), values=values,
                                options=options)
        jscale = max(1.0, float(np.nanmax(np.abs(s.jacobian))))
        np.testing.assert_allclose(J[i], s.jacobian, rtol=1e-6, atol=1e-6 * jscale)
        certified += diag.table["message"].iloc[i].endswith("dual_newton)")
        for j, w in enumerate(WRT):
            h = 1e-5 * max(1.0, abs(values[w]))
            up = invstat.solve(model, criterion, params={**values, w: values[w] + h},
                               options=options).x
            dn = invstat.solve(model, criterion, params={**values, w: values[w] - h},
                               options=options).x
            fd = (up - dn) / (2 * h)
            ok = np.isfinite(J[i][:, j])
            np.testing.assert_allclose(J[i][ok, j], fd[ok], rtol=1e-5, atol=1e-5 * jscale,
                                       err_msg=f"{criterion} {options} case {i} d/d{w}")
    assert certified >= 1


def test_jacobians_of_fallback_cases_come_from_the_reference_derivatives():
    model = invstat.load_model("default")
    plans = sweep().iloc[:6]
    wrt = ["dtr", "drot"]
    _, jac, diag = invstat.jacobian_batch(model, "min_stress_cubed", plans, wrt=wrt,
                                          options={"newton_steps": 1}, diagnostics=True)
    _, ref = invstat.jacobian_batch(model, "min_stress_cubed", plans, wrt=wrt)
    assert diag.fallback == len(plans)
    np.testing.assert_allclose(jac.to_numpy(), ref.to_numpy(), rtol=1e-7,
                               atol=1e-7 * np.nanmax(np.abs(ref.to_numpy())))


# -- plug-ins --------------------------------------------------------------------------------------
class _QuarticStress(invstat.OptimisationCriterion):
    """A plug-in: F^2 + 10 (F / pcsa)^4 per muscle, declared separable (two power terms)."""

    name = "test_quartic_stress"
    description = "sum F^2 + 10 (F/PCSA)^4 (test plug-in)"

    def separable(self, b):
        return (invstat.SeparableCost.power(1.0, 2)
                + invstat.SeparableCost.power(10.0 / b.pcsa ** 4, 4))


class _OpaqueQuartic(invstat.OptimisationCriterion):
    """The same objective, written only as objective(): the reference backends solve it."""

    name = "test_opaque_quartic"
    description = "the same, not declared separable (test plug-in)"

    def objective(self, b):
        return ca.sumsqr(b.F) + ca.sum1(10.0 * (b.F / b.pcsa) ** 4)


def test_a_plug_in_that_declares_separable_gets_the_compiled_path():
    invstat.register_criterion(_QuarticStress, replace=True)
    invstat.register_criterion(_OpaqueQuartic, replace=True)
    model = invstat.load_model("default")
    eq = equilibrium(model)
    cp = compile_problem(_QuarticStress(), eq)
    assert cp.dual_newton is not None
    opaque = compile_problem(_OpaqueQuartic(), eq)
    assert opaque.dual_newton is None and "separable" in opaque.dual_newton_reason
    plans = sweep().iloc[::8]
    F, diag = invstat.solve_batch(model, _QuarticStress.name, plans, diagnostics=True)
    G, gdiag = invstat.solve_batch(model, _OpaqueQuartic.name, plans, diagnostics=True)
    assert diag.method in ("dual_newton", "jit_dual_newton") and diag.fallback == 0
    assert gdiag.method == "batch_ipopt"
    np.testing.assert_allclose(F.to_numpy(), G.to_numpy(), rtol=1e-9,
                               atol=1e-9 * np.max(G.to_numpy()))
    one = invstat.solve(model, _QuarticStress.name, plan={"dtr": 2.0})
    assert one.solver == "dual_newton"


def test_separable_cost_messages():
    with pytest.raises(ValueError, match="exponents must be >= 1"):
        invstat.SeparableCost.power(1.0, 0.5)
    with pytest.raises(ValueError, match="exponent > 1"):
        invstat.SeparableCost.power(1.0, 1)
    with pytest.raises(ValueError, match="at least one"):
        invstat.SeparableCost(())
