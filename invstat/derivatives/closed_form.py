"""Derivatives of a closed-form criterion: symbolic differentiation of ``F(p)``.

A criterion with a closed form (``forces_expression(eq)``, e.g. ``spring``: ``F = C G^T (G C
G^T)^-1 h``) is differentiated with ``casadi.jacobian`` / ``casadi.hessian``; no singular KKT
system is ever formed. The function is built once per compiled problem and parameter set.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["closed_form_derivatives", "reaction_expression"]


def reaction_expression(eq, F):
    """Support reaction force components (SX of eq.p), ``SUPPORT.x|y|z`` order: ``(names,
    components)``."""
    return eq.support_vector_expression(eq.reactions(F))


def _unvec_hessian(Hvec: np.ndarray, rows: int, q: int) -> np.ndarray:
    # jacobian(vec(J), x): row (j * rows + i) is d(J[i, j])/dx (vec is column-major)
    return np.asarray(Hvec, float).reshape(q, rows, q).transpose(1, 0, 2)


def closed_form_derivatives(cp, p, idx, hessian: bool | str) -> dict:
    """Forces, reactions and their Jacobians (and Hessians) at ``p`` for the entries ``idx``
    of the parameter vector, as :func:`invstat.sensitivity` expects.

    Parameters
    ----------
    cp : CompiledClosedForm
    p : (n_p,) float
    idx : sequence of int
    hessian : bool or "diagonal"
        Also the second derivatives; ``"diagonal"``: only ``d2F/dp_j^2`` (``hessian_diagonal``,
        about a tenth of the full Hessian's work).
    """
    eq = cp.eq
    idx = tuple(int(i) for i in idx)

    def build():
        F = cp.forces
        rnames, R = reaction_expression(eq, F)
        x = ca.vertcat(*[eq.p[i] for i in idx])
        JF = ca.jacobian(F, x)
        JR = ca.jacobian(R, x)
        outs = [F, JF, R, JR]
        if hessian == "diagonal":
            outs += [ca.horzcat(*[ca.jacobian(J[:, j], x[j]) for j in range(len(idx))])
                     for J in (JF, JR)]
        elif hessian:
            outs += [ca.jacobian(ca.vec(JF), x), ca.jacobian(ca.vec(JR), x)]
        return rnames, ca.Function("sensitivity", [eq.p], outs)

    rnames, fun = cp.memo(("closed_form_derivatives", idx, hessian), build)
    out = [np.asarray(v, float) for v in fun(np.asarray(p, float))]
    n, q = eq.n_muscles, len(idx)
    nr = len(rnames)
    res = {
        "forces": out[0].ravel(), "jacobian": out[1].reshape(n, q),
        "reactions": out[2].ravel(), "reaction_jacobian": out[3].reshape(nr, q),
        "reaction_names": rnames, "method": "closed_form",
    }
    if hessian == "diagonal":
        res["hessian_diagonal"] = out[4].reshape(n, q)
        res["reaction_hessian_diagonal"] = out[5].reshape(nr, q)
    elif hessian:
        res["hessian"] = _unvec_hessian(out[4], n, q)
        res["reaction_hessian"] = _unvec_hessian(out[5], nr, q)
    return res
