"""Condylar loads from the statics: joint normals, the indeterminate reaction directions of a
model, whether a criterion's optimum fixes their split, and reactions of many cases.

The quantities and their meaning are in :mod:`invstat.condylar`; this module supplies what only
the :class:`~invstat.statics.equilibrium.Equilibrium` knows (the null space of the support
matrix ``A_R`` at a parameter vector).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from invstat import tolerances as tol
from invstat.condylar import CondylarLoads, build_condylar_loads
from invstat.model.model import Model

__all__ = ["condylar_loads", "joint_normals", "null_directions", "reaction_function",
           "split_of_solution"]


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
_SPLIT_FUNCTIONS: dict[int, tuple[Any, tuple[ca.Function, np.ndarray]]] = {}


def _split_function(form) -> tuple[ca.Function, np.ndarray]:
    """``(x, p) -> (constraint rows, objective gradient, objective Hessian)`` and the kind of
    each row (0: ``== 0``, 1: ``>= 0``; a cone is one row ``t - |v|``), cached per formulation."""
    hit = _SPLIT_FUNCTIONS.get(id(form))
    if hit is not None and hit[0] is form:
        return hit[1]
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
    fun = ca.Function("split", [x, form.p], [g, ca.gradient(form.objective, x),
                                              ca.hessian(form.objective, x)[0]])
    out = (fun, np.array(kinds, int))
    _SPLIT_FUNCTIONS[id(form)] = (form, out)
    if len(_SPLIT_FUNCTIONS) > 64:
        _SPLIT_FUNCTIONS.pop(next(iter(_SPLIT_FUNCTIONS)))
    return out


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
    if form.reaction_index is None:
        return "minimum_norm"
    s = eq.numeric(p)
    m = s.A_R.shape[1]
    if m <= eq.rank:
        # a shared guide reaction (eminence supports on one line) is split equally: the
        # minimum-norm split, whatever the criterion
        return "minimum_norm" if eq.column_shares else "criterion"
    _, _, vt = np.linalg.svd(s.A_R)
    Z = vt[eq.rank:].T
    fun, kinds = _split_function(form)
    x = np.asarray(x, float)
    r = x[np.asarray(form.reaction_index)]
    scale = max(1.0, float(np.max(np.abs(r), initial=0.0)))
    step = tol.CONDYLAR_SPLIT_STEP_RTOL * scale
    g0, grad, H = (np.asarray(v, float) for v in fun(x, p))
    g0 = g0.ravel()
    grad = grad.ravel()
    gs = max(1.0, float(np.max(np.abs(grad), initial=0.0)))
    hs = max(1.0, float(np.max(np.abs(H), initial=0.0)))
    viol = tol.CONDYLAR_SPLIT_FEASIBILITY_RTOL * scale
    for j in range(Z.shape[1]):
        dx = np.zeros_like(x)
        dx[np.asarray(form.reaction_index)] = Z[:, j]
        if float(dx @ H @ dx) > tol.CONDYLAR_SPLIT_CURVATURE_RTOL * hs:
            continue  # strictly convex along the line: one minimiser
        slope = float(grad @ dx)
        open_side = False
        for sign in (1.0, -1.0):
            if sign * slope > tol.CONDYLAR_SPLIT_SLOPE_RTOL * gs:
                continue  # the objective rises that way
            gv = np.asarray(fun(x + sign * step * dx, p)[0], float).ravel()
            ok_eq = np.all(np.abs(gv[kinds == 0] - g0[kinds == 0]) <= viol)
            # a row may already sit a solver tolerance below zero: only a worsening counts
            ok_in = np.all(gv[kinds == 1] >= np.minimum(g0[kinds == 1], 0.0) - viol)
            if ok_eq and ok_in:
                open_side = True
                break
        if open_side:
            return "solver"
    return "criterion"


# -- many cases -------------------------------------------------------------------------------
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
