"""The compiled LP solver (``active_set`` backend) against the reference backend, the exact
minimum-norm tie-break against an independent scipy/HiGHS computation, the fallback of the
cases it does not certify, and the batch Jacobians of the LP-family criteria.

"Compiled equals exact": for ``min_force``, ``min_max_activation`` and ``min_joint_reaction``
(a QP whose Hessian is zero in the forces; with and without upper bounds), on generated
hinge models (hypothesis: the generator of tests/test_properties.py, plus mirrored muscle pairs,
which tie exactly, and a muscle whose line meets the hinge axis) and on the 81-case BSSO
sweep, the default route (``backend="auto"``) and the reference (``backend="clarabel"``) give
the same status, ``nonunique`` flag and tie-break outcome; the forces agree to 1e-9 of the
largest wherever the reference's own KKT residual (the one residual rule,
:meth:`ActiveSetProblem.kkt_residual`) is below 1e-10, and elsewhere the compiled answer has
the smaller KKT residual and an objective no larger (the cases are named in :data:`NOT_TIGHT`
and printed with ``-s``). For the QP the same holds where its residual is below 1e-10 and its
forces still differ by more than 1e-9 (a flat objective along the optimal set:
:data:`ILL_CONDITIONED`, printed too). The QP's own tie-break, fallback and Jacobian tests:
tests/test_compiled_qp.py.
"""

from __future__ import annotations

import copy

import highspy
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from problems import hinge_dict, vertical_muscle
from scipy.optimize import linprog
from test_properties import hinge_models

import invstat
from invstat.problem.backends import ActiveSetProblem
from invstat.problem.cases import CaseChunk
from invstat.problem.compile import compile_problem
from invstat.problem.registry import criterion_with_options
from invstat.studies.bsso import single_displacements

LP = ("min_force", "min_max_activation")
CRITERIA = (*LP, "min_joint_reaction")
OPTIONS = ({}, {"upper_bounds": True})
FORCE_RTOL = 1e-9
KKT_TIGHT = 1e-10
TIE_RTOL = 1e-10
#: Cases where the reference's own KKT residual is above KKT_TIGHT: (label, criterion,
#: reference residual, compiled residual).
NOT_TIGHT: list[tuple[str, str, float, float]] = []
#: Cases of the QP (min_joint_reaction) where the reference's KKT residual is below KKT_TIGHT
#: and yet its forces are more than FORCE_RTOL from the compiled (exact) ones: a quadratic
#: objective flat along the optimal set turns a small residual into a larger error in F
#: (label, reference residual, compiled residual, relative force difference).
ILL_CONDITIONED: list[tuple[str, float, float, float]] = []
#: Cases the compiled solver did not certify (the reference backend answered).
FALLBACKS: list[str] = []


def problem(model, name, options=None, backend="auto"):
    opts = {**(options or {}), "backend": backend}
    eq = invstat.equilibrium(model)
    return compile_problem(criterion_with_options(name, opts), eq), eq


def lp_of(cp) -> ActiveSetProblem | None:
    return None if cp.exact_tie_break is None else cp.exact_tie_break.problem


def kkt(cp, p, res) -> float:
    """The reference's and the compiled answer's KKT residual by one rule (the LP's)."""
    lp = lp_of(cp)
    assert lp is not None
    return lp.kkt_residual(p, res.decision_vector, cp.form.stack_multipliers(res.multipliers))


def assert_same(model, name, options, *, plan=None, params=None, label="") -> None:
    """The default route equals the reference backend (see the module docstring)."""
    cp, eq = problem(model, name, options)
    p = eq.parameter_vector(plan, params)
    kw = {"plan": plan, "params": params}
    try:
        auto = invstat.solve(model, name, options=dict(options), **kw)
    except invstat.InvstatError as exc:
        with pytest.raises(type(exc)):
            invstat.solve(model, name, options={**options, "backend": "clarabel"}, **kw)
        return
    ref = invstat.solve(model, name, options={**options, "backend": "clarabel"}, **kw)
    where = f"{label} {name} {dict(options)}"
    assert auto.status == ref.status, (where, auto.message, ref.message)
    assert auto.nonunique == ref.nonunique, (where, auto.message, ref.message)
    assert (auto.tie_break is None) == (ref.tie_break is None), where
    if not auto.has_solution:
        return
    scale = max(float(np.max(np.abs(ref.x))), 1.0)
    if auto.solver == "clarabel":  # not certified: the reference's answer (the fallback)
        FALLBACKS.append(where)
        np.testing.assert_allclose(auto.x, ref.x, rtol=0, atol=1e-12 * scale)
        return
    assert auto.solver == "active_set"
    r_ref, r_auto = kkt(cp, p, ref), kkt(cp, p, auto)
    diff = float(np.max(np.abs(auto.x - ref.x)))
    if r_ref < KKT_TIGHT and (diff <= FORCE_RTOL * scale or cp.form.objective_class == "linear"):
        assert diff <= FORCE_RTOL * scale, (where, auto.x, ref.x)
    else:
        if r_ref < KKT_TIGHT:
            ILL_CONDITIONED.append((where, r_ref, r_auto, diff / scale))
        else:
            NOT_TIGHT.append((where, name, r_ref, r_auto))
        assert r_auto < r_ref, (where, r_auto, r_ref)
        assert auto.fun <= ref.fun + 1e-12 * (1.0 + abs(ref.fun)), (where, auto.fun, ref.fun)
        assert np.max(np.abs(auto.x - ref.x)) <= 1e-5 * scale, where


# -- generated models -------------------------------------------------------------------------
@st.composite
def lp_models(draw) -> dict:
    """A hinge model of tests/test_properties.py, optionally with every muscle mirrored (exact
    ties: a mirrored muscle has the same moment arm about the hinge axis) or an extra muscle
    whose line meets the hinge axis (a zero moment arm)."""
    data = copy.deepcopy(draw(hinge_models()))
    mode = draw(st.sampled_from(["plain", "mirror", "zero_arm"]))
    muscles = data["muscles"]
    if mode == "mirror":
        for name, m in list(muscles.items()):
            mm = copy.deepcopy(m)
            mm["insertion"][0] = -mm["insertion"][0]
            mm["origin"][0] = -mm["origin"][0]
            muscles[f"{name}_mirror"] = mm
    elif mode == "zero_arm":
        a = data["supports"]["joint_a"]["point"]
        ins = [10.0, a[1], a[2] - 20.0]
        muscles["idle"] = {"segment": "body", "insertion": ins,
                           "origin": [ins[0], ins[1], ins[2] + 70.0], "pcsa": 2.0,
                           "stiffness": 10.0, "max_stress": 40.0}
    return data


@settings(max_examples=40, deadline=None)
@given(lp_models(), st.sampled_from(CRITERIA), st.sampled_from(OPTIONS))
def test_compiled_equals_reference_generated(data, name, options):
    model = invstat.model_from_dict(data)
    assert_same(model, name, options, label=f"generated {data['source']}")


def sweep_plans():
    """The 81 plans of the BSSO sweep (plan keys only)."""
    return single_displacements()[list(invstat.PLAN_KEYS)]


def test_compiled_equals_reference_bsso_sweep():
    model = invstat.load_model("default")
    plans = sweep_plans()
    assert len(plans) == 81
    for name in CRITERIA:
        for options in OPTIONS:
            for i, row in plans.iterrows():
                assert_same(model, name, options, plan={k: float(v) for k, v in row.items()},
                            label=f"BSSO plan {i}")
    for where, _name, r_ref, r_auto in NOT_TIGHT:
        print(f"reference KKT residual {r_ref:.1e} > {KKT_TIGHT:g} (compiled {r_auto:.1e}): "
              f"{where}")
    for where, r_ref, r_auto, rel in ILL_CONDITIONED:
        print(f"reference KKT residual {r_ref:.1e} < {KKT_TIGHT:g} but forces {rel:.1e} from "
              f"the compiled (residual {r_auto:.1e}, objective no larger): {where}")


def test_batch_equals_solve_and_reference_batch_bsso():
    """The batch of the 81 plans: the same answers as solve() case by case (by construction),
    and the same statuses, flags and forces as the reference backend's batch."""
    model = invstat.load_model("default")
    plans = sweep_plans()
    for name in CRITERIA:
        cp, eq = problem(model, name)
        ref_cp, _ = problem(model, name, backend="clarabel")
        names = tuple(plans.columns)
        chunk = CaseChunk(tuple(eq.index(n) for n in names), names, eq.parameter_vector(),
                          plans.to_numpy(float))
        out = cp.solve_many(chunk)
        ref = ref_cp.solve_many(chunk)
        assert out.method == "batch_active_set" and ref.method == "batch_clarabel"
        np.testing.assert_array_equal(out.status, ref.status)
        np.testing.assert_array_equal(out.nonunique, ref.nonunique)
        np.testing.assert_array_equal(out.tie_break, ref.tie_break)
        lp = lp_of(cp)
        assert lp is not None
        for i in range(chunk.n_cases):
            p = chunk.parameters(i)
            one = invstat.solve(model, name, plan={k: float(v) for k, v in plans.iloc[i].items()})
            np.testing.assert_allclose(out.forces[i], one.x, rtol=0, atol=1e-12 * max(
                1.0, float(np.max(one.x))))
            assert bool(out.nonunique[i]) == one.nonunique
            scale = max(float(np.max(ref.forces[i])), 1.0)
            diff = np.max(np.abs(out.forces[i] - ref.forces[i]))
            r_ref = lp.kkt_residual(p, ref.variables[i], ref.multipliers[i])
            if r_ref < KKT_TIGHT and (diff <= FORCE_RTOL * scale or name in LP):
                assert diff <= FORCE_RTOL * scale
            else:  # (min_joint_reaction: ILL_CONDITIONED above)
                assert lp.kkt_residual(p, out.variables[i], out.multipliers[i]) < r_ref
                f_out = cp.objective(out.variables[i], p)
                f_ref = cp.objective(ref.variables[i], p)
                assert f_out <= f_ref + 1e-12 * (1.0 + abs(f_ref)), (i, f_out, f_ref)


# -- the exact tie-break against scipy/HiGHS --------------------------------------------------
def highs_min_norm(lp: ActiveSetProblem, p) -> np.ndarray:
    """Independent: the LP by scipy's HiGHS (its optimal value ``v``), then the minimum-norm
    forces over ``{feasible x : q.x <= v}`` (the optimal set, defined by its value) by HiGHS's
    QP solver."""
    d = lp.data(np.asarray(p, float)[:, None])
    q, E, e, C, c = d.q[0], d.E[0], d.e[0], d.C[0], d.c[0]
    r = linprog(q, A_ub=-C, b_ub=c, A_eq=E, b_eq=-e, bounds=(None, None), method="highs")
    assert r.status == 0, r.message
    nx = q.size
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    inf = highspy.kHighsInf
    A = np.vstack([E, C, q[None]])
    lo = np.concatenate([-e, -c, [-inf]])
    up = np.concatenate([-e, np.full(c.size, inf), [r.fun]])
    h.addVars(nx, np.full(nx, -inf), np.full(nx, inf))
    for i in range(A.shape[0]):
        idx = np.flatnonzero(A[i])
        h.addRow(lo[i], up[i], idx.size, idx.astype(np.int32), A[i, idx])
    fi = np.asarray(lp.force_index)
    diag = np.zeros(nx)
    diag[fi] = 1.0
    cols = np.flatnonzero(diag)
    start = np.concatenate([[0], np.cumsum(diag > 0)]).astype(np.int32)
    h.passHessian(nx, cols.size, highspy.HessianFormat.kTriangular, start,
                  cols.astype(np.int32), diag[cols])
    h.run()
    assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
    return np.asarray(h.getSolution().col_value)[fi]


def mirrored_model(arms, pcsa, bite=300.0):
    muscles = []
    for i, (y, a) in enumerate(zip(arms, pcsa, strict=True)):
        for side, x in (("r", 15.0 + 5 * i), ("l", -15.0 - 5 * i)):
            muscles.append(vertical_muscle(y, x=x, pcsa=a, stiffness=10.0, max_stress=40.0,
                                           name=f"m{i}{side}"))
    return invstat.model_from_dict(hinge_dict(muscles, bite=bite))


@pytest.mark.parametrize("name,options", [("min_force", {}), ("min_force", {"upper_bounds": True}),
                                          ("min_max_activation", {})])
def test_tie_break_equals_highs(name, options):
    """Ties: the default model under min_force (left and right superficial masseters share the
    largest moment arm), mirrored levers with upper bounds that bind, and min_max_activation
    on a hinge where a muscle of zero arm is free between 0 and the common activation."""
    cases = []
    if name == "min_force" and not options:
        model = invstat.load_model("default")
        cases = [(model, {"dtr": dtr, "drot": drot}) for dtr in (-6.0, 0.0, 4.5)
                 for drot in (-3.0, 2.0)]
    elif name == "min_force":
        model = mirrored_model([30.0, 20.0, 10.0], [1.0, 2.0, 4.0], bite=100.0)
        cases = [(model, {})]
    else:
        data = hinge_dict([vertical_muscle(30.0, x=10.0, pcsa=2.0, max_stress=40.0),
                           vertical_muscle(0.0, x=-10.0, pcsa=2.0, max_stress=40.0),
                           vertical_muscle(20.0, x=-20.0, pcsa=1.0, max_stress=40.0)])
        cases = [(invstat.model_from_dict(data), {})]
    seen_tie = 0
    for model, plan in cases:
        cp, eq = problem(model, name, options)
        lp = lp_of(cp)
        assert lp is not None
        p = eq.parameter_vector(plan)
        res = invstat.solve(model, name, plan=plan, options=options)
        ref = invstat.solve(model, name, plan=plan, options={**options, "backend": "clarabel"})
        F = highs_min_norm(lp, p)
        scale = max(float(np.max(np.abs(F))), 1.0)
        assert res.solver == "active_set"
        assert np.max(np.abs(res.x - F)) <= TIE_RTOL * scale, (plan, res.x, F)
        assert np.max(np.abs(ref.x - F)) <= TIE_RTOL * scale, (plan, ref.x, F)
        seen_tie += res.tie_break is not None and res.nonunique
    assert seen_tie == len(cases)


# -- fallback ---------------------------------------------------------------------------------
def test_fallback_counted_and_equal_to_reference():
    """Cases built to fail the certificate: two muscles whose moment arms differ by 1e-7
    relative (the optimal multiplier of the second muscle's tension row is positive but far
    below the DEGENERATE_RTOL share that identifies a strongly active row), between certified
    ones (an exact tie and a clear winner). Every uncertified case is counted in
    CaseResults.fallback and its answer is the reference backend's."""
    muscles = [vertical_muscle(30.0, x=10.0, pcsa=2.0, max_stress=40.0),
               vertical_muscle(30.0, x=-10.0, pcsa=2.0, max_stress=40.0),
               vertical_muscle(12.0, x=0.0, pcsa=3.0, max_stress=40.0)]
    model = invstat.model_from_dict(hinge_dict(muscles, bite=200.0))
    key = "muscles.m1.insertion.y"
    arms = np.array([30.0, 30.0 * (1 + 1e-7), 31.0, 30.0 * (1 - 2e-7), 29.0, 30.0])
    built_to_fail = np.array([False, True, False, True, False, False])
    assert_fallback(model, "min_force", key, arms, built_to_fail)


def assert_fallback(model, name, key, values, built_to_fail) -> None:
    """The batch of ``values`` of the parameter ``key``: ``CaseResults.fallback`` counts the
    cases ``built_to_fail``, whose answers are the reference backend's (as solve() gives
    them); the others are certified by the compiled solver."""
    cp, eq = problem(model, name)
    ref_cp, _ = problem(model, name, backend="clarabel")
    chunk = CaseChunk((eq.index(key),), (key,), eq.parameter_vector(), values[:, None])
    out = cp.solve_many(chunk)
    assert out.fallback == int(built_to_fail.sum())
    assert out.method == "batch_active_set"
    for i in range(values.size):
        one = invstat.solve(model, name, params={key: float(values[i])})
        ref = ref_cp.solve(chunk.parameters(i))
        np.testing.assert_array_equal(out.forces[i], one.x)
        if built_to_fail[i]:
            assert one.solver == "clarabel"
            np.testing.assert_allclose(one.x, ref.x, rtol=0, atol=1e-12 * max(ref.x))
            assert one.status == ref.status and one.nonunique == ref.nonunique
        else:
            assert one.solver == "active_set"
    lp = lp_of(cp)
    assert lp is not None
    face, _ = lp.solve_faces(chunk.P)
    np.testing.assert_array_equal(face.certified, ~built_to_fail)


# -- Jacobians --------------------------------------------------------------------------------
JAC_WRT = ["dtr", "pitch_left", "loads.bite_right_first_molar.magnitude"]


def central_difference(model, name, plan, key, h, options=None) -> np.ndarray:
    eq = invstat.equilibrium(model)
    p0 = eq.parameter_vector(plan)
    j = eq.index(key)
    out = []
    for sign in (1.0, -1.0):
        p = p0.copy()
        p[j] += sign * h
        plan_, pose, params = eq.split(p)
        res = invstat.solve(model, name, plan=plan_, pose=pose, params=params,
                            options=options)
        out.append(res.x)
    return (out[0] - out[1]) / (2 * h)


@pytest.mark.parametrize("name", CRITERIA)
def test_batch_jacobians_equal_sensitivity_and_differences(name):
    """jacobian_batch of the LP-family criteria (min_joint_reaction included; the compiled
    solver's implicit differentiation on the certified row sets) on a dtr x drot grid of the
    default model: equal to invstat.sensitivity case by case (NaN where the parameter splits
    a tie, as sensitivity reports it) and to central finite differences; and computed by the
    batched path (every case regular)."""
    model = invstat.load_model("default")
    X = np.array([[dtr, drot] for dtr in (-7.0, -1.0, 4.0) for drot in (-3.0, 2.5)])
    _, J = invstat.jacobian_batch(model, name, X, keys=["dtr", "drot"], wrt=JAC_WRT)
    n = len(model.muscles)
    J = J.to_numpy().reshape(len(X), n, len(JAC_WRT))
    cp, eq = problem(model, name)
    lp = lp_of(cp)
    assert lp is not None
    names = ("dtr", "drot")
    chunk = CaseChunk(tuple(eq.index(k) for k in names), names, eq.parameter_vector(), X)
    res = cp.solve_many(chunk)
    _, regular = lp.jacobians(chunk.P, res.variables, res.multipliers,
                              [eq.index(w) for w in JAC_WRT])
    assert regular.all()
    for i, (dtr, drot) in enumerate(X):
        plan = {"dtr": float(dtr), "drot": float(drot)}
        s = invstat.sensitivity(model, name, plan=plan, params=JAC_WRT)
        Js = np.asarray(s.jacobian).reshape(n, len(JAC_WRT))
        np.testing.assert_array_equal(np.isnan(J[i]), np.isnan(Js))
        scale = np.nanmax(np.abs(Js)) + 1e-300
        np.testing.assert_allclose(J[i], Js, rtol=0, atol=1e-10 * scale, equal_nan=True)
        for j, key in enumerate(JAC_WRT):
            if np.isnan(J[i][:, j]).any():
                assert name == "min_force" and key == "pitch_left"  # splits the masseter tie
                continue
            h = 1e-3 if key.startswith("loads") else 1e-5
            fd = central_difference(model, name, plan, key, h)
            np.testing.assert_allclose(J[i][:, j], fd, rtol=1e-6,
                                       atol=1e-6 * max(1.0, float(np.max(np.abs(fd)))))
    if name == "min_force":
        assert np.isnan(J[:, :, 1]).any() and np.isfinite(J[:, :, [0, 2]]).all()
    else:
        assert np.isfinite(J).all()


def test_batch_jacobians_ties_and_bounds():
    """Mirrored levers with binding upper bounds (min_force: the minimum-norm split of a tied
    pair, a tie kept by every parameter here) and min_max_activation with a zero-arm muscle
    (free between 0 and the common activation): batch equals sensitivity."""
    model = mirrored_model([30.0, 20.0, 10.0], [1.0, 2.0, 4.0], bite=100.0)
    wrt = ["loads.bite.magnitude", "muscles.m0r.pcsa"]
    data = hinge_dict([vertical_muscle(30.0, x=10.0, pcsa=2.0, max_stress=40.0),
                       vertical_muscle(0.0, x=-10.0, pcsa=2.0, max_stress=40.0),
                       vertical_muscle(20.0, x=-20.0, pcsa=1.0, max_stress=40.0)])
    other = invstat.model_from_dict(data)
    for mdl, name, options, keys in ((model, "min_force", {"upper_bounds": True}, wrt),
                                     (other, "min_max_activation", {},
                                      ["loads.bite.magnitude", "muscles.m2.pcsa"])):
        X = np.array([[90.0], [100.0], [110.0]])
        _, J = invstat.jacobian_batch(mdl, name, X, keys=["loads.bite.magnitude"], wrt=keys,
                                      options=options)
        n = len(mdl.muscles)
        J = J.to_numpy().reshape(len(X), n, len(keys))
        for i, b in enumerate(X[:, 0]):
            s = invstat.sensitivity(mdl, name, params=keys, options=options,
                                    values={"loads.bite.magnitude": float(b)})
            Js = np.asarray(s.jacobian).reshape(n, len(keys))
            np.testing.assert_allclose(J[i], Js, rtol=0, atol=1e-10 * (np.nanmax(np.abs(Js))),
                                       equal_nan=True)
        print(name, "finite Jacobian entries:", int(np.isfinite(J).sum()), "of", J.size)
        assert np.isfinite(J[:, :, 0]).all()  # the bite magnitude keeps every tie


@pytest.mark.parametrize("options", OPTIONS)
def test_pinned_factorisation_equals_complete_qr(options):
    """``ActiveSetProblem.factor`` pins the bound rows (F_i >= 0, and Fmax_i - F_i >= 0 with a
    negative coefficient) and factorises the rest: its range, null space and inverse solve
    what a complete QR of ``[E; C_S; C_W]^T`` solves (the minimum-norm point, the multipliers),
    and its rank rule agrees with numpy's on full-rank and rank-deficient row sets (two rows
    on one variable, a general row repeated)."""
    cp, _ = problem(invstat.load_model("default"), "min_force", options)
    lp = lp_of(cp)
    assert lp is not None
    rng = np.random.default_rng(3)
    nx, ne = lp.nx, lp.ne
    bounds = np.flatnonzero(lp.bound_variable >= 0)
    assert bounds.size >= 4
    g = 64
    # (the inequality rows behind the rows after E, how many cases are rank deficient)
    cases = [(bounds[:3], 0), (bounds[1:6], 0),
             (np.concatenate([bounds[:2], [-1, -1]]), g // 4)]
    if options:  # a lower and an upper bound of one variable: rank deficient
        twin = np.flatnonzero(lp.bound_variable == lp.bound_variable[bounds[0]])
        assert twin.size == 2
        cases.append((np.concatenate([twin, bounds[4:6]]), g))
    for crows, deficient in cases:
        k = crows.size
        A = rng.standard_normal((g, ne + k, nx))
        for j, row in enumerate(crows):
            if row >= 0:
                v = lp.bound_variable[row]
                A[:, ne + j, :] = 0.0
                A[:, ne + j, v] = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0, g)
        if crows[-1] < 0:  # a general row repeated in a quarter of the cases
            A[:g // 4, -1, :] = A[:g // 4, 0, :]
        Q1, R1inv, N, full = lp.factor(A, crows)
        rank = np.linalg.matrix_rank(A)
        np.testing.assert_array_equal(full, rank == ne + k)
        assert np.allclose(np.swapaxes(Q1, 1, 2) @ Q1, np.eye(ne + k), atol=1e-13)
        assert np.allclose(np.swapaxes(N, 1, 2) @ N, np.eye(nx - ne - k), atol=1e-13)
        assert np.allclose(np.swapaxes(Q1, 1, 2) @ N, 0.0, atol=1e-13)
        assert np.allclose(A @ N, 0.0, atol=1e-12)
        b = rng.standard_normal((g, ne + k))
        v = rng.standard_normal((g, nx))
        for i in np.flatnonzero(full):
            x = Q1[i] @ (R1inv[i].T @ b[i])  # the minimum-norm solution of A x = b
            np.testing.assert_allclose(x, np.linalg.pinv(A[i]) @ b[i], atol=1e-11)
            lam = R1inv[i] @ (Q1[i].T @ v[i])  # least squares A^T lam ~ v
            np.testing.assert_allclose(lam, np.linalg.lstsq(A[i].T, v[i], rcond=None)[0],
                                       atol=1e-11)
        assert (~full).sum() == deficient


@pytest.mark.parametrize("name", CRITERIA)
def test_jacobians_without_the_solve_kept_equal_with_it(name):
    """``ActiveSetProblem.jacobians`` reuses the row sets the last ``solve_faces`` certified
    for the very same cases; without them (another batch solved in between, or a point that
    differs in its last bits) it finds the row sets from the point and its multipliers and
    evaluates again: the same Jacobians, all of them or some."""
    cp, eq = problem(invstat.load_model("default"), name)
    lp = lp_of(cp)
    assert lp is not None
    P = np.stack([eq.parameter_vector({"dtr": t, "drot": r}, None)
                  for t in (-4.0, 0.0, 3.0, 6.0) for r in (-3.0, 0.0, 4.0)], axis=1)
    idx = [eq.index(k) for k in ("dtr", "pitch_left", "loads.bite_right_first_molar.magnitude")]
    face, _ = lp.solve_faces(P)
    assert face.certified.all()
    Y = lp.stack_many(face.y, face.z)
    J1, reg1 = lp.jacobians(P, face.x, Y, idx)
    assert reg1.all()
    scale = float(np.nanmax(np.abs(J1)))
    lp.solve_faces(P[:, :2])  # the kept row sets are now another batch's
    J2, reg2 = lp.jacobians(P, face.x, Y, idx)
    lp.solve_faces(P)
    X = face.x.copy()
    X[[0, 5]] *= 1.0 + 1e-14  # these two cases are not the kept solve's
    J3, reg3 = lp.jacobians(P, X, Y, idx)
    for J, reg in ((J2, reg2), (J3, reg3)):
        np.testing.assert_array_equal(reg, reg1)
        np.testing.assert_array_equal(np.isnan(J), np.isnan(J1))
        np.testing.assert_allclose(J, J1, rtol=0, atol=1e-10 * scale, equal_nan=True)
