"""Turning muscle forces into an :class:`invstat.Result`: reactions, loads, residual, status.

The one place where a status is checked against the answer: an ``"optimal"`` answer whose
equilibrium residual (:meth:`invstat.statics.Equilibrium.residual_expression`) exceeds
``tolerances.EQUILIBRIUM_RTOL`` becomes ``"optimal_inaccurate"``; non-finite forces under a
solved status become ``"solver_error"``.
"""

from __future__ import annotations

import math

import numpy as np

from invstat import status as st
from invstat import tolerances as tol
from invstat.result import Result, force_limit_warnings

__all__ = ["result_from_forces"]


def result_from_forces(eq, p, forces, *, criterion: str, status: str = "optimal",
                       message: str = "", reaction_scalars=None,
                       reaction_split: str | None = None, **fields) -> Result:
    """Build a :class:`Result` from muscle forces: reactions, loads, residual, indeterminacy.

    Parameters
    ----------
    eq : invstat.statics.Equilibrium
    p : (n_p,) float
        Parameter vector the forces were solved at.
    forces : (n,) float, N
    criterion : str
    status, message : str
        An ``"optimal"`` status whose equilibrium residual exceeds
        ``tolerances.EQUILIBRIUM_RTOL`` is downgraded to ``"optimal_inaccurate"`` with the
        residual in the message: results above the tolerance are never reported as optimal.
        Non-finite forces under an ``"optimal"``/``"optimal_inaccurate"`` status become
        ``"solver_error"``.
    reaction_scalars : (m,) float, optional
        Reactions found by the solver (e.g. with unilateral supports); default: minimum norm.
    reaction_split : {"minimum_norm", "criterion", "solver"}, optional
        How the statically indeterminate part of the reactions was chosen, for the condylar
        loads (:data:`invstat.condylar.SPLITS`); default ``"minimum_norm"`` without
        ``reaction_scalars``, else ``"solver"`` (not claimed fixed by the criterion).
    **fields
        Any other :class:`Result` field (``fun``, ``nit``, ``solver``, ``info``, ...).
        ``warnings`` are kept and, where a force exceeds its maximum ``max_stress * pcsa``,
        extended by :func:`invstat.result.force_limit_warnings`.
    """
    F = np.asarray(forces, float).ravel()
    finite = bool(np.all(np.isfinite(F)))
    p = np.asarray(p, float)
    n_s = len(eq.model.supports)
    if finite:
        r = (np.asarray(reaction_scalars, float).ravel() if reaction_scalars is not None
             else eq.reactions(F, p))
        R = np.array(list(eq.support_vectors(r, p).values())).reshape(n_s, 3)
        residual = eq.residual(F, None if reaction_scalars is None else r, p)
    else:
        R = np.full((n_s, 3), np.nan)
        residual = math.nan
    loads = eq.numeric(p).load_forces
    if not finite and st.has_solution(status):
        bad = [n for n, f in zip(eq.model.muscles, F, strict=True) if not math.isfinite(f)]
        status = "solver_error"
        message = (f"{message} " if message else "") + st.message(
            "non_finite", muscles=", ".join(bad) or "some muscles")
    if status == "optimal" and not (residual <= tol.EQUILIBRIUM_RTOL):
        status = "optimal_inaccurate"
        message = (f"{message} " if message else "") + st.message(
            "residual", residual=residual, tolerance=tol.EQUILIBRIUM_RTOL)
    fields["warnings"] = (*fields.get("warnings", ()),
                          *force_limit_warnings(tuple(eq.model.muscles), F,
                                                eq.numeric(p).fmax))
    if finite and "condylar_loads" not in fields:
        split = reaction_split or ("minimum_norm" if reaction_scalars is None else "solver")
        if split == "solver" and eq.column_shares and eq.n_reactions <= eq.rank:
            split = "minimum_norm"  # only a shared guide is indeterminate: split equally
        fields["condylar_loads"] = eq.condylar_loads(p, R, split=split)
    return Result(criterion=criterion, status=status, message=message, x=F,
                  muscle_names=tuple(eq.model.muscles), reactions=R,
                  support_names=tuple(eq.model.supports), load_vectors=loads,
                  load_names=tuple(eq.model.loads), residual=residual,
                  indeterminate=eq.indeterminacy(), plan=eq.plan_of(p), pose=eq.pose_of(p),
                  **fields)
