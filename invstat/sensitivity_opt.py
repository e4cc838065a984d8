"""Derivatives of an optimisation criterion's solution with respect to parameters.

Used by :func:`invstat.sensitivity` for criteria built on :mod:`invstat.formulation` (those with
a ``formulate(eq)`` method). At the solution ``x*`` of

    minimise f(x, p)   subject to   g_E(x, p) = 0,  g_I(x, p) >= 0,  cones

the *active set* ``S`` (every equality, the inequality rows at zero, cones on their boundary) is
read off ``x*`` and the multipliers ``lambda`` are recovered from stationarity
``grad f = J_S^T lambda`` (least squares; the residual is checked). Differentiating the KKT
conditions on ``S``::

    R(z, p) = [grad_x f - J_S(x, p)^T lambda ; g_S(x, p)] = 0,   z = (x, lambda)
    K dz/dp = -dR/dp,   K = dR/dz = [[H_L, -J_S^T], [J_S, 0]]

gives the exact derivative while the active set does not change. Second derivatives come from
the same system (a ``casadi.rootfinder`` on ``R`` differentiated twice by algorithmic
differentiation).

**Degenerate points.** An active inequality with a zero multiplier (e.g. a muscle at zero force
that would not push back if released) makes the derivative one-sided: moving the parameter one
way keeps the constraint active, the other way releases it. For every parameter and both
directions the consistent choice of active set is found (released rows must move into the
feasible side, kept rows must keep a nonnegative multiplier), giving the right and left
derivatives; where they differ the Jacobian holds NaN and the muscle is flagged one-sided.

**Ipopt criteria** (smooth objectives) are differentiated, as well, through the parametric
sensitivity of ``casadi.nlpsol`` (reactions eliminated, ``clip_inactive_lam=True``), and the
two derivatives are compared (``info["nlpsol_vs_kkt"]``).
"""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np

from . import tolerances as tol
from .errors import SolverError

__all__ = ["optimisation_derivatives"]

_AXES = ("x", "y", "z")


def _output_expression(eq, form):
    """(n + 3 n_supports,) SX of (x, p): muscle forces then support reaction components."""
    x = form.x
    F = x[list(form.force_index)]
    r = (x[list(form.reaction_index)] if form.reaction_index is not None
         else eq.reactions(F))
    col = {c: i for i, c in enumerate(eq.support_columns)}
    comps, names = [], []
    for name, s in eq.model.supports.items():
        R = eq.motions[s.segment][0]
        vec = ca.SX.zeros(3)
        for j, d in enumerate(s.directions):
            vec += r[col[(name, j)]] * (R @ ca.DM(d))
        for a in range(3):
            comps.append(vec[a])
            names.append(f"{name}.{_AXES[a]}")
    return ca.vertcat(F, *comps), names


def _rows(form):
    """Every scalar constraint row: (kind, expr, group, label); a cone is one row of kind soc."""
    out = []
    for b in form.blocks:
        if b.kind == "soc":
            out.append(("soc", b.expr, b.group, b.labels[0] if b.labels else b.group))
            continue
        n = int(b.expr.numel())
        labels = list(b.labels) if len(b.labels) == n else [b.group] * n
        for i in range(n):
            out.append((b.kind, b.expr[i], b.group, labels[i]))
    return out


def _active_set(form, rows, xs, p, scale):
    """Indices of active rows, their SX, and rows that are degenerate cones (apex)."""
    x = form.x
    vals = ca.Function("rows", [x, form.p], [ca.vertcat(*[
        (e[0] - ca.norm_2(e[1:])) if k == "soc" else e for k, e, _, _ in rows])])(xs, p)
    vals = np.asarray(vals, float).ravel()
    atol = tol.SENSITIVITY_ACTIVE_RTOL * scale
    active, exprs, apex = [], [], []
    for i, ((kind, e, _, _), v) in enumerate(zip(rows, vals, strict=True)):
        if kind == "zero":
            active.append(i)
            exprs.append(e)
        elif kind == "nonneg" and v <= atol:
            active.append(i)
            exprs.append(e)
        elif kind == "soc" and v <= atol:
            vnorm = float(np.linalg.norm(np.asarray(ca.Function("v", [x, form.p], [e[1:]])(
                xs, p), float)))
            if vnorm <= atol:
                apex.append(i)
            else:
                active.append(i)
                exprs.append(e[0] - ca.norm_2(e[1:]))
    return active, exprs, apex


def _independent(J: np.ndarray, order: list[int]) -> list[int]:
    """Greedy maximal set of linearly independent rows of J, in ``order``."""
    keep: list[int] = []
    for i in order:
        trial = J[[*keep, i]]
        if np.linalg.matrix_rank(trial, tol=1e-10 * max(1.0, np.abs(J).max())) == len(keep) + 1:
            keep.append(i)
    return keep


def optimisation_derivatives(eq, crit, p, idx, hessian):
    """Derivative provider for criteria with ``formulate`` (see the module docstring).

    Returns the dict :func:`invstat.sensitivity` expects, or None if ``crit`` is not an
    optimisation criterion.
    """
    if not hasattr(crit, "formulate"):
        return None
    form = crit.formulate(eq)
    backend = crit.backend_for(form)
    prob = crit.compiled(eq, form)
    sol = prob.solve(p)
    if sol.status not in ("optimal", "optimal_inaccurate") or not np.all(np.isfinite(sol.x)):
        raise SolverError(f"criterion {crit.name!r}: the solve at the point of "
                          f"differentiation ended with status {sol.status!r} "
                          f"({sol.native_status}); no derivative can be computed there")
    warnings = []
    if sol.status == "optimal_inaccurate":
        warnings.append("the solve at the point was flagged optimal_inaccurate; derivatives "
                        "inherit its accuracy")
    xs = np.asarray(sol.x, float)
    x, P = form.x, form.p
    nx, q = form.nx, len(idx)
    n = eq.n_muscles
    psel = ca.vertcat(*[P[i] for i in idx])
    scale = max(1.0, float(np.abs(xs[list(form.force_index)]).max(initial=0.0)))

    rows = _rows(form)
    active, exprs, apex = _active_set(form, rows, xs, p, scale)
    gS = ca.vertcat(*exprs) if exprs else ca.SX(0, 1)
    f = form.objective
    grad = ca.gradient(f, x)
    JS = np.asarray(ca.Function("J", [x, P], [ca.jacobian(gS, x)])(xs, p), float).reshape(
        len(active), nx)
    gvec = np.asarray(ca.Function("g", [x, P], [grad])(xs, p), float).ravel()

    # independent active rows: equalities first
    eq_rows = [k for k, i in enumerate(active) if rows[i][0] == "zero"]
    in_rows = [k for k, i in enumerate(active) if rows[i][0] != "zero"]
    keep = _independent(JS, eq_rows + in_rows)
    dropped = sorted(set(range(len(active))) - set(keep))
    if dropped:
        warnings.append("linearly dependent active constraints ("
                        + ", ".join(f"{rows[active[k]][2]}:{rows[active[k]][3]}"
                                    for k in dropped)
                        + ") were set aside: the multipliers are not unique there")
    active = [active[k] for k in keep]
    gS = ca.vertcat(*[exprs[k] for k in keep]) if keep else ca.SX(0, 1)
    JS = JS[keep]
    lam, *_ = np.linalg.lstsq(JS.T, gvec, rcond=None) if keep else (np.zeros(0),)
    stat = float(np.linalg.norm(gvec - JS.T @ lam, np.inf)) / (1.0 + float(
        np.linalg.norm(gvec, np.inf)))
    if stat > tol.SENSITIVITY_STATIONARITY_RTOL:
        warnings.append(f"stationarity on the identified active set is only met to {stat:.1e} "
                        "(relative): the active set may be misread and the derivative wrong")
    lam_scale = max(1.0, float(np.abs(lam).max(initial=0.0)))
    degenerate = [k for k, i in enumerate(active) if rows[i][0] != "zero"
                  and lam[k] <= tol.SENSITIVITY_DEGENERATE_RTOL * lam_scale]

    # KKT system on the active set
    lsym = ca.SX.sym("lam", len(active))
    Rz = ca.vertcat(grad - ca.jtimes(gS, x, lsym, True), gS)
    z = ca.vertcat(x, lsym)
    V, rnames = _output_expression(eq, form)
    fun = ca.Function("kkt", [x, lsym, P], [ca.jacobian(Rz, z), ca.jacobian(Rz, psel),
                                           ca.jacobian(V, x), ca.jacobian(V, psel), V,
                                           ca.jacobian(gS, psel)])
    K, B, Vx, Vp, V0, gP = (np.asarray(v, float) for v in fun(xs, lam, p))
    B = B.reshape(-1, q)
    Vp = Vp.reshape(-1, q)
    gP = gP.reshape(len(active), q)
    V0 = V0.ravel()
    na = len(active)

    def solve_with(kept: list[int]):
        """dx/dp, dlam/dp with only the degenerate rows in ``kept`` (others released)."""
        drop = [k for k in degenerate if k not in kept]
        zi = list(range(nx)) + [nx + k for k in range(na) if k not in drop]
        ri = list(range(nx)) + [nx + k for k in range(na) if k not in drop]
        Ks = K[np.ix_(ri, zi)]
        if np.linalg.cond(Ks) > 1.0 / tol.SENSITIVITY_SINGULAR_RCOND:
            return None
        dz = -np.linalg.solve(Ks, B[ri])
        dx = dz[:nx]
        dl = np.zeros((na, q))
        dl[[k for k in range(na) if k not in drop]] = dz[nx:]
        return dx, dl

    def released_rate(k, dx):
        # d g_k / dp_j for a released row (moves into the feasible side if >= 0)
        return JS[k] @ dx + gP[k]

    info = {"active_constraints": [f"{rows[i][2]}:{rows[i][3]}" for i in active
                                   if rows[i][0] != "zero"],
            "degenerate_constraints": [f"{rows[active[k]][2]}:{rows[active[k]][3]}"
                                       for k in degenerate],
            "stationarity_residual": stat, "backend": backend.name}
    full = solve_with(degenerate)
    nonunique = full is None
    if apex:
        warnings.append("a friction cone sits at its apex (zero reaction): the derivative is "
                        "not defined there")
    jac_plus = np.full((len(V0), q), np.nan)
    jac_minus = np.full((len(V0), q), np.nan)
    if not degenerate and full is not None:
        jac_plus = jac_minus = Vx @ full[0] + Vp
    elif degenerate and len(degenerate) <= tol.SENSITIVITY_MAX_DEGENERATE:
        sols = {}
        for r_ in range(len(degenerate) + 1):
            for kept in itertools.combinations(degenerate, len(degenerate) - r_):
                sols[kept] = solve_with(list(kept))
        atol = tol.SENSITIVITY_DEGENERATE_RTOL * max(1.0, float(np.abs(B).max()))
        for j in range(q):
            for sign, target in ((1.0, jac_plus), (-1.0, jac_minus)):
                for kept, s in sols.items():
                    if s is None:
                        continue
                    dx, dl = s
                    ok = all(sign * dl[k, j] >= -atol for k in kept) and all(
                        sign * released_rate(k, dx)[j] >= -atol
                        for k in degenerate if k not in kept)
                    if ok:
                        target[:, j] = Vx @ dx[:, j] + Vp[:, j]
                        break
    elif degenerate:
        warnings.append(f"{len(degenerate)} degenerate active constraints: too many "
                        "combinations to resolve the one-sided derivatives")
    if nonunique and not degenerate:
        warnings.append("the KKT matrix on the active set is singular: the optimum is not "
                        "unique (or not strictly a minimum) in the decision variables, so the "
                        "solution is not differentiable here")
    same = np.isclose(jac_plus, jac_minus, rtol=1e-7, atol=1e-9)
    J = np.where(same, jac_plus, np.nan)
    one_sided = np.zeros(n, bool)
    one_sided_params = {}
    muscles = list(eq.model.muscles)
    deg_labels = {rows[active[k]][3] for k in degenerate}
    for i, m in enumerate(muscles):
        diff = [eq.p_names[idx[j]] for j in range(q) if not same[i, j]]
        if diff or m in deg_labels:
            one_sided[i] = bool(degenerate) or bool(apex)
            if diff:
                one_sided_params[m] = tuple(diff)
    if degenerate:
        warnings.append("degenerate active set (" + ", ".join(info["degenerate_constraints"])
                        + "): derivatives are one-sided where the left and right values "
                        "differ (NaN in the Jacobian; see jacobian_plus / jacobian_minus)")

    method = "kkt_active_set"
    if backend.name == "ipopt" and form.eliminated:
        Jn = _nlpsol_jacobian(eq, form, xs, p, idx, prob)
        if Jn is not None:
            info["nlpsol_vs_kkt"] = float(np.nanmax(np.abs(Jn - J), initial=0.0))
            method = "nlpsol_parametric"
            J = np.where(np.isnan(J), np.nan, Jn)

    out = {"forces": V0[:n], "jacobian": J[:n], "reactions": V0[n:],
           "reaction_jacobian": J[n:], "reaction_names": rnames, "method": method,
           "one_sided": one_sided, "one_sided_params": one_sided_params,
           "warnings": warnings, "info": info}
    if degenerate:
        out["jacobian_plus"] = jac_plus[:n]
        out["jacobian_minus"] = jac_minus[:n]
    if hessian:
        Hs = _kkt_hessian(eq, form, Rz, z, V, xs, lam, p, idx) if full is not None else None
        if Hs is None:
            Hs = np.full((len(V0), q, q), np.nan)
        Hs[np.isnan(J)] = np.nan
        if degenerate:
            Hs[np.concatenate([one_sided, np.zeros(len(V0) - n, bool)])] = np.nan
        out["hessian"], out["reaction_hessian"] = Hs[:n], Hs[n:]
    return out


def _substituted(expr, P, p, idx, s):
    pe = ca.SX(ca.DM(np.asarray(p, float)))
    for k, i in enumerate(idx):
        pe[i] = s[k]
    return ca.substitute(expr, P, pe)


def _kkt_hessian(eq, form, Rz, z, V, xs, lam, p, idx):
    q = len(idx)
    s = ca.SX.sym("s", q)
    Rs = _substituted(Rz, form.p, p, idx, s)
    Vs = _substituted(V, form.p, p, idx, s)
    x = form.x
    rf = ca.rootfinder("kkt_root", "newton", ca.Function("R", [z, s], [Rs]),
                       {"abstol": 1e-13, "error_on_fail": False})
    Vf = ca.Function("V", [x, s], [Vs])
    S = ca.MX.sym("S", q)
    Z = rf(ca.DM(np.concatenate([xs, lam])), S)
    out = Vf(Z[:form.nx], S)
    Jm = ca.jacobian(out, S)
    Hm = ca.jacobian(ca.vec(Jm), S)
    s0 = np.array([p[i] for i in idx], float)
    Hv = np.asarray(ca.Function("H", [S], [Hm])(s0), float)
    nv = int(V.numel())
    return Hv.reshape(q, nv, q).transpose(1, 0, 2)


def _nlpsol_jacobian(eq, form, xs, p, idx, prob):
    """Parametric sensitivity of an Ipopt solve (casadi nlpsol, clip_inactive_lam)."""
    from .backends import IPOPT_OPTIONS

    q = len(idx)
    s = ca.SX.sym("s", q)
    x = form.x
    g, lbg, ubg = [], [], []
    for b in form.blocks:
        if b.kind == "soc":
            t, v = b.expr[0], b.expr[1:]
            g += [t, t ** 2 - ca.sumsqr(v)]
            lbg += [0.0, 0.0]
            ubg += [math.inf, math.inf]
            continue
        for i in range(int(b.expr.numel())):
            g.append(b.expr[i])
            lbg.append(0.0)
            ubg.append(0.0 if b.kind == "zero" else math.inf)
    gx = _substituted(ca.vertcat(*g), form.p, p, idx, s)
    fx = _substituted(form.objective, form.p, p, idx, s)
    V, _ = _output_expression(eq, form)
    Vs = _substituted(V, form.p, p, idx, s)
    opts = {**IPOPT_OPTIONS, "clip_inactive_lam": True}
    try:
        nlp = ca.nlpsol("invstat_sensitivity", "ipopt", {"x": x, "p": s, "f": fx, "g": gx},
                        opts)
    except RuntimeError:  # pragma: no cover - an Ipopt build without the option
        return None
    S = ca.MX.sym("S", q)
    sol = nlp(x0=ca.DM(xs), p=S, lbg=ca.DM(lbg), ubg=ca.DM(ubg))
    out = ca.Function("V", [x, s], [Vs])(sol["x"], S)
    s0 = np.array([p[i] for i in idx], float)
    J = np.asarray(ca.Function("J", [S], [ca.jacobian(out, S)])(s0), float)
    return J.reshape(int(V.numel()), q)
