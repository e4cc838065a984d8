"""The active set of an optimum and Newton's method on its KKT conditions (written once).

At a solution ``x*`` of

    minimise f(x, p)   subject to   g_E(x, p) = 0,  g_I(x, p) >= 0,  cones

with multipliers ``y`` (``grad f = J_E^T y_E + J_I^T y_I + ...``, ``y_I >= 0``), a row is

* **active** when its value is within ``tolerances.ACTIVE_RTOL`` of zero relative to the row's
  scale ``max(1, |row|_1 max(1, |x|_inf))`` (:func:`row_scales`);
* **near-active** within ``tolerances.NEAR_ACTIVE_RTOL``: an interior-point solver reaches a
  degenerate bound only to ~sqrt of its tolerance, so its multiplier decides (kept active unless
  the multiplier is clearly negative);
* **degenerate** when active with a multiplier whose share of stationarity ``|y_i| |row|_1`` is
  below ``tolerances.DEGENERATE_RTOL`` of :func:`multiplier_scale` (the derivative is one-sided
  there, and the optimal set may extend along the row).

:func:`identify` applies that rule (the polish, the uniqueness test and the sensitivities all
use it), :func:`newton` runs Newton's method on the KKT conditions of one active set of the
affine rows, and :func:`polish` refines a solver's optimum to a verified KKT point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from invstat import tolerances as tol

__all__ = ["ActiveSet", "KKTFunctions", "Polished", "constraint_rows", "identify",
           "multiplier_scale", "newton", "polish", "row_multipliers", "row_scales"]


class KKTFunctions:
    """CasADi functions of a formulation's objective and affine constraint rows (built once).

    Attributes
    ----------
    f, g, H : casadi.Function
        ``(x, p)`` -> objective, gradient, Hessian.
    E, C : casadi.Function
        ``(x, p)`` -> (Jacobian, value) of the stacked ``zero`` rows / ``nonneg`` rows.
    EC, fgH : casadi.Function
        The same fused into one call each (casadi call overhead matters in a polish).
    uniqueness : casadi.Function
        ``(x, p)`` -> Hessian, equality Jacobian, inequality Jacobian and values, gradient
        (dense): everything the uniqueness test needs, in one call (mappable).
    """

    def __init__(self, form):
        x, p = form.x, form.p
        e, c = form.equalities, form.inequalities
        f = form.objective
        self.f = ca.Function("f", [x, p], [f])
        self.H = ca.Function("H", [x, p], [ca.hessian(f, x)[0]])
        self.g = ca.Function("g", [x, p], [ca.gradient(f, x)])
        self.E = ca.Function("E", [x, p], [ca.jacobian(e, x), e])
        self.C = ca.Function("C", [x, p], [ca.jacobian(c, x), c])
        self.EC = ca.Function("EC", [x, p], [ca.jacobian(e, x), e, ca.jacobian(c, x), c])
        self.fgH = ca.Function("fgH", [x, p], [f, ca.gradient(f, x), ca.hessian(f, x)[0]])
        self.uniqueness = ca.Function("uniqueness", [x, p], [
            ca.densify(v) for v in (ca.hessian(f, x)[0], ca.jacobian(e, x), ca.jacobian(c, x),
                                    c, ca.gradient(f, x))])


def row_scales(J: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(m,) scale of each constraint row: ``max(1, |J_i|_1 max(1, |x|_inf))``."""
    xscale = max(1.0, float(np.max(np.abs(x), initial=0.0)))
    return np.maximum(1.0, np.sum(np.abs(J), axis=1) * xscale)


def multiplier_scale(grad: np.ndarray, lam: np.ndarray, row_norms: np.ndarray) -> float:
    """The scale of a multiplier's share of stationarity: ``max(|grad f|_inf, max_i |y_i|
    |J_i|_1)`` (at least 1e-300)."""
    share = np.abs(np.asarray(lam, float)) * np.asarray(row_norms, float)
    return max(float(np.max(np.abs(grad), initial=0.0)), float(np.max(share, initial=0.0)),
               1e-300)


def constraint_rows(form) -> list[tuple[str, Any, str, str, int]]:
    """Every scalar constraint row of ``form``: ``(kind, expr, group, label, block)``.

    ``zero`` and ``nonneg`` blocks give one row per entry; a second-order cone ``[t; v]`` gives
    one row ``t - |v| >= 0`` of kind ``soc``.
    """
    out = []
    for bi, b in enumerate(form.blocks):
        if b.kind == "soc":
            out.append(("soc", b.expr[0] - ca.norm_2(b.expr[1:]), b.group,
                        b.labels[0] if b.labels else b.group, bi))
            continue
        n = int(b.expr.numel())
        labels = list(b.labels) if len(b.labels) == n else [b.group] * n
        for i in range(n):
            out.append((b.kind, b.expr[i], b.group, labels[i], bi))
    return out


def row_multipliers(form, y) -> np.ndarray:
    """The multiplier of every row of :func:`constraint_rows` from the stacked block
    multipliers ``y``: a cone's row gets ``z_0`` (``z = y_0 grad(t - |v|)`` on its boundary)."""
    y = np.asarray(y, float).ravel()
    out, r0 = [], 0
    for b in form.blocks:
        d = int(b.expr.numel())
        out.extend(y[r0:r0 + 1] if b.kind == "soc" else y[r0:r0 + d])
        r0 += d
    return np.asarray(out, float)


@dataclass(frozen=True)
class ActiveSet:
    """The active set at a point (indices into :func:`constraint_rows`).

    Attributes
    ----------
    active : list of int
        Every ``zero`` row, then the active ``nonneg`` and ``soc`` rows, then the near-active
        ones (row order within each part).
    near : frozenset of int
        The near-active rows among them.
    apex : list of int
        Cones at their apex (``t = |v| = 0``): not differentiable there.
    """

    active: list[int]
    near: frozenset[int]
    apex: list[int]


def identify(kinds, values, multipliers, scales, cone_parts=None, *,
             mult_scale: float = 1.0) -> ActiveSet:
    """The active set (the rule of the module docstring).

    Parameters
    ----------
    kinds : sequence of str
        ``"zero"``, ``"nonneg"`` or ``"soc"`` per row.
    values : (m,) float
        Row values (``t - |v|`` for a cone).
    multipliers : (m,) float
        Row multipliers (:func:`row_multipliers`).
    scales : (m,) float
        Row scales (:func:`row_scales`).
    cone_parts : (m,) float, optional
        ``|v|`` of each cone row (apex test).
    mult_scale : float
        :func:`multiplier_scale`; a near-active row whose multiplier share is below
        ``-DEGENERATE_RTOL`` of it is pulled off its bound (inactive).
    """
    active, near, apex = [], [], []
    for i, (kind, v) in enumerate(zip(kinds, values, strict=True)):
        atol = tol.ACTIVE_RTOL * scales[i]
        if kind == "zero":
            active.append(i)
        elif kind == "nonneg" and v <= atol:
            active.append(i)
        elif kind == "nonneg" and v <= tol.NEAR_ACTIVE_RTOL * scales[i]:
            if not multipliers[i] < -tol.DEGENERATE_RTOL * mult_scale:
                near.append(i)
        elif kind == "soc" and v <= atol:
            if cone_parts is not None and cone_parts[i] <= atol:
                apex.append(i)
            else:
                active.append(i)
    return ActiveSet(active=active + near, near=frozenset(near), apex=apex)


def newton(fns: KKTFunctions, p, x0, S, *, Je, e0, Jc, c0, fgH0=None):
    """Newton's method on the KKT conditions of ``minimise f s.t. the equalities and the rows
    ``S`` of the inequalities are zero`` (affine rows), from ``x0``.

    Parameters
    ----------
    fns : KKTFunctions
    p : (n_p,) float
    x0 : (nx,) float
    S : (n_in,) bool
        The inequality rows held at zero.
    Je, e0, Jc, c0
        Jacobians and values of the equality and inequality rows at ``x0``.
    fgH0 : optional
        ``fns.fgH(x0, p)`` if already evaluated.

    Returns
    -------
    (x, y, steps) or None
        The point, the multipliers ``[y_E; y_S]`` (``grad f = J_E^T y_E + J_S^T y_S``) and
        the steps taken; None if the KKT matrix is singular (``tolerances.KKT_SINGULAR_RCOND``:
        a non-unique optimum or dependent active rows) or not finite.
    """
    nx = x0.size
    xscale = max(1.0, float(np.max(np.abs(x0), initial=0.0)))
    A = np.vstack([Je, Jc[S]])
    m = A.shape[0]
    x = x0  # never modified in place (x = x + dx below)
    y = np.zeros(m)
    steps = 0
    while steps < tol.KKT_ITERATIONS:
        steps += 1
        _, g, H = fgH0 if (fgH0 is not None and x is x0) else fns.fgH(x, p)
        g, H = np.asarray(g, float).ravel(), np.asarray(H, float)
        r = np.concatenate([e0 + Je @ (x - x0), (c0 + Jc @ (x - x0))[S]])
        K = np.block([[H, -A.T], [A, np.zeros((m, m))]])
        if (not np.all(np.isfinite(K))
                or np.linalg.cond(K) * tol.KKT_SINGULAR_RCOND > 1.0):
            return None
        sol = np.linalg.solve(K, -np.concatenate([g, r]))
        dx, y = sol[:nx], sol[nx:]
        x = x + dx
        if float(np.max(np.abs(dx), initial=0.0)) <= 1e-15 * xscale:
            break
    return x, y, steps


@dataclass(frozen=True)
class Polished:
    """A solver's optimum refined on its active set and verified (:func:`polish`).

    Attributes
    ----------
    x : (nx,) float
    multipliers : (n_multipliers,) float
        Stacked by block (the formulation's order).
    active : list of str
        ``"group:label"`` of the active inequality rows.
    kkt_residual : float
        max of the relative stationarity and primal residuals.
    iterations : int
    """

    x: np.ndarray
    multipliers: np.ndarray
    active: list[str]
    kkt_residual: float
    iterations: int


def polish(form, fns: KKTFunctions, p, x) -> Polished | None:
    """Refine an optimum on its active set; None unless the result is a verified KKT point.

    Interior-point solvers stop short of exactness where a bound is degenerate (active with
    a zero multiplier, e.g. an idle muscle of zero moment arm under ``(F/A)^3``, whose curvature
    vanishes at ``F = 0``): the iterate then creeps to the bound and the solver ends at an
    "acceptable" point or leaves the equilibrium a little off. Here the near-active rows
    (``tolerances.NEAR_ACTIVE_RTOL`` of their scale) are taken as active and :func:`newton` is
    run on the KKT conditions of ``minimise f subject to the equalities and the active rows = 0``
    (one step for a quadratic objective); the active set is corrected (a violated row added, a
    row with a negative multiplier dropped) until the point meets every KKT condition of the
    full problem to ``tolerances.KKT_RTOL``: stationarity, equalities, inequalities, multiplier
    signs (complementarity holds by construction). A singular KKT matrix (a non-unique optimum,
    a degenerate vertex) or a second-order cone gives None: the solver's point is kept.
    """
    if "soc" in form.cone_kinds:
        return None
    x0 = np.asarray(x, float)
    if not np.all(np.isfinite(x0)):
        return None
    Je, e0, Jc, c0 = (np.asarray(ca.DM(v), float) for v in fns.EC(x0, p))
    e0, c0 = e0.ravel(), c0.ravel()
    Je, Jc = Je.reshape(e0.size, -1), Jc.reshape(c0.size, -1)
    xscale = max(1.0, float(np.max(np.abs(x0), initial=0.0)))
    scale = row_scales(Jc, x0)
    bscale = 1.0 + float(np.max(np.abs(np.concatenate([Je @ x0 - e0, Jc @ x0 - c0])),
                                initial=0.0))
    fgH0 = fns.fgH(x0, p)
    f0 = float(fgH0[0])
    rt = tol.KKT_RTOL
    S = c0 <= tol.NEAR_ACTIVE_RTOL * scale
    for _ in range(c0.size + 2):
        out = newton(fns, p, x0, S, Je=Je, e0=e0, Jc=Jc, c0=c0, fgH0=fgH0)
        if out is None:
            return None
        xn, y, it = out
        c = c0 + Jc @ (xn - x0)
        violated = ~S & (c < -rt * scale)
        if violated.any():
            S = S | violated
            continue
        z = y[e0.size:]
        fx, g, _ = fns.fgH(xn, p)
        g = np.asarray(g, float).ravel()
        gscale = 1.0 + float(np.max(np.abs(g), initial=0.0))
        if z.size and float(z.min()) < -rt * gscale:
            S[np.flatnonzero(S)[int(np.argmin(z))]] = False
            continue
        A = np.vstack([Je, Jc[S]])
        stat = float(np.max(np.abs(g - A.T @ y), initial=0.0)) / gscale
        prim = float(np.max(np.abs(e0 + Je @ (xn - x0)), initial=0.0)) / bscale
        f = float(fx)
        # convexity: f(x0) >= f(x) + g.(x0 - x) = f(x) + y_e.e(x0) + z.c_S(x0), so a KKT point
        # of a convex problem is at most this above the (slightly infeasible) solver point
        allowed = (f0 + abs(float(y[:e0.size] @ e0)) + float(z @ np.maximum(-c0[S], 0.0))
                   + 1e-9 * (1.0 + abs(f0)))
        if (stat > rt or prim > rt or not math.isfinite(f) or f > allowed
                or float(np.max(np.abs(xn - x0), initial=0.0))
                > tol.POLISH_MAX_STEP_RTOL * xscale):
            return None
        z_in = np.zeros(c0.size)
        z_in[S] = z
        labels = form.inequality_labels
        return Polished(x=xn, multipliers=form.multipliers_from_kinds(y[:e0.size], z_in),
                        active=[labels[i] for i in np.flatnonzero(S)],
                        kkt_residual=max(stat, prim), iterations=it)
    return None
