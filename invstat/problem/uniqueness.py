"""Is the optimum unique in the muscle forces, and which one to report when it is not.

Uniqueness test
    Two optima ``x1, x2`` of a convex programme share ``P x`` (``P`` the objective's Hessian),
    meet the equalities, and keep at zero every inequality row whose multiplier is positive
    (``grad f . (x2 - x1) = sum_i y_i g_i(x2) = 0`` with every term >= 0). So ``d = x2 - x1``
    solves ``J_E d = 0, P d = 0, J_i d = 0`` for the strongly active rows ``i`` (active with a
    multiplier above ``tolerances.DEGENERATE_RTOL`` of its scale, :mod:`invstat.problem.kkt`).
    When no such direction has a force part, ``F`` is unique (:func:`may_be_nonunique` is
    False) and no tie-break stage is run. (The Hessian alone is not enough: ``min_joint_
    reaction``'s objective has no force term, yet the equilibrium can pin ``F``; the strongly
    active rows pin the forces of an LP vertex whose multipliers are positive, e.g. a muscle
    of small moment arm at the common activation of ``min_max_activation``.)
Exact tie-break (linear objectives, and quadratic ones with no force term in the Hessian;
no cones: :class:`ExactTieBreak`)
    The optimal set of an LP is exactly ``O = {feasible x : the rows with a positive optimal
    multiplier are at zero}`` (complementary slackness, for the multipliers of any optimal
    dual); the reported point is the unique minimiser of ``|F|^2`` over ``O``, nothing relaxed.
    For a convex QP ``1/2 x^T H x + q^T x`` every optimum has the same ``H x`` (``d^T H d =
    0`` along the segment between two optima) and the same gradient ``g = H x* + q``; for a
    feasible ``x`` with ``H x = H x*``, ``f(x) - f(x*) = g^T (x - x*) = sum_i z_i (C_i x +
    c_i)`` (stationarity, complementarity at ``x*``), so ``O = {feasible x : H x = H x*, the
    rows with a positive multiplier at zero}`` (equivalently ``q^T x = q^T x*``), exactly.
    It is computed by :class:`~invstat.problem.backends.active_set.ActiveSetProblem` on the
    row sets of a solver's point (:meth:`ExactTieBreak.from_point`), or on row sets certified
    for a neighbouring case (the compiled solver): one definition, one computation, every
    route. The ``nonunique`` flag is the active-set solver's (the tangent cone of ``O`` followed
    until a row binds, above ``tolerances.NONUNIQUE_RTOL`` of the largest force); ``solve()``
    adds the range of every force over ``O`` (:meth:`ExactTieBreak.ranges`, ``2 n`` Clarabel
    LPs on the exact face).
Relaxed tie-break (quadratic objectives, cones, or where the exact one is not certified)
    For a linear or quadratic objective the optimal set is the polyhedron (or conic set)
    ``{feasible x : P (x - x*) = 0, grad f(x*)^T (x - x*) <= 0}``, relaxed by
    ``tolerances.FACE_RTOL`` (:func:`face_blocks`); the second stage (``tie_break="min_norm"``)
    minimises ``|F|^2`` over it, which has exactly one solution, and the range of every ``F_i``
    over the set is computed (``2 n`` small LPs; a batch measures the width along one fixed
    direction instead, 2 LPs). The result is flagged ``nonunique`` when a range exceeds
    ``tolerances.NONUNIQUE_RTOL`` times the largest force.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from invstat import status as st
from invstat import tolerances as tol
from invstat.problem.backends import ClarabelProblem, get_backend
from invstat.problem.backends.active_set import ActiveSetProblem, FaceSolutions
from invstat.problem.formulation import Block, Formulation
from invstat.problem.kkt import KKTFunctions, multiplier_scale, row_scales

__all__ = ["ExactTieBreak", "TieBreakStage", "face_blocks", "face_parameters", "force_ranges",
           "hessian_may_tie",
           "may_be_nonunique", "uniqueness_pieces", "width_direction"]


def face_blocks(form: Formulation):
    """The optimal-set pieces: extra parameters ``[x*; eps_f; eps_P]`` and blocks in them."""
    x = form.x
    nx = form.nx
    xs = ca.SX.sym("x_star", nx)
    eps_f = ca.SX.sym("eps_f")
    eps_P = ca.SX.sym("eps_P")
    H = ca.substitute(ca.hessian(form.objective, x)[0], x, xs)
    g = ca.substitute(ca.gradient(form.objective, x), x, xs)
    d = x - xs
    blocks = [Block("nonneg", eps_f - ca.dot(g, d), "face", ("objective",))]
    if form.objective_class != "linear":
        Hd = H @ d
        blocks += [Block("nonneg", eps_P - Hd, "face"), Block("nonneg", eps_P + Hd, "face")]
    return ca.vertcat(xs, eps_f, eps_P), blocks


def face_parameters(H: np.ndarray, p, xs, fun) -> np.ndarray:
    """The second stage's parameter vector ``[p; x*; eps_f; eps_P]`` (``H`` at ``x*``)."""
    Px = np.asarray(H, float) @ xs
    eps_f = tol.FACE_RTOL * (1.0 + abs(fun))
    eps_P = tol.FACE_RTOL * (1.0 + float(np.max(np.abs(Px), initial=0.0)))
    return np.concatenate([np.asarray(p, float), xs, [eps_f, eps_P]])


def hessian_may_tie(H: np.ndarray, force_index) -> bool:
    """Prefilter of :func:`may_be_nonunique` from the Hessian alone (cheap, conservative): a
    direction two optima may differ by lies in its null space, so where that null space has no
    force part (e.g. a strictly convex objective in F) the optimum is unique. The threshold
    (1e-3 of the largest eigenvalue) is far above the exact test's, so that no direction the
    exact test calls null escapes."""
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    scale = max(float(np.max(np.abs(w), initial=0.0)), 1e-300)
    null = V[:, w <= 1e-3 * scale]
    return bool(null.size and np.max(np.abs(null[force_index, :]), initial=0.0) > 1e-6)


def uniqueness_pieces(fns: KKTFunctions, P: np.ndarray, X: np.ndarray) -> list[tuple]:
    """What :func:`may_be_nonunique` needs at many cases (columns of ``P``, rows of ``X``), from
    one mapped call: ``(H, J_eq, J_in, c_in, grad)`` per case."""
    c = P.shape[1]
    f = fns.uniqueness
    outs = [v.full() for v in (f.map(c)(X.T, P) if c > 1 else f(X[0], P[:, 0]))]
    return [tuple(o[:, j * (o.shape[1] // c):(j + 1) * (o.shape[1] // c)] for o in outs)
            for j in range(c)]


def may_be_nonunique(form: Formulation, fns: KKTFunctions, p, xs, multipliers,
                     pieces: tuple | None = None) -> bool:
    """False when every optimum has the same ``F`` (see the module docstring).

    Parameters
    ----------
    form, fns
        The formulation and its functions.
    p : (n_p,) float
    xs : (nx,) float
        An optimum.
    multipliers : (n_multipliers,) float
        Its multipliers, stacked by block (NaN: unknown, only the equalities are used).
    pieces : tuple, optional
        :func:`uniqueness_pieces` of this case, if already evaluated.
    """
    if pieces is None:
        pieces = tuple(v.full() for v in fns.uniqueness(xs, p))
    H, Je, Jc, c, g = pieces
    c = c.ravel()
    Je, Jc = Je.reshape(-1, form.nx), Jc.reshape(c.size, form.nx)
    _, z = form.kind_multipliers(multipliers)
    rows = [0.5 * (H + H.T), Je]
    if c.size and np.all(np.isfinite(z)):
        norms = np.sum(np.abs(Jc), axis=1)
        g = g.ravel()
        scale = multiplier_scale(g, z, norms)
        strong = ((c <= tol.NEAR_ACTIVE_RTOL * row_scales(Jc, xs))
                  & (z * norms > tol.DEGENERATE_RTOL * scale))
        rows.append(Jc[strong])
    rows = [b / m for b in rows if b.size and (m := float(np.max(np.abs(b), initial=0.0))) > 0]
    if not rows:
        return True
    M = np.vstack(rows)
    _, sv, Vt = np.linalg.svd(M, full_matrices=True)
    rank = int(np.sum(sv > tol.NONUNIQUE_NULL_RTOL * sv[0])) if sv.size else 0
    null = Vt[rank:].T
    if null.size == 0:
        return False
    return bool(np.max(np.abs(null[form.force_index, :]), initial=0.0) > 1e-6)


def force_ranges(form: Formulation, ranges, q) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` (n,) N: ``min`` and ``max`` of every force over an optimal set, from a
    compiled range problem (objective ``c . F``, parameters ``q`` ending in ``c``): one
    Clarabel solver for the ``2 n`` LPs, only ``q = +-e_i`` changes between them (NaN where
    one fails)."""
    n = len(form.force_index)
    lo, hi = np.full(n, np.nan), np.full(n, np.nan)
    solver, data = ranges.solver(q)
    for i in range(n):
        for sign, out in ((1.0, lo), (-1.0, hi)):
            qv = np.zeros(form.nx)
            qv[form.force_index[i]] = sign
            r = ranges.resolve(solver, data, q=qv)
            if st.has_solution(r.status):
                out[i] = r.x[form.force_index[i]]
    return lo, hi


def width_direction(n: int) -> np.ndarray:
    """(n,) unit direction of the forces along which a batch measures the optimal set's width
    (fixed, generic: no muscle or symmetric pair is orthogonal to it by construction)."""
    c = np.random.default_rng(20210607).normal(size=n)
    return c / np.linalg.norm(c)


class TieBreakStage:
    """The minimum-norm second stage of one formulation (compiled for Clarabel, once).

    Attributes
    ----------
    stage2 : ClarabelProblem
        ``min |F|^2`` over the (relaxed) optimal set, parameters ``[p; x*; eps_f; eps_P]``.
    ranges : ClarabelProblem
        ``min c . F`` over the same set, parameters ``[p; x*; eps_f; eps_P; c]``.
    """

    solver = "clarabel"

    def __init__(self, form: Formulation, fns: KKTFunctions):
        self.form = form
        self.fns = fns
        extra, blocks = face_blocks(form)
        F = form.x[form.force_index]
        p2 = ca.vertcat(form.p, extra)
        cl = get_backend("clarabel")
        self.stage2 = cl.compile(form.with_blocks(*blocks, objective=ca.sumsqr(F), p=p2))
        cdir = ca.SX.sym("c", len(form.force_index))
        self.ranges = cl.compile(form.with_blocks(*blocks, objective=ca.dot(cdir, F),
                                                  p=ca.vertcat(p2, cdir)))
        self.direction = width_direction(len(form.force_index))

    def solve(self, p, xs, fun):
        """Second stage and force ranges at one case: ``(Solution, lo (n,), hi (n,))``."""
        form = self.form
        q = face_parameters(self.fns.H(xs, p), p, xs, fun)
        s2 = self.stage2.solve(q)
        n = len(form.force_index)
        lo, hi = force_ranges(form, self.ranges, np.concatenate([q, np.zeros(n)]))
        return s2, lo, hi

    def solve_many(self, P: np.ndarray, X: np.ndarray, fun: np.ndarray):
        """Second stage at many cases (columns of ``P``, rows of ``X``).

        Returns
        -------
        x2 : (c, nx) float
            The minimum-norm optima (NaN where the stage failed).
        good : (c,) bool
            The second stage solved.
        nonunique : (c,) bool
            The two ends of the optimal set along :attr:`direction` differ in some force by
            more than ``tolerances.NONUNIQUE_RTOL`` of the largest force: for a
            one-dimensional set (the usual tie) exactly ``invstat.solve``'s flag, for a wider
            set a lower bound of it.
        width_ok : (c,) bool
            Both width LPs solved (else the one-at-a-time solve decides).
        """
        c, nx = P.shape[1], self.form.nx
        H = np.asarray(self.fns.H.map(c)(X.T, P) if c > 1 else self.fns.H(X[0], P[:, 0]),
                       float).reshape(nx, c, nx)
        Q = np.empty((P.shape[0] + nx + 2, c))
        for j in range(c):
            Q[:, j] = face_parameters(H[:, j, :], P[:, j], X[j], fun[j])
        sols = self.stage2.solve_many(np.asfortranarray(Q))
        good = np.array([st.has_solution(s.status) for s in sols], bool)
        x2 = np.array([s.x for s in sols]).reshape(c, nx)
        nonunique = np.zeros(c, bool)
        width_ok = np.zeros(c, bool)
        g = np.flatnonzero(good)
        if g.size:
            Qg = Q[:, g]
            cd = np.repeat(self.direction[:, None], g.size, axis=1)
            lo = self.ranges.solve_many(np.asfortranarray(np.vstack([Qg, cd])))
            hi = self.ranges.solve_many(np.asfortranarray(np.vstack([Qg, -cd])))
            fi = self.form.force_index
            for j, i in enumerate(g):
                if st.has_solution(lo[j].status) and st.has_solution(hi[j].status):
                    width_ok[i] = True
                    width = float(np.max(np.abs(hi[j].x[fi] - lo[j].x[fi]), initial=0.0))
                    scale = max(float(np.max(np.abs(x2[i, fi]), initial=0.0)), 1.0)
                    nonunique[i] = width > tol.NONUNIQUE_RTOL * scale
        return x2, good, nonunique, width_ok


class ExactTieBreak:
    """The exact minimum-norm tie-break of a linear formulation (module docstring).

    Attributes
    ----------
    problem : ActiveSetProblem
        The active-set solver whose :meth:`~ActiveSetProblem.evaluate` defines the point.
    """

    solver = "active_set"

    def __init__(self, form: Formulation, problem: ActiveSetProblem):
        self.form = form
        self.problem = problem
        self._ranges: ClarabelProblem | None = None

    def from_point(self, p, x, multipliers) -> FaceSolutions:
        """The exact tie-break at ``p`` from a solver's optimum ``x`` ((nx,) float) and its
        stacked block multipliers: their row sets (:meth:`ActiveSetProblem.sets_from`),
        refined and certified (:meth:`ActiveSetProblem.refine`); one case. (A batch's failed
        attempt at ``p`` from this very point is that refinement already: it is returned.)"""
        known = self.problem.open_attempt(p)
        if known is not None and np.array_equal(known[1].x, x) and np.array_equal(
                known[1].multipliers, multipliers):
            return known[0]
        d = self.problem.data(np.asarray(p, float)[:, None])
        S, W = self.problem.sets_from(d, np.asarray(x, float), multipliers)
        return self.problem.refine(d, S, W)

    def ranges(self, p, S: np.ndarray, x) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` (n,) N: the range of every force over the exact optimal set (the rows
        ``S`` ((m,) bool) pinned at zero and, for a quadratic objective, ``H x = H x*`` at
        the optimum ``x`` ((nx,) float)), ``2 n`` Clarabel LPs (NaN where one fails)."""
        form = self.form
        n = len(form.force_index)
        if self._ranges is None:
            m = int(form.inequalities.numel())
            sigma = ca.SX.sym("pinned", m)
            xs = ca.SX.sym("x_star", form.nx)
            cdir = ca.SX.sym("c", n)
            F = form.x[form.force_index]
            blocks = [Block("zero", sigma * form.inequalities, "face")]
            if form.objective_class == "quadratic":
                H = ca.hessian(form.objective, form.x)[0]
                blocks.append(Block("zero", H @ (form.x - xs), "face"))
            self._ranges = get_backend("clarabel").compile(form.with_blocks(
                *blocks, objective=ca.dot(cdir, F), p=ca.vertcat(form.p, sigma, xs, cdir)))
        return force_ranges(form, self._ranges, np.concatenate(
            [np.asarray(p, float), np.asarray(S, float), np.asarray(x, float), np.zeros(n)]))
