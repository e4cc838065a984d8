"""Solving an optimisation criterion: backend solve, tie-break, infeasibility diagnosis.

Called by :meth:`invstat.formulation.OptimisationCriterion.solve`; plug-ins do not call it.

Non-uniqueness
    For a linear or quadratic objective every optimum has the same ``P x`` and the same
    objective gradient along feasible differences, so the optimal set is the polyhedron (or
    conic set) ``{feasible x : P (x - x*) = 0, grad f(x*)^T (x - x*) <= 0}``, relaxed by
    ``tolerances.FACE_RTOL``. When the null space of ``P`` has a component along the muscle
    forces (linear objectives, objectives in the reactions only) the optimum may not be unique
    in ``F``; then (``tie_break="min_norm"``) a second stage minimises ``|F|^2`` over that set,
    which has exactly one solution, and the range of every ``F_i`` over the set is computed
    (``2 n`` small LPs). The result is flagged ``nonunique`` when a range exceeds
    ``tolerances.NONUNIQUE_RTOL`` times the largest force, and ``info["force_ranges"]`` holds
    the ranges.
Infeasibility
    When the backend reports the problem infeasible, the relaxable constraint groups
    (:data:`invstat.formulation.RELAXABLE`) are dropped one at a time; the message names each
    group whose removal makes the problem feasible. For the upper bounds it adds the largest
    fraction of the load the muscles can carry (a small LP) and the muscles at their limit
    then. No forces are returned (NaN; ``null`` in JSON).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from . import tolerances as tol
from .formulation import RELAXABLE, Block, Formulation
from .result import Result, result_from_forces

__all__ = ["solve_formulation"]


def _face(form: Formulation):
    """The optimal-set formulation pieces: extra parameters and blocks, symbolic in them."""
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


def _functions(crit, eq, form: Formulation) -> dict:
    """Objective and Hessian as casadi Functions of (x, p), compiled once per formulation."""
    from .formulation import _cache_for

    cache = _cache_for(eq)
    key = ("functions", *crit._cache_key())
    if key not in cache:
        cache[key] = {
            "f": ca.Function("f", [form.x, form.p], [form.objective]),
            "H": ca.Function("H", [form.x, form.p], [ca.hessian(form.objective, form.x)[0]]),
        }
    return cache[key]


def _face_parameters(H, p, xs, fun) -> np.ndarray:
    Px = np.asarray(H(xs, p), float) @ xs
    eps_f = tol.FACE_RTOL * (1.0 + abs(fun))
    eps_P = tol.FACE_RTOL * (1.0 + float(np.max(np.abs(Px), initial=0.0)))
    return np.concatenate([p, xs, [eps_f, eps_P]])


def _maybe_nonunique(form: Formulation, Hf, p, xs) -> bool:
    """False when the objective's Hessian pins F (no null direction with a force part)."""
    H = np.asarray(Hf(xs, p), float)
    Hs = 0.5 * (H + H.T)
    w, V = np.linalg.eigh(Hs)
    scale = max(float(np.max(np.abs(w), initial=0.0)), 1e-300)
    null = V[:, w <= 1e-9 * scale]
    if null.size == 0:
        return False
    return bool(np.max(np.abs(null[form.force_index, :]), initial=0.0) > 1e-6)


def _balance(eq, form: Formulation, p, x) -> float:
    """Relative equilibrium residual of a solution vector (as ``result_from_forces`` has it)."""
    F = np.asarray(x, float)[form.force_index]
    if not np.all(np.isfinite(F)):
        return math.inf
    r = (np.asarray(x, float)[form.reaction_index] if form.reaction_index is not None
         else eq.reactions(F, p))
    return eq.residual(F, r, p)


def _tie_break(crit, eq, form, p, xs, fun):
    """Second stage: min |F|^2 over the optimal set, and the force ranges over it."""
    cache_key = "tie"
    from .formulation import _cache_for

    cache = _cache_for(eq)
    key = (cache_key, *crit._cache_key())
    if key not in cache:
        extra, blocks = _face(form)
        F = form.x[form.force_index]
        p2 = ca.vertcat(form.p, extra)
        stage2 = form.with_blocks(*blocks, objective=ca.sumsqr(F), p=p2)
        c = ca.SX.sym("c", len(form.force_index))
        p3 = ca.vertcat(p2, c)
        ranges = form.with_blocks(*blocks, objective=ca.dot(c, F), p=p3)
        from .backends import get_backend

        cl = get_backend("clarabel")
        cache[key] = (cl.compile(stage2), cl.compile(ranges))
    stage2, ranges = cache[key]
    q = _face_parameters(_functions(crit, eq, form)["H"], p, xs, fun)
    s2 = stage2.solve(q)
    n = len(form.force_index)
    lo, hi = np.full(n, np.nan), np.full(n, np.nan)
    # one Clarabel solver for the 2n range LPs: only q = +-e_i changes between them
    solver, data = ranges.solver(np.concatenate([q, np.zeros(n)]))
    for i in range(n):
        for sign, out in ((1.0, lo), (-1.0, hi)):
            qv = np.zeros(form.nx)
            qv[form.force_index[i]] = sign
            r = ranges.resolve(solver, data, q=qv)
            if r.status in ("optimal", "optimal_inaccurate"):
                out[i] = r.x[form.force_index[i]]
    return s2, lo, hi


def solve_formulation(crit, eq, p) -> Result:
    """Solve ``crit`` on ``eq`` at ``p`` and build the :class:`Result`."""
    form = crit.formulate(eq)
    prob = crit.compiled(eq, form)
    sol = prob.solve(p)
    n = eq.n_muscles
    common = {"criterion": crit.name, "solver": sol.solver, "nit": sol.nit,
              "kkt_residual": sol.kkt_residual}
    info = {"objective_class": form.objective_class, "reactions_eliminated": form.eliminated,
            "native_status": sol.native_status}
    if sol.status == "infeasible":
        msg = diagnose_infeasible(crit, eq, form, p)
        return result_from_forces(eq, p, np.full(n, np.nan), status="infeasible", message=msg,
                                  info=info, **common)
    if sol.status not in ("optimal", "optimal_inaccurate"):
        msg = (f"the {sol.solver} backend stopped with {sol.native_status} "
               f"({sol.status}); {sol.message or 'no usable solution'}. ")
        if sol.status == "iteration_limit":
            msg += ("Try backend=\"ipopt\" or check the model's scale." if sol.solver != "ipopt"
                    else "Check the model's scale and the criterion's options.")
        return result_from_forces(eq, p, np.full(n, np.nan), status=sol.status, message=msg,
                                  info=info, **common)
    x = sol.x
    fns = _functions(crit, eq, form)
    warnings: list[str] = []
    nonunique = False
    message = f"optimal ({form.objective_class} objective, {sol.solver})"
    if sol.status == "optimal_inaccurate":
        message = f"the {sol.solver} backend reports {sol.native_status}"
    if (crit.params.get("tie_break", "min_norm") == "min_norm" and form.conic
            and _maybe_nonunique(form, fns["H"], p, x)):
        s2, lo, hi = _tie_break(crit, eq, form, p, x, sol.fun)
        if s2.status in ("optimal", "optimal_inaccurate"):
            scale = max(float(np.max(np.abs(s2.x[form.force_index]), initial=0.0)), 1.0)
            width = hi - lo
            nonunique = bool(np.nanmax(width, initial=0.0) > tol.NONUNIQUE_RTOL * scale)
            # the second stage's relaxed face rows carry large numbers (grad f . x*), so its
            # equilibrium can be less accurate than the first stage's: where the optimum is
            # unique anyway, keep the first stage unless the second balances the load as well
            if nonunique or _balance(eq, form, p, s2.x) <= tol.EQUILIBRIUM_RTOL:
                x = s2.x
            info["force_ranges"] = {m: [float(a), float(b)]
                                    for m, a, b in zip(eq.model.muscles, lo, hi, strict=True)}
            info["tie_break"] = "min_norm (second stage and range LPs: clarabel)"
            if nonunique:
                free = [m for m, w_ in zip(eq.model.muscles, width, strict=True)
                        if w_ > tol.NONUNIQUE_RTOL * scale]
                message += ("; the optimum is not unique in the muscle forces (free: "
                            f"{', '.join(free)}): the minimum-norm forces among the optimal "
                            "ones are reported (tie_break=\"min_norm\"; see info['force_ranges'])")
        else:
            warnings.append(f"the minimum-norm tie-break stage failed ({s2.native_status}); "
                            "the first-stage solution is reported and may not be unique")
    F = x[form.force_index].copy()
    small = tol.FACE_RTOL * max(float(np.max(np.abs(F), initial=0.0)), 1.0)
    F[np.abs(F) < small] = 0.0  # inactive at the solver's tolerance: exactly zero tension
    if "tension" in form.groups:
        # F >= 0 is a constraint: a negative at the solver's feasibility tolerance is a zero
        # (result_from_forces still checks the equilibrium of the clipped forces)
        F = np.maximum(F, 0.0)
    r = x[form.reaction_index] if form.reaction_index is not None else None
    fun = float(fns["f"](x, p))
    info["variables"] = dict(zip(form.variable_names, x.tolist(), strict=True))
    return result_from_forces(eq, p, F, status=sol.status, message=message,
                              reaction_scalars=r, fun=fun, nonunique=nonunique,
                              warnings=tuple(warnings), info=info, **common)


def _feasible(form: Formulation, p) -> tuple[bool, object]:
    from .backends import get_backend

    zero = form.with_blocks(objective=ca.SX(0) + 0 * ca.sum1(form.x))
    s = get_backend("clarabel").compile(zero).solve(p)
    return s.status in ("optimal", "optimal_inaccurate"), s


def diagnose_infeasible(crit, eq, form: Formulation, p) -> str:
    """A sentence naming the limit(s) that make ``form`` infeasible at ``p`` (no forces)."""
    groups = [g for g in RELAXABLE if g in form.groups]
    binding = [g for g in groups if g != "tension" and _feasible(form.without(g), p)[0]]
    if not binding and "tension" in groups and _feasible(form.without("tension"), p)[0]:
        binding = ["tension"]
    head = f"criterion {crit.name!r}: infeasible: "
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
    from .backends import get_backend

    s = get_backend("clarabel").compile(cap).solve(p)
    text = RELAXABLE["upper_bounds"] + " bind: the load is beyond the muscles' capacity"
    if s.status in ("optimal", "optimal_inaccurate") and math.isfinite(s.x[-1]):
        fraction = float(s.x[-1])
        F = s.x[form.force_index]
        fmax = eq.numeric(p).fmax
        at = [m for m, f, c in zip(eq.model.muscles, F, fmax, strict=True)
              if f >= c * (1 - 1e-6)]
        text += (f" (with every muscle at most at Fmax they carry at most "
                 f"{100 * fraction:.1f}% of it; at their limit: {', '.join(at)})")
    return text + ("; lower the load, raise max_stress in the model file, or solve with "
                   "upper_bounds=false")
