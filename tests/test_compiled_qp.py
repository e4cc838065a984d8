"""The compiled active-set solver on the QP of the LP family, ``min_joint_reaction``
(``sum_k |R_k|^2``, Hessian zero in the muscle forces): the exact minimum-norm tie-break against
an independent HiGHS computation, the fallback of cases built to fail the certificate, the
batch Jacobians of ties against :func:`invstat.sensitivity` and central differences.

(Compiled equals the reference backend on generated models and on the 81-case BSSO sweep, and
the batch Jacobians on the default model: tests/test_compiled_lp.py, whose checks cover all
three LP-family criteria.)
"""

from __future__ import annotations

import highspy
import numpy as np
import pytest
from problems import hinge_dict, vertical_muscle
from test_compiled_lp import assert_fallback, central_difference, problem

import invstat
from invstat.problem.backends import ActiveSetProblem
from invstat.problem.backends.active_set import LPData
from invstat.problem.cases import CaseChunk

NAME = "min_joint_reaction"
TIE_RTOL = 1e-10


def _highs_qp(nx, H, q, rows, lo, up, diag_only=False):
    """HiGHS QP ``min 1/2 x^T H x + q^T x`` s.t. ``lo <= rows x <= up`` (free variables)."""
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("primal_feasibility_tolerance", 1e-12)
    h.setOptionValue("dual_feasibility_tolerance", 1e-12)
    h.setOptionValue("qp_regularization_value", 0.0)
    inf = highspy.kHighsInf
    h.addVars(nx, np.full(nx, -inf), np.full(nx, inf))
    h.changeColsCost(nx, np.arange(nx, dtype=np.int32), np.asarray(q, float))
    for i in range(rows.shape[0]):
        idx = np.flatnonzero(rows[i])
        h.addRow(lo[i], up[i], idx.size, idx.astype(np.int32), rows[i, idx])
    # lower triangle, column-wise
    start, index, value = [0], [], []
    for j in range(nx):
        for i in range(j, nx):
            if H[i, j] != 0.0:
                index.append(i)
                value.append(H[i, j])
        start.append(len(index))
    h.passHessian(nx, len(index), highspy.HessianFormat.kTriangular,
                  np.asarray(start, np.int32), np.asarray(index, np.int32),
                  np.asarray(value, float))
    h.run()
    assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
    return np.asarray(h.getSolution().col_value)


def highs_min_norm_qp(lp: ActiveSetProblem, p) -> np.ndarray:
    """Independent of the active sets: the QP by HiGHS (an optimum ``x*``), then the
    minimum-norm forces over ``{feasible x : H x = H x*, q.x <= q.x*}`` (every optimum has
    the same ``H x``; with it fixed the objective is ``q.x`` plus a constant) by HiGHS's QP
    solver (no regularisation of the Hessian: HiGHS's default 1e-7 moves the answer)."""
    d = lp.data(np.asarray(p, float)[:, None])
    assert d.H is not None
    q, E, e, C, c, H = d.q[0], d.E[0], d.e[0], d.C[0], d.c[0], d.H[0]
    nx = q.size
    inf = highspy.kHighsInf
    xs = _highs_qp(nx, H, q, np.vstack([E, C]), np.concatenate([-e, -c]),
                   np.concatenate([-e, np.full(c.size, inf)]))
    Hx = H @ xs
    rows = np.vstack([E, C, H, q[None]])
    lo = np.concatenate([-e, -c, Hx, [-inf]])
    up = np.concatenate([-e, np.full(c.size, inf), Hx, [q @ xs]])
    D = np.zeros((nx, nx))
    fi = np.asarray(lp.force_index)
    D[fi, fi] = 1.0
    return _highs_qp(nx, D, np.zeros(nx), rows, lo, up)[fi]


def tied_model(bite=100.0):
    """A hinge whose bite can be carried with zero reactions by a two-parameter family of
    force sets (five vertical muscles, three equilibrium equations without reactions): the
    optimum of min_joint_reaction (zero) is not unique in F."""
    ms = [vertical_muscle(80.0, x=10.0, pcsa=2.0, max_stress=40.0, name="a"),
          vertical_muscle(40.0, x=-10.0, pcsa=2.0, max_stress=40.0, name="b"),
          vertical_muscle(50.0, x=0.0, pcsa=1.0, max_stress=40.0, name="c"),
          vertical_muscle(20.0, x=-15.0, pcsa=1.0, max_stress=40.0, name="d"),
          vertical_muscle(70.0, x=2.0, pcsa=1.0, max_stress=40.0, name="e")]
    return invstat.model_from_dict(hinge_dict(ms, bite=bite))


def duplicated_model():
    """Two muscles on one line of action (a muscle split in two heads) and a third, all behind
    the bite: nonzero optimal reactions, and the heads' split is free (tied, non-unique); the
    minimum-norm forces share it equally."""
    ms = [vertical_muscle(30.0, x=10.0, pcsa=10.0, max_stress=40.0, name="head1"),
          vertical_muscle(30.0, x=10.0, pcsa=20.0, max_stress=40.0, name="head2"),
          vertical_muscle(20.0, x=-10.0, pcsa=10.0, max_stress=40.0, name="other")]
    return invstat.model_from_dict(hinge_dict(ms, bite=150.0))


@pytest.mark.parametrize("options", [{}, {"upper_bounds": True}])
def test_tie_break_equals_highs(options):
    """The exact minimum-norm forces of min_joint_reaction, by solve() on the compiled route
    and on the reference route (backend="clarabel", the same exact tie-break from Clarabel's
    point), equal an independent HiGHS QP + QP computation to 1e-10 of the largest force: a
    zero-reaction optimum with a two-dimensional optimal set (non-unique, two bites), a muscle
    split in two heads (non-unique, nonzero reactions) and the default model at three plans
    (unique optima)."""
    cases = [(tied_model(), {}), (tied_model(140.0), {}), (duplicated_model(), {})]
    default = invstat.load_model("default")
    cases += [(default, {"dtr": dtr, "drot": drot}) for dtr, drot in
              ((-6.0, -3.0), (0.0, 0.0), (4.5, 2.0))]
    flags = []
    for model, plan in cases:
        cp, eq = problem(model, NAME, options)
        lp = cp.compiled_lp
        assert lp is not None and lp.quadratic
        p = eq.parameter_vector(plan)
        res = invstat.solve(model, NAME, plan=plan, options=options)
        ref = invstat.solve(model, NAME, plan=plan, options={**options, "backend": "clarabel"})
        F = highs_min_norm_qp(lp, p)
        scale = max(float(np.max(np.abs(F))), 1.0)
        assert res.solver == "active_set" and ref.solver == "clarabel"
        assert np.max(np.abs(res.x - F)) <= TIE_RTOL * scale, (plan, res.x, F)
        if ref.tie_break is not None:  # the exact tie-break decided the reference's point
            assert np.max(np.abs(ref.x - F)) <= TIE_RTOL * scale, (plan, ref.x, F)
        assert res.nonunique == ref.nonunique
        assert (res.tie_break is None) == (ref.tie_break is None)
        flags.append(res.nonunique)
    assert flags[:3] == [True, True, True] and not any(flags[3:])


def test_nonunique_ranges():
    """The zero-reaction optimum: the force ranges over the exact optimal set ({F >= 0 : the
    bite carried by the muscles alone}) are wide for the muscles that trade load, and the
    minimum-norm point lies inside them."""
    model = tied_model()
    res = invstat.solve(model, NAME)
    assert res.nonunique and res.tie_break is not None
    assert res.fun == pytest.approx(0.0, abs=1e-12)
    ranges = res.tie_break.force_ranges
    widths = {m: hi - lo for m, (lo, hi) in ranges.items()}
    assert max(widths.values()) > 1.0
    for m, F in zip(model.muscles, res.x, strict=True):
        lo, hi = ranges[m]
        assert lo - 1e-9 <= F <= hi + 1e-9


def fallback_model():
    muscles = [vertical_muscle(30.0, x=10.0, pcsa=2.0, max_stress=40.0),
               vertical_muscle(30.0, x=-10.0, pcsa=2.0, max_stress=40.0),
               vertical_muscle(12.0, x=0.0, pcsa=3.0, max_stress=40.0)]
    return invstat.model_from_dict(hinge_dict(muscles, bite=200.0))


def test_fallback_counted_and_equal_to_reference():
    """Cases built to fail the certificate: the third muscle's moment arm 1e-7 and 3e-7
    (relative) below the other two muscles' 30 mm, where its optimal force changes from zero
    to positive: its tension row's multiplier is positive but far below the DEGENERATE_RTOL
    share of a strongly active row, so the face's stationarity cannot be certified. Between
    them certified cases (clear arms, the exact 30 mm, just above it). Every uncertified case is
    counted in CaseResults.fallback and its answer is the reference backend's."""
    model = fallback_model()
    key = "muscles.m2.insertion.y"
    arms = np.array([29.0, 30 * (1 - 1e-7), 30.0, 30 * (1 + 1e-7), 31.0, 30 * (1 - 3e-7), 25.0])
    built_to_fail = np.array([False, True, False, False, False, True, False])
    assert_fallback(model, NAME, key, arms, built_to_fail)


def test_a_batch_remembers_the_cases_it_could_not_certify():
    """The batch's failed attempt at a case is remembered with the row-set pairs it tried:
    re-solving that case alone (the batch's fallback) skips the attempt and gives what a fresh
    compiled problem gives; a pair kept since then makes it try again."""
    from invstat.problem import CompiledOptimisation

    def fresh(criterion):  # a compiled problem of its own, outside the cache
        return CompiledOptimisation(criterion, eq, criterion.formulate(eq))

    model = fallback_model()
    key = "muscles.m2.insertion.y"
    arms = np.array([29.0, 30 * (1 - 1e-7), 31.0])
    cached, eq = problem(model, NAME)
    cp = fresh(cached.criterion)  # the test adds a row-set pair below
    lp = cp.compiled_lp
    chunk = CaseChunk((eq.index(key),), (key,), eq.parameter_vector(), arms[:, None])
    assert cp.solve_many(chunk).fallback == 1
    p = chunk.parameters(1)
    known = lp.open_attempt(p)
    assert known is not None and not known[0].certified[0]
    assert lp.open_attempt(chunk.parameters(0)) is None  # certified cases are not kept
    again = cp.solve(p)
    other = fresh(cached.criterion)  # nothing remembered
    assert other.compiled_lp.open_attempt(p) is None
    new = other.solve(p)
    np.testing.assert_array_equal(again.x, new.x)
    assert (again.status, again.solver, again.nonunique, again.message) == (
        new.status, new.solver, new.nonunique, new.message)
    assert again.tie_break == new.tie_break
    # a pair the batch did not try on it: the attempt is not known any more
    S, W = np.zeros(lp.m, bool), np.zeros(lp.m, bool)
    S[0], W[-1] = True, True
    assert S.tobytes() + W.tobytes() not in {a.tobytes() + b.tobytes()
                                              for a, b in lp.guesses()}
    lp.remember(S, W)
    assert lp.open_attempt(p) is None


def test_batch_jacobians_ties():
    """Ties: the muscle split in two heads (the minimum-norm split, kept by the bite magnitude,
    split by moving one head's insertion: NaN, as sensitivity reports it) and the
    zero-reaction optimum (a two-dimensional optimal set, kept by the bite's magnitude and
    position): batch equals sensitivity; the finite entries at the base bite equal central
    differences of the minimum-norm forces."""
    for model, wrt, split in ((duplicated_model(),
                               ["loads.bite.magnitude", "muscles.head1.insertion.y"], True),
                              (tied_model(), ["loads.bite.magnitude", "loads.bite.point.y"],
                               False)):
        X = np.array([[0.9], [1.0], [1.1]]) * model.loads["bite"].magnitude
        _, J = invstat.jacobian_batch(model, NAME, X, keys=["loads.bite.magnitude"], wrt=wrt)
        n = len(model.muscles)
        J = J.to_numpy().reshape(len(X), n, len(wrt))
        for i, b in enumerate(X[:, 0]):
            s = invstat.sensitivity(model, NAME, params=wrt,
                                    values={"loads.bite.magnitude": float(b)})
            Js = np.asarray(s.jacobian).reshape(n, len(wrt))
            np.testing.assert_array_equal(np.isnan(J[i]), np.isnan(Js))
            np.testing.assert_allclose(J[i], Js, rtol=0, atol=1e-10 * np.nanmax(np.abs(Js)),
                                       equal_nan=True)
        assert np.isfinite(J[:, :, 0]).all()  # the bite magnitude keeps every tie
        assert np.isnan(J[:, :, 1]).any() == split
        for j, key in enumerate(wrt):
            if np.isnan(J[1][:, j]).any():
                continue
            fd = central_difference(model, NAME, {}, key, 1e-4)
            np.testing.assert_allclose(J[1][:, j], fd, rtol=1e-6,
                                       atol=1e-6 * max(1.0, float(np.max(np.abs(fd)))))


def test_sparse_hessian_products_equal_dense():
    """A Hessian kept as its structural nonzeros (min_joint_reaction's 3 x 3 block per joint)
    gives the products of the dense matrix: ``H x``, ``H X``, the gradient and scale, the
    reduced Hessian on the free variables, and the dense matrix itself; ``take`` keeps it."""
    rng = np.random.default_rng(5)
    c, nx, m = 7, 9, 4
    rows = np.repeat(np.arange(3, 9), 3)
    cols = np.concatenate([np.tile(np.arange(3, 6), 3), np.tile(np.arange(6, 9), 3)])
    hnz = rng.standard_normal((c, rows.size))
    dense = np.zeros((c, nx, nx))
    dense[:, rows, cols] = hnz
    base = dict(q=rng.standard_normal((c, nx)), E=rng.standard_normal((c, 2, nx)),
                e=rng.standard_normal((c, 2)), C=rng.standard_normal((c, m, nx)),
                c=rng.standard_normal((c, m)))
    sparse = LPData(**base, hnz=hnz, hpattern=(rows, cols))
    full = LPData(**base, hess=dense)
    assert sparse.quadratic and full.quadratic and not LPData(**base).quadratic
    x = rng.standard_normal((c, nx))
    X = rng.standard_normal((c, nx, 3))
    free = np.array([0, 2, 4, 5, 7, 8])
    N = rng.standard_normal((c, free.size, 2))
    for got, want in ((sparse.hess_times(x), full.hess_times(x)),
                      (sparse.hess_times(X), full.hess_times(X)),
                      (sparse.gradient(x), full.gradient(x)),
                      (sparse.gradient_scale(x), full.gradient_scale(x)),
                      (sparse.reduced_hessian(free, N), full.reduced_hessian(free, N)),
                      (sparse.hmax, full.hmax)):
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(sparse.H, dense)
    part = sparse.take([1, 4])
    want = np.einsum("cij,cj->ci", dense[[1, 4]], x[[1, 4]])
    np.testing.assert_allclose(part.hess_times(x[[1, 4]]), want, rtol=1e-14, atol=1e-14)
