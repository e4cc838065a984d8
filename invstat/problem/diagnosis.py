"""Why an optimisation criterion is infeasible: the limit(s) that bind, in one sentence.

When the backend reports the problem infeasible, the relaxable constraint groups
(:data:`invstat.problem.formulation.RELAXABLE`) are dropped one at a time; the message names
each group whose removal makes the problem feasible. For the upper bounds it adds the largest
fraction of the load the muscles can carry (a small LP) and the muscles at their limit then.
"""

from __future__ import annotations

import math

import casadi as ca

from invstat import status as st
from invstat.problem.backends import get_backend
from invstat.problem.formulation import RELAXABLE, Block, Formulation

__all__ = ["diagnose_infeasible"]


def _feasible(form: Formulation, p) -> tuple[bool, object]:
    zero = form.with_blocks(objective=ca.SX(0) + 0 * ca.sum1(form.x))
    s = get_backend("clarabel").compile(zero).solve(p)
    return st.has_solution(s.status), s


def diagnose_infeasible(criterion: str, eq, form: Formulation, p) -> str:
    """A sentence naming the limit(s) that make ``form`` infeasible at ``p`` (no forces).

    Parameters
    ----------
    criterion : str
        The criterion's name (for the message).
    eq : invstat.statics.Equilibrium
    form : Formulation
    p : (n_p,) float
    """
    groups = [g for g in RELAXABLE if g in form.groups]
    binding = [g for g in groups if g != "tension" and _feasible(form.without(g), p)[0]]
    if not binding and "tension" in groups and _feasible(form.without("tension"), p)[0]:
        binding = ["tension"]
    head = f"criterion {criterion!r}: infeasible: "
    if not binding:
        if groups and len(groups) > 1 and _feasible(form.without(*groups), p)[0]:
            return head + ("no single limit binds alone, but together " + " and ".join(
                RELAXABLE[g] for g in groups) + " cannot all be met; relax one of them")
        return head + ("the equilibrium cannot be met with these constraints even with every "
                       "optional limit removed; check the load and the muscle lines of action")
    parts = []
    for g in binding:
        if g == "upper_bounds":
            parts.append(_capacity_message(eq, form, p))
        elif g == "unilateral":
            parts.append(RELAXABLE[g] + " bind: balancing the load needs a support to pull; "
                         "check the support directions or solve with unilateral=false")
        elif g == "friction":
            names = sorted({lab for b in form.blocks if b.group == "friction"
                            for lab in b.labels})
            parts.append(f"the friction cone(s) at {', '.join(names)} bind: the tangential "
                         "reaction needed exceeds mu times the normal reaction; raise mu or "
                         "drop the friction option")
        else:
            parts.append(RELAXABLE[g] + " binds: the load needs a muscle to push")
    return head + "; ".join(parts)


def _capacity_message(eq, form: Formulation, p) -> str:
    """The muscles' capacity with F <= Fmax: the largest fraction of the load they can carry."""
    lam = ca.SX.sym("load_fraction")
    blocks = []
    for b in form.blocks:
        if b.group == "equilibrium":
            e0 = ca.substitute(b.expr, form.x, ca.SX.zeros(form.nx))
            blocks.append(Block("zero", b.expr - e0 + lam * e0, "equilibrium", b.labels))
        else:
            blocks.append(b)
    blocks.append(Block("nonneg", ca.vertcat(lam), "load_fraction"))
    cap = Formulation(criterion=form.criterion + " (capacity)", x=ca.vertcat(form.x, lam),
                      p=form.p, objective=-lam, blocks=tuple(blocks),
                      force_index=form.force_index, reaction_index=form.reaction_index,
                      x0=ca.vertcat(form.x0, 0), variable_names=(*form.variable_names, "lam"))
    s = get_backend("clarabel").compile(cap).solve(p)
    text = RELAXABLE["upper_bounds"] + " bind: the load is beyond the muscles' capacity"
    if st.has_solution(s.status) and math.isfinite(s.x[-1]):
        fraction = float(s.x[-1])
        F = s.x[form.force_index]
        fmax = eq.numeric(p).fmax
        at = [m for m, f, c in zip(eq.model.muscles, F, fmax, strict=True)
              if f >= c * (1 - 1e-6)]
        text += (f" (with every muscle at most at Fmax they carry at most "
                 f"{100 * fraction:.1f}% of it; at their limit: {', '.join(at)})")
    return text + ("; lower the load, raise max_stress in the model file, or solve with "
                   "upper_bounds=false")
