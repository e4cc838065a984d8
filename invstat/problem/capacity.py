"""Bite-force capacity: the largest bite the muscles can hold within their maximum forces.

For a model whose loads are one bite (:func:`invstat.statics.bite.with_bite` at a total of 1 N,
so the load wrench is ``w1(p)``), the capacity is the linear programme::

    maximise  lam   over F, r, lam
    subject to  A_F F + A_R r + lam w1 = 0          (equilibrium at the pose)
                0 <= F <= Fmax                       (force_length: Fmax f(l), posed lengths)
                r_j >= 0 for the pushing-only supports (unilateral option, as the criteria)
                lam >= 0

solved by Clarabel (the problem layer's :class:`~invstat.problem.formulation.Formulation` and
backend) and then refined to the exact vertex on its active set: the rows Clarabel leaves at a
bound are made exact and the square system solved; the vertex replaces Clarabel's point only if
it is feasible and its multipliers have the signs of an optimum (:func:`vertex`). Where several
force distributions reach the capacity, the minimum-norm one among them is reported (a second
stage, ``min |F|^2`` with ``lam`` held at the capacity) and flagged ``nonunique``.

An unbounded programme means the bite line passes through what the supports hold (e.g. through
the hinge axis): no muscle force is needed, the capacity is infinite, and it is reported so.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from invstat import tolerances as tol
from invstat.problem.backends import get_backend
from invstat.problem.formulation import Block, Formulation, unilateral_columns
from invstat.problem.results import result_from_forces
from invstat.result import Result

__all__ = ["Capacity", "capacity_formulation", "solve_capacity", "vertex"]

#: A bound within this (relative to the row's scale) of zero at Clarabel's point is taken as
#: active when refining to the vertex.
VERTEX_ACTIVE_RTOL = 1e-6
#: Relative difference of the forces of the first and the minimum-norm stage above which the
#: capacity's force distribution is not unique.
NONUNIQUE_RTOL = 1e-6


@dataclass(frozen=True)
class Capacity:
    """The bite-force capacity at one pose (immutable).

    Attributes
    ----------
    magnitude : float, N
        The largest total bite force along the bite direction the muscles can hold (``inf``
        when the bite needs no muscle force; NaN when no bite can be held or the solve failed).
    status : str
        ``"optimal"``, ``"unbounded"``, ``"infeasible"`` or a solver status.
    message : str
    result : Result
        Muscle forces and reactions at the capacity (the loads scaled to it); NaN forces
        without a finite capacity.
    limiting : tuple of str
        Muscles at their maximum force at the capacity.
    fmax : (n,) float, N
        The maximum force of every muscle (force-length scaled where asked).
    nonunique : bool
        Several force distributions reach the capacity; the minimum-norm one is reported.
    info : mapping
        ``vertex`` (whether the exact vertex was found), ``solver`` status words.
    """

    magnitude: float
    status: str
    message: str
    result: Result
    limiting: tuple[str, ...]
    fmax: np.ndarray
    nonunique: bool = False
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def muscle_forces(self) -> dict[str, float]:
        """``{muscle: N}`` at the capacity."""
        return self.result.muscle_forces

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``magnitude``, ``status``, ``message``, ``limiting``, ``fmax`` and the
        :meth:`Result.to_dict` of the forces at the capacity under ``"at_capacity"``."""
        mag = self.magnitude
        return {"magnitude": mag if math.isfinite(mag) else (None if math.isnan(mag)
                                                               else "inf"),
                "status": self.status, "message": self.message,
                "limiting": list(self.limiting), "nonunique": bool(self.nonunique),
                "fmax": dict(zip(self.result.muscle_names, map(float, self.fmax),
                                 strict=True)),
                "at_capacity": self.result.to_dict()}


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def capacity_formulation(eq, *, force_length: bool = False, unilateral="model") -> Formulation:
    """The capacity LP of ``eq`` (loads at a total of 1 N), symbolic in ``eq.p``.

    Decision variables ``x = [F (n) ; r (m) ; lam]``; objective ``-lam``.
    """
    key = ("capacity", bool(force_length), repr(unilateral))
    cache = _CACHE.setdefault(eq, {})
    if key in cache:
        return cache[key]
    n, m = eq.n_muscles, eq.n_reactions
    F = ca.SX.sym("F", n)
    r = ca.SX.sym("r", m)
    lam = ca.SX.sym("lam")
    fmax = eq.fmax_active if force_length else eq.fmax
    muscles = tuple(eq.model.muscles)
    blocks = [Block("zero", eq.A_F @ F + eq.A_R @ r + lam * eq.w, "equilibrium",
                    ("Fx", "Fy", "Fz", "Mx", "My", "Mz")),
              Block("nonneg", F, "tension", muscles),
              Block("nonneg", fmax - F, "upper_bounds", muscles),
              Block("nonneg", ca.vertcat(lam), "capacity", ("lam",))]
    cols = unilateral_columns(eq, unilateral)
    if cols:
        blocks.append(Block("nonneg", ca.vertcat(*[r[j] for j in cols]), "unilateral",
                            tuple(f"{eq.support_columns[j][0]}[{eq.support_columns[j][1]}]"
                                  for j in cols)))
    names = ([f"F[{mu}]" for mu in muscles] + [f"r[{s}][{d}]" for s, d in eq.support_columns]
             + ["lam"])
    form = Formulation(criterion="capacity", x=ca.vertcat(F, r, lam), p=eq.p, objective=-lam,
                       blocks=tuple(blocks), force_index=np.arange(n),
                       reaction_index=np.arange(n, n + m),
                       x0=ca.vertcat(ca.SX.zeros(n + m), ca.SX(0.0)),
                       variable_names=tuple(names))
    cache[key] = form
    return form


def _compiled(eq, form: Formulation, tag: str, build):
    cache = _CACHE.setdefault(eq, {})
    key = ("compiled", tag, id(form))
    if key not in cache:
        cache[key] = (form, build())
    return cache[key][1]


def _rows(form: Formulation, p):
    """Numeric ``(E, e, C, c)``: equality rows ``E x + e = 0`` and inequality rows
    ``C x + c >= 0`` of the (affine) formulation at ``p``."""
    eqs, ins = form.equalities, form.inequalities
    f = ca.Function("rows", [form.x, form.p],
                    [ca.jacobian(eqs, form.x), eqs, ca.jacobian(ins, form.x), ins])
    z = np.zeros(form.nx)
    E, e, C, c = (np.asarray(ca.DM(v), float) for v in f(z, p))
    return E.reshape(-1, form.nx), e.ravel(), C.reshape(-1, form.nx), c.ravel()


def vertex(form: Formulation, p, x) -> np.ndarray | None:
    """The exact vertex of the LP ``min g.x`` (``g`` constant) near a solver point ``x``.

    The inequality rows within :data:`VERTEX_ACTIVE_RTOL` of zero are held at zero and, with
    the equalities, solved for ``x``; the result is returned only if that system is square and
    regular, the point meets every constraint to ``tolerances.POLISH_KKT_RTOL`` (relative),
    and the multipliers of the active rows have the sign of an optimum (so it is a minimiser,
    not just a vertex). Else None.
    """
    x = np.asarray(x, float)
    if not np.all(np.isfinite(x)):
        return None
    E, e, C, c = _rows(form, p)
    g = np.asarray(ca.DM(ca.Function("g", [form.x, form.p],
                                     [ca.gradient(form.objective, form.x)])(x, p)),
                   float).ravel()
    scale = max(1.0, float(np.max(np.abs(x), initial=0.0)))
    val = C @ x + c
    active = np.flatnonzero(val <= VERTEX_ACTIVE_RTOL * np.maximum(
        1.0, np.sum(np.abs(C), axis=1) * scale))
    A = np.vstack([E, C[active]])
    b = -np.concatenate([e, c[active]])
    if A.shape[0] != form.nx or np.linalg.cond(A) * tol.SENSITIVITY_SINGULAR_RCOND > 1.0:
        return None
    xv = np.linalg.solve(A, b)
    rt = tol.POLISH_KKT_RTOL
    bscale = 1.0 + float(np.max(np.abs(b), initial=0.0))
    if float(np.max(np.abs(E @ xv + e), initial=0.0)) > rt * bscale * 1e3:
        return None
    if float(np.min(C @ xv + c, initial=0.0)) < -rt * bscale * 1e3:
        return None
    # optimality: g = E^T y + C_active^T z with z >= 0
    y = np.linalg.solve(A.T, g)
    z = y[E.shape[0]:]
    if z.size and float(z.min()) < -1e-9 * (1.0 + float(np.max(np.abs(g), initial=0.0))):
        return None
    return xv


def solve_capacity(eq, p, *, force_length: bool = False, unilateral="model") -> Capacity:
    """The bite-force capacity of ``eq`` (its loads the bite at a total of 1 N) at ``p``.

    Parameters
    ----------
    eq : invstat.statics.Equilibrium
        Of a model whose loads are the bite (:func:`invstat.statics.bite.with_bite`).
    p : (n_p,) float
    force_length : bool
        Scale ``Fmax`` by the active force-length curve at the posed lengths.
    unilateral : "model", bool
        Which reactions may only push (as the criteria's option).

    Returns
    -------
    Capacity
    """
    p = np.asarray(p, float)
    form = capacity_formulation(eq, force_length=force_length, unilateral=unilateral)
    cl = get_backend("clarabel")
    prob = _compiled(eq, form, "lp", lambda: cl.compile(form))
    sol = prob.solve(p)
    s = eq.numeric(p)
    fmax = np.array(s.fmax_active if force_length else s.fmax)
    n, m = eq.n_muscles, eq.n_reactions
    info: dict[str, Any] = {"native_status": sol.native_status}
    if sol.native_status in ("DualInfeasible", "AlmostDualInfeasible"):
        res = result_from_forces(eq, p, np.zeros(n), criterion="capacity",
                                 message="the bite needs no muscle force")
        return Capacity(magnitude=math.inf, status="unbounded",
                        message="the capacity is unbounded: the bite line passes through what "
                                "the supports hold (e.g. the hinge axis), so it needs no muscle "
                                "force", result=res, limiting=(), fmax=fmax, info=info)
    if sol.status not in ("optimal", "optimal_inaccurate"):
        status = sol.status
        msg = (f"no bite can be held ({sol.native_status}): the muscles cannot balance any "
               "force along the bite direction with the supports as given" if
               status == "infeasible" else f"the clarabel backend stopped with "
               f"{sol.native_status} ({status})")
        res = result_from_forces(eq, p, np.full(n, np.nan), criterion="capacity",
                                 status=status if status != "infeasible" else "infeasible",
                                 message=msg)
        return Capacity(magnitude=math.nan, status=status, message=msg, result=res,
                        limiting=(), fmax=fmax, info=info)
    x = sol.x
    xv = vertex(form, p, x)
    info["vertex"] = xv is not None
    if xv is not None:
        x = xv
    lam = float(x[-1])
    F1 = np.clip(x[:n], 0.0, fmax)
    # the minimum-norm distribution among those at the capacity
    x2 = _min_norm_at(eq, form, p, lam)
    nonunique = False
    if x2 is not None:
        F2 = np.clip(x2[:n], 0.0, fmax)
        width = float(np.max(np.abs(F2 - F1), initial=0.0))
        nonunique = width > NONUNIQUE_RTOL * max(float(np.max(fmax, initial=0.0)), 1.0)
        if nonunique:
            x, F1 = x2, F2
    # reactions: the minimum-norm split of their indeterminate part (as every criterion
    # reports it) unless some support only pushes (then the programme's own split)
    r = x[n:n + m] if unilateral_columns(eq, unilateral) else None
    # the result at the capacity: every bite load scaled by lam
    pc = p.copy()
    for name in eq.model.loads:
        j = eq.index(f"loads.{name}.magnitude")
        pc[j] = p[j] * lam
    limiting = tuple(mu for mu, f, c in zip(eq.model.muscles, F1, fmax, strict=True)
                     if f >= c * (1.0 - 1e-6))
    msg = (f"bite-force capacity {lam:.6g} N (limited by {', '.join(limiting) or 'no muscle'} "
           f"at Fmax)")
    if nonunique:
        msg += ("; several force distributions reach it: the minimum-norm one is reported")
    res = result_from_forces(eq, pc, F1, criterion="capacity", message=msg,
                             reaction_scalars=r, nonunique=nonunique, solver="clarabel",
                             info={"capacity_N": lam, "vertex": info["vertex"]})
    status = res.status
    return Capacity(magnitude=lam, status=status, message=msg, result=res, limiting=limiting,
                    fmax=fmax, nonunique=nonunique, info=info)


def _min_norm_at(eq, form: Formulation, p, lam: float) -> np.ndarray | None:
    """``min |F|^2`` over the distributions that hold the bite at ``lam`` (relaxed by
    ``tolerances.FACE_RTOL``), or None if that stage fails."""
    n = eq.n_muscles
    target = ca.SX.sym("lam_star")
    F = form.x[:n]
    stage = form.with_blocks(
        Block("nonneg", ca.vertcat(form.x[-1] - target * (1.0 - tol.FACE_RTOL)), "face",
              ("capacity",)),
        objective=ca.sumsqr(F), p=ca.vertcat(form.p, target))
    cl = get_backend("clarabel")
    prob = _compiled(eq, form, "min_norm", lambda: cl.compile(stage))
    sol = prob.solve(np.concatenate([np.asarray(p, float), [lam]]))
    if sol.status not in ("optimal", "optimal_inaccurate"):
        return None
    return sol.x
