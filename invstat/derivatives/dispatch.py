"""How a criterion is differentiated: the one decision behind ``invstat.sensitivity`` and
``invstat.jacobian_batch``.

In this order (the criterion's hooks, :class:`invstat.Criterion`):

1. ``"closed_form"``: the criterion has a closed form (``forces_expression``), differentiated
   symbolically (:mod:`invstat.derivatives.closed_form`);
2. ``"criterion_jacobian"``: the criterion overrides ``jacobian(eq, p, result, wrt)``; the
   reaction derivatives follow from the forces' (minimum-norm reactions);
3. ``"kkt_active_set"``: the criterion has a formulation; implicit differentiation of the KKT
   conditions on the active set (:mod:`invstat.derivatives.optimisation`); in a batch of a
   problem with the compiled LP solver, its batched derivative on the certified row sets
   (:meth:`~invstat.problem.backends.active_set.ActiveSetProblem.jacobians`) for the regular
   cases;

otherwise :class:`~invstat.errors.OptionError`.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from invstat.derivatives.closed_form import closed_form_derivatives, reaction_expression
from invstat.derivatives.optimisation import jacobians_many, optimisation_derivatives
from invstat.errors import InvstatWarning, OptionError, SolverError
from invstat.problem.cases import CaseChunk, CaseResults
from invstat.problem.criterion import Criterion

__all__ = ["batch_jacobians", "derivative_kind", "differentiate"]


def _has_jacobian_hook(criterion) -> bool:
    return type(criterion).jacobian is not Criterion.jacobian


def derivative_kind(cp) -> str:
    """``"closed_form"``, ``"criterion_jacobian"`` or ``"optimisation"`` for a compiled
    problem (see the module docstring).

    Raises
    ------
    OptionError
        The criterion offers no exact derivative.
    """
    if cp.kind == "closed_form":
        return "closed_form"
    if _has_jacobian_hook(cp.criterion):
        return "criterion_jacobian"
    if cp.kind == "optimisation":
        return "optimisation"
    raise OptionError(
        f"criterion {cp.name!r} with options {dict(cp.criterion.params)} offers no exact "
        "derivative (no closed-form forces_expression, no jacobian() and no differentiable "
        "formulation); choose a criterion listed by `invstat criteria` with a closed form "
        "(e.g. spring) or an optimisation criterion")


def _hook(cp, p, result, idx) -> np.ndarray | None:
    wrt = [cp.eq.p_names[i] for i in idx]
    J = cp.criterion.jacobian(cp.eq, p, result, wrt)
    if J is None:
        return None
    return np.asarray(J, float).reshape(cp.eq.n_muscles, len(idx))


def _reaction_derivatives(cp, F, p, JF, idx):
    """Reaction components and their Jacobian from the forces and theirs (minimum norm)."""
    eq = cp.eq
    idx = tuple(idx)

    def build():
        Fs = ca.SX.sym("F", eq.n_muscles)
        names, R = reaction_expression(eq, Fs)
        x = ca.vertcat(*[eq.p[i] for i in idx])
        return names, ca.Function("reactions", [Fs, eq.p], [R, ca.jacobian(R, Fs),
                                                             ca.jacobian(R, x)])

    names, fun = cp.memo(("reaction_derivatives", idx), build)
    R, RF, Rp = (np.asarray(v, float) for v in fun(F, p))
    nr = len(names)
    return names, R.ravel(), RF.reshape(nr, -1) @ JF + Rp.reshape(nr, len(idx))


def differentiate(cp, p, idx, hessian: bool | str) -> dict:
    """The derivatives at ``p`` (solving there when needed), as :func:`invstat.sensitivity`
    expects: ``forces``, ``jacobian``, ``reactions``, ``reaction_jacobian``,
    ``reaction_names``, ``method`` and optional extras."""
    kind = derivative_kind(cp)
    if kind == "closed_form":
        return closed_form_derivatives(cp, p, idx, hessian)
    result = cp.solve(p)
    if kind == "criterion_jacobian":
        JF = _hook(cp, p, result, idx)
        if JF is not None:
            if not result.has_solution:
                raise SolverError(f"criterion {cp.name!r}: the solve at the point ended with "
                                  f"status {result.status!r}; no derivative there")
            names, R, JR = _reaction_derivatives(cp, result.x, p, JF, idx)
            out = {"forces": np.asarray(result.x, float), "jacobian": JF, "reactions": R,
                   "reaction_jacobian": JR, "reaction_names": names,
                   "method": "criterion_jacobian"}
            if hessian:
                q = len(idx)
                out["hessian"] = np.full((cp.eq.n_muscles, q, q), np.nan)
                out["reaction_hessian"] = np.full((len(names), q, q), np.nan)
                out["warnings"] = ["the criterion's jacobian() gives no Hessian (NaN)"]
            return out
        if cp.kind != "optimisation":
            raise OptionError(f"criterion {cp.name!r}: its jacobian() returned None here and "
                              "it has no formulation to differentiate instead")
    return optimisation_derivatives(cp, result, p, idx, hessian)


def batch_jacobians(cp, chunk: CaseChunk, results: CaseResults, idx, *, jit: bool = False,
                    threads: int = 1) -> np.ndarray:
    """(c, n, q) ``dF/dp`` of every case of a batch for a problem without a compiled closed
    form (NaN where a case has no solution or a derivative is one-sided); equal to
    :func:`differentiate` case by case (``jit``, ``threads``: of the compiled LP solver's
    derivative kernel)."""
    kind = derivative_kind(cp)
    c, n, q = chunk.n_cases, cp.eq.n_muscles, len(idx)
    if kind == "optimisation":
        lp = getattr(cp, "compiled_lp", None)
        if lp is None or results.variables is None or results.multipliers is None:
            return jacobians_many(cp, chunk, results, idx)
        # the compiled LP solver: implicit differentiation on the row sets, batched; the cases
        # it does not call regular (one-sided, degenerate) by the one-at-a-time analysis
        kernel = lp.kernel(chunk.index, chunk.base, tuple(idx), jit)
        Jx, regular = lp.jacobians(chunk.P, results.variables, results.multipliers, idx,
                                   kernel=kernel, threads=threads)
        J = jacobians_many(cp, chunk, results, idx, done=regular)
        J[regular] = Jx[regular][:, cp.form.force_index, :]
        return J
    J = np.full((c, n, q), np.nan)
    solved = np.isfinite(results.forces).all(axis=1)
    for i in np.flatnonzero(solved):
        p = chunk.parameters(int(i))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InvstatWarning)
            res = cp.solve(p)
        Ji = _hook(cp, p, res, idx)
        if Ji is None and cp.kind == "optimisation":
            Ji = optimisation_derivatives(cp, res, p, idx, False)["jacobian"]
        if Ji is not None:
            J[i] = Ji
    return J
