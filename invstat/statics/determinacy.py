"""Condylar loads from the statics: joint normals, the indeterminate reaction directions of a
model, whether a criterion's optimum fixes their split, and reactions of many cases.

The quantities and their meaning are in :mod:`invstat.condylar`; this module supplies what only
the :class:`~invstat.statics.equilibrium.Equilibrium` knows (the null space of the support
matrix ``A_R`` at a parameter vector).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from invstat import tolerances as tol
from invstat.condylar import CondylarLoads, build_condylar_loads
from invstat.model.model import Model

__all__ = ["condylar_loads", "joint_normals", "null_directions", "reaction_function",
           "reactions_of_solutions", "split_of_solution", "splits_of_solutions"]


def joint_normals(model: Model) -> np.ndarray:
    """The joint normal of every support.

    Returns
    -------
    (n_supports, 3) float, unit, model frame
        In ``model.supports`` order (see :meth:`~invstat.model.model.Support.joint_normal`).
    """
    return np.array([s.joint_normal(model.frame) for s in model.supports.values()],
                    float).reshape(-1, 3)


# -- determinacy ------------------------------------------------------------------------------
def null_directions(eq, p) -> dict[str, np.ndarray]:
    """The statically indeterminate reaction directions of every support.

    Parameters
    ----------
    eq : invstat.statics.Equilibrium
    p : (n_p,) float
        Parameter vector (plan and model parameters).

    Returns
    -------
    dict of str to (3, d) float, N per unit null-space coordinate, model frame
        For each support, the reaction vector of each of the ``d`` orthonormal null-space
        directions of ``A_R`` (zero columns where the support takes no part; ``d = 0`` when the
        reactions are determinate).
    """
    s = eq.numeric(p)
    m = s.A_R.shape[1]
    d = m - eq.rank
    # a reaction shared by several supports (the mediolateral guides of eminence supports on
    # one line, :attr:`Equilibrium.column_shares`): equal and opposite parts of it
    shared = [(share[0], share[k], eq.model.supports[share[0]].directions[j])
              for (_, j), share in eq.column_shares.items() for k in range(1, len(share))]
    out = {name: np.zeros((3, max(d, 0) + len(shared))) for name in eq.model.supports}
    if d > 0:
        _, _, vt = np.linalg.svd(s.A_R)
        Z = vt[eq.rank:].T
        for j in range(d):
            for name, v in eq.support_vectors(Z[:, j], p).items():
                out[name][:, j] = v
    for i, (a, b, direction) in enumerate(shared):
        u = np.asarray(direction, float) / np.sqrt(2.0)
        out[a][:, max(d, 0) + i] = u
        out[b][:, max(d, 0) + i] = -u
    return out


def condylar_loads(eq, p, reactions, *, split: str = "minimum_norm") -> CondylarLoads:
    """The condylar load of every support from its reaction.

    Parameters
    ----------
    eq : invstat.statics.Equilibrium
    p : (n_p,) float
        The parameter vector the reactions belong to.
    reactions : (n_supports, 3) float or mapping of support to (3,), N, model frame
        The force each support exerts on the mandible (e.g. :attr:`invstat.Result.reactions`).
    split : {"minimum_norm", "criterion", "solver"}
        How the reactions' indeterminate part was chosen (see :data:`invstat.condylar.SPLITS`);
        used only for the supports that take part in an indeterminate direction.

    Returns
    -------
    CondylarLoads
    """
    names = list(eq.model.supports)
    if isinstance(reactions, Mapping):
        R = np.array([reactions[n] for n in names], float).reshape(-1, 3)
    else:
        R = np.asarray(reactions, float).reshape(-1, 3)
    return build_condylar_loads(names, R, joint_normals(eq.model), null_directions(eq, p),
                                np.asarray(eq.model.frame.left, float), split=split)


# -- the split of an optimisation criterion -------------------------------------------------
_KEPT: dict[tuple[str, int, Any], tuple[Any, Any]] = {}
_KEPT_LOCK = threading.Lock()


def _kept(kind: str, owner, build: Callable[[], Any], extra: Any = None) -> Any:
    """``build()``, made once per ``owner`` (a formulation, an equilibrium, a function) and
    ``extra``: keyed by ``id(owner)`` and checked by identity (an object that reuses a freed
    id is built anew); at most 192 kept, the oldest out first."""
    key = (kind, id(owner), extra)
    with _KEPT_LOCK:
        hit = _KEPT.get(key)
    if hit is None or hit[0] is not owner:
        hit = (owner, build())
        with _KEPT_LOCK:
            _KEPT[key] = hit
            while len(_KEPT) > 192:
                _KEPT.pop(next(iter(_KEPT)))
    return hit[1]


def _split_function(eq, form) -> tuple[ca.Function, ca.Function, ca.Function, np.ndarray]:
    """``(x, p) -> (objective gradient, objective Hessian)`` in the reaction variables and
    the largest entry of each (all variables), ``(x, p) -> constraint rows``, ``p -> A_R``
    and the kind of each row (0: ``== 0``, 1: ``>= 0``; a cone is one row ``t - |v|``),
    kept per formulation."""
    return _kept("split", form, lambda: _build_split_function(eq, form))


def _build_split_function(eq, form):
    x = form.x
    rows, kinds = [], []
    for b in form.blocks:
        if b.kind == "soc":
            rows.append(b.expr[0] - ca.norm_2(b.expr[1:]))
            kinds.append(1)
        else:
            rows.append(ca.vec(b.expr))
            kinds.extend([0 if b.kind == "zero" else 1] * int(b.expr.numel()))
    g = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    ri = [int(i) for i in form.reaction_index]
    grad = ca.gradient(form.objective, x)
    hess = ca.hessian(form.objective, x)[0]
    # the scales: the largest entries of the whole gradient and Hessian
    curvature = ca.Function("split_curvature", [x, form.p],
                            [ca.densify(grad[ri]), ca.densify(hess[ri, ri]),
                             ca.mmax(ca.fabs(grad)), ca.mmax(ca.fabs(hess))])
    rows_fn = ca.Function("split_rows", [x, form.p], [ca.densify(g)])
    a_r = ca.Function("A_R", [eq.p], [ca.densify(eq.A_R)])
    return curvature, rows_fn, a_r, np.array(kinds, int)


def _mapped(fn: ca.Function, *args: np.ndarray) -> list[np.ndarray]:
    """``fn`` at every column of its arguments (``(rows, c)`` each), one call of its map over
    ``c`` cases through CasADi's buffer interface: one ``(c, rows, cols)`` array per output."""
    c = args[0].shape[1]
    mapped: Any = _kept("map", fn, lambda: fn.map(c) if c > 1 else fn, c)
    buf, evaluate = mapped.buffer()
    # a (rows, c) column-major block is the row-major (c, rows) numpy array
    ins = [np.ascontiguousarray(np.asarray(a, float).T) for a in args]
    for j, a in enumerate(ins):
        buf.set_arg(j, a.data)
    outs = []
    for k in range(fn.n_out()):
        rows, cols = fn.size_out(k)
        o = np.empty((c, cols, rows))  # the cases' (rows, cols) blocks, column-major
        buf.set_res(k, o.data)
        outs.append(o)
    evaluate()
    return [np.swapaxes(o, 1, 2) for o in outs]


def split_of_solution(eq, form, x, p) -> str:
    """Whether an optimum with the reactions as decision variables fixes their split.

    Parameters
    ----------
    eq : invstat.statics.Equilibrium
    form : invstat.problem.formulation.Formulation
        The criterion's formulation (``form.reaction_index`` not None).
    x : (nx,) float
        The optimum (decision variables in ``form.variable_names`` order).
    p : (n_p,) float

    Returns
    -------
    str
        ``"criterion"`` when, along every indeterminate reaction direction (the muscle forces
        kept), the objective rises or a constraint is violated on both sides (see
        :data:`invstat.tolerances.CONDYLAR_SPLIT_STEP_RTOL`); else ``"solver"``;
        ``"minimum_norm"`` for an eliminated formulation.
    """
    x = np.asarray(x, float).reshape(1, -1)
    return splits_of_solutions(eq, form, x, np.asarray(p, float).reshape(-1, 1))[0]


def splits_of_solutions(eq, form, X, P) -> list[str]:
    """:func:`split_of_solution` of many cases (mapped CasADi calls, one rule).

    Parameters
    ----------
    eq : invstat.statics.Equilibrium
    form : invstat.problem.formulation.Formulation
    X : (c, nx) float
        The optima, one row per case (finite).
    P : (n_p, c) float
        Their parameter vectors, one column per case.

    Returns
    -------
    list of str
        The split of every case (see :func:`split_of_solution`).
    """
    X = np.atleast_2d(np.asarray(X, float))
    P = np.asarray(P, float).reshape(eq.p.numel(), -1)
    c = X.shape[0]
    if form.reaction_index is None:
        return ["minimum_norm"] * c
    m = int(eq.A_R.shape[1])
    if m <= eq.rank:
        # a shared guide reaction (eminence supports on one line) is split equally: the
        # minimum-norm split, whatever the criterion
        return ["minimum_norm" if eq.column_shares else "criterion"] * c
    if c == 0:
        return []
    curvature, rows_fn, a_r, kinds = _split_function(eq, form)
    ri = np.asarray(form.reaction_index)
    (A,) = _mapped(a_r, P)
    _, _, vt = np.linalg.svd(A)
    Z = np.swapaxes(vt[:, eq.rank:, :], 1, 2)  # (c, m, d): the null space of every A_R
    scale = np.maximum(1.0, np.max(np.abs(X[:, ri]), axis=1, initial=0.0))
    step = tol.CONDYLAR_SPLIT_STEP_RTOL * scale
    # the objective's slope and curvature in the reaction variables (dx is zero elsewhere)
    grad, H, gmax, hmax = _mapped(curvature, X.T, P)
    grad = grad[:, :, 0]
    gs = np.maximum(1.0, gmax[:, 0, 0])
    hs = np.maximum(1.0, hmax[:, 0, 0])
    viol = tol.CONDYLAR_SPLIT_FEASIBILITY_RTOL * scale
    solver = np.zeros(c, bool)
    eqs, ins = kinds == 0, kinds == 1
    g0 = None
    for j in range(Z.shape[2]):
        z = Z[:, :, j]
        curv = np.einsum("ci,cij,cj->c", z, H, z)
        # strictly convex along the line: one minimiser
        flat = ~solver & ~(curv > tol.CONDYLAR_SPLIT_CURVATURE_RTOL * hs)
        if not flat.any():
            continue
        slope = np.einsum("ci,ci->c", grad, z)
        if g0 is None:
            g0 = _mapped(rows_fn, X.T, P)[0][:, :, 0]
        dx = np.zeros_like(X)
        dx[:, ri] = z
        for sign in (1.0, -1.0):
            # not where the objective rises that way
            rows = np.flatnonzero(flat & ~solver
                                  & ~(sign * slope > tol.CONDYLAR_SPLIT_SLOPE_RTOL * gs))
            if not rows.size:
                continue
            xs = X[rows] + sign * step[rows, None] * dx[rows]
            gv = _mapped(rows_fn, xs.T, P[:, rows])[0][:, :, 0]
            v = viol[rows, None]
            ok_eq = np.all(np.abs(gv[:, eqs] - g0[rows][:, eqs]) <= v, axis=1)
            # a row may already sit a solver tolerance below zero: only a worsening counts
            ok_in = np.all(gv[:, ins] >= np.minimum(g0[rows][:, ins], 0.0) - v, axis=1)
            solver[rows[ok_eq & ok_in]] = True
    return ["solver" if s else "criterion" for s in solver]


# -- many cases -------------------------------------------------------------------------------
def reactions_of_solutions(eq, r, P) -> np.ndarray:
    """The reaction of every support from given reaction scalars, for many cases.

    Parameters
    ----------
    eq : invstat.statics.Equilibrium
    r : (c, m) float
        One row of reaction scalars per case (e.g. a criterion's reaction variables), one
        column per column of ``A_R`` (:attr:`~invstat.statics.Equilibrium.support_columns`).
    P : (n_p, c) float
        The parameter vector of every case, one column each.

    Returns
    -------
    (c, n_supports, 3) float, N, model frame
        What :meth:`~invstat.statics.Equilibrium.support_vectors` gives case by case.
    """
    def build() -> ca.Function:
        rs = ca.SX.sym("r", int(eq.A_R.shape[1]))
        _, comps = eq.support_vector_expression(rs)
        return ca.Function("support_vectors", [rs, eq.p], [ca.densify(comps)])

    fn = _kept("reactions", eq, build)
    r = np.atleast_2d(np.asarray(r, float))
    if r.shape[0] == 0:
        return np.zeros((0, len(eq.model.supports), 3))
    (out,) = _mapped(fn, r.T, np.asarray(P, float).reshape(eq.p.numel(), -1))
    return out.reshape(r.shape[0], len(eq.model.supports), 3)


def reaction_function(eq, names: Sequence[str], base) -> ca.Function:
    """Minimum-norm reactions of many cases as one CasADi function.

    Parameters
    ----------
    eq : invstat.statics.Equilibrium
    names : sequence of str
        The entries of ``p`` that vary between cases (plan keys, model-parameter names).
    base : (n_p,) float
        The parameter vector every case starts from.

    Returns
    -------
    casadi.Function
        ``(F (n,), values (len(names),)) -> (3 n_supports,)`` reaction components (N, model
        frame, ``SUPPORT.x|y|z`` order); the fixed entries of ``p`` are folded in as constants.
        Map it over cases with ``.map(N)``.
    """
    idx = [eq.index(n) for n in names]
    F = ca.SX.sym("F", eq.n_muscles)
    theta = ca.SX.sym("theta", len(idx))
    p = ca.SX(np.asarray(base, float))
    for j, i in enumerate(idx):
        p[i] = theta[j]
    _, comps = eq.support_vector_expression(eq.reactions(F))
    expr = ca.substitute(comps, eq.p, p)
    return ca.Function("reactions", [F, theta], [expr])
