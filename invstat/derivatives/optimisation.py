"""Derivatives of an optimisation criterion's solution with respect to parameters.

Used by :func:`invstat.sensitivity` and :func:`invstat.jacobian_batch` for criteria with a
formulation, through their compiled problem (:class:`~invstat.problem.CompiledOptimisation`).
At the solution ``x*`` of

    minimise f(x, p)   subject to   g_E(x, p) = 0,  g_I(x, p) >= 0,  cones

with the solution's multipliers ``lambda`` (the backend's duals, or the polish's, by
constraint block: :attr:`invstat.Result.multipliers`), the *active set* ``S`` (every equality,
the inequality rows at zero, cones on their boundary) is identified by the one rule of
:mod:`invstat.problem.kkt`, the point is refined on it by the same module's Newton step, and
the KKT conditions on ``S`` are differentiated::

    R(z, p) = [grad_x f - J_S(x, p)^T lambda ; g_S(x, p)] = 0,   z = (x, lambda)
    K dz/dp = -dR/dp,   K = dR/dz = [[H_L, -J_S^T], [J_S, 0]]

which gives the exact derivative while the active set does not change. Second derivatives come
from the same system (a ``casadi.rootfinder`` on ``R`` differentiated twice by algorithmic
differentiation). :func:`jacobians_many` does this for many cases at once: the KKT matrices of
every case that shares an active set come from one mapped call, and their systems are solved
together.

**Degenerate points.** An active inequality with a zero multiplier (e.g. a muscle at zero force
that would not push back if released) makes the derivative one-sided: moving the parameter one
way keeps the constraint active, the other way releases it. For every parameter and both
directions the consistent choice of active set is found (released rows must move into the
feasible side, kept rows must keep a nonnegative multiplier), giving the right and left
derivatives; where they differ the Jacobian holds NaN and the muscle is flagged one-sided.

**Ties.** Where the KKT matrix is singular because the optimum is not unique and the
minimum-norm tie-break chose the reported forces (:attr:`invstat.Result.tie_break`), the
tie-break stage is differentiated instead (exact: minimum ``|F|^2`` over the optimal set). That
stage is never solved by a backend, so its multipliers follow from its stationarity.

**Ipopt criteria** (smooth objectives) are also differentiated through the parametric
sensitivity of ``casadi.nlpsol`` (reactions eliminated, ``clip_inactive_lam=True``), an
independent check reported in ``info["nlpsol_vs_kkt"]``.
"""

from __future__ import annotations

import itertools
from typing import Any

import casadi as ca
import numpy as np

from invstat import status as st
from invstat import tolerances as tol
from invstat.errors import SolverError
from invstat.problem.backends import IPOPT_OPTIONS, nlp_constraint_rows
from invstat.problem.cases import CaseChunk, CaseResults
from invstat.problem.formulation import Block, Formulation
from invstat.problem.kkt import (
    constraint_rows,
    identify,
    multiplier_scale,
    newton,
    row_multipliers,
    row_scales,
)
from invstat.statics.determinacy import split_of_solution

__all__ = ["jacobians_many", "optimisation_derivatives"]


def _output_expression(eq, form):
    """(n + 3 n_supports,) SX of (x, p): muscle forces then support reaction components."""
    x = form.x
    F = x[list(form.force_index)]
    r = (x[list(form.reaction_index)] if form.reaction_index is not None
         else eq.reactions(F))
    names, comps = eq.support_vector_expression(r)
    return ca.vertcat(F, comps), names


def _independent(J: np.ndarray, order: list[int]) -> list[int]:
    """Greedy maximal set of linearly independent rows of J, in ``order``."""
    keep: list[int] = []
    for i in order:
        trial = J[[*keep, i]]
        if np.linalg.matrix_rank(trial, tol=1e-10 * max(1.0, np.abs(J).max())) == len(keep) + 1:
            keep.append(i)
    return keep


class _Rows:
    """The constraint rows of one formulation and one function of their values, Jacobian and
    cone parts (built once per formulation, kept by the compiled problem)."""

    def __init__(self, form: Formulation):
        self.form = form
        self.rows = constraint_rows(form)
        x, P = form.x, form.p
        exprs = [e for _, e, _, _, _ in self.rows]
        v = ca.vertcat(*exprs) if exprs else ca.SX(0, 1)
        parts = [ca.norm_2(form.blocks[bi].expr[1:]) if k == "soc" else ca.SX(0)
                 for k, _, _, _, bi in self.rows]
        self.fn = ca.Function("rows", [x, P], [v, ca.jacobian(v, x),
                                               ca.vertcat(*parts) if parts else ca.SX(0, 1),
                                               ca.gradient(form.objective, x)])
        self.kinds = [k for k, _, _, _, _ in self.rows]
        self.eq_rows = [i for i, k in enumerate(self.kinds) if k == "zero"]
        self.in_rows = [i for i, k in enumerate(self.kinds) if k == "nonneg"]

    def label(self, i: int) -> str:
        return f"{self.rows[i][2]}:{self.rows[i][3]}"


class _Analysis:
    """Active set, multipliers and KKT matrices of ``form`` at ``xs`` (see module docstring).

    Built in two steps so that many cases can share the expensive one: the constructor
    identifies the active set and refines the point; :meth:`evaluate` (or the batched
    evaluation of :func:`jacobians_many`) computes the KKT matrices.
    """

    def __init__(self, cp, form: Formulation, form_key, xs, y, p, idx, *,
                 quiet_dependent: bool = False):
        eq = cp.eq
        self.cp, self.eq, self.form, self.p, self.idx = cp, eq, form, p, tuple(idx)
        self.form_key = form_key
        self.warnings: list[str] = []
        rows = self.rows_info = cp.memo(("rows", form_key), lambda: _Rows(form))
        self.rows = rows.rows
        nx = form.nx
        xs = np.asarray(xs, float)
        vals, Jr, parts, grad = (np.asarray(v, float) for v in rows.fn(xs, p))
        vals, parts, grad = vals.ravel(), parts.ravel(), grad.ravel()
        Jr = Jr.reshape(len(self.rows), nx)
        norms = np.sum(np.abs(Jr), axis=1)
        if y is not None:
            mult = row_multipliers(form, y)
        else:  # the tie-break stage: no backend multipliers, stationarity decides below
            mult = np.zeros(len(self.rows))
        ineq = [i for i, k in enumerate(rows.kinds) if k != "zero"]
        mscale = multiplier_scale(grad, mult[ineq], norms[ineq])
        aset = identify(rows.kinds, vals, mult, row_scales(Jr, xs), parts, mult_scale=mscale)
        self.apex = aset.apex
        active = aset.active
        near = aset.near
        JS = Jr[active]
        eq_k = [k for k, i in enumerate(active) if rows.kinds[i] == "zero"]
        in_k = [k for k, i in enumerate(active) if rows.kinds[i] != "zero"]
        keep = _independent(JS, eq_k + in_k) if active else []
        dropped = sorted(set(range(len(active))) - set(keep))
        if dropped and not quiet_dependent:
            self.warnings.append(
                "linearly dependent active constraints ("
                + ", ".join(rows.label(active[k]) for k in dropped)
                + ") were set aside: the multipliers are not unique there")
        self.dropped = [active[k] for k in dropped]
        self.dropped_labels = [rows.label(i) for i in self.dropped]
        kept = [active[k] for k in keep]
        JK = Jr[kept] if kept else np.zeros((0, nx))
        if y is not None and not dropped:
            lam = mult[kept]
        else:
            # multipliers of the kept rows that reproduce the solution's stationarity
            # (J_all^T y_all, or grad f for the tie-break stage), dependent rows set aside
            target = Jr[active].T @ mult[active] if y is not None else grad
            lam = np.linalg.lstsq(JK.T, target, rcond=None)[0] if kept else np.zeros(0)
        # refine the point on the active set (the solver leaves ~sqrt(tol) at a degenerate
        # bound): Newton on the KKT conditions of the kept affine rows (kkt.newton), kept only
        # if it converges nearby and stays feasible
        refined = self._refine(xs, kept, p, vals, Jr, parts)
        if refined is not None:
            xs, lam = refined
            vals, Jr, parts, grad = (np.asarray(v, float) for v in rows.fn(xs, p))
            vals, parts, grad = vals.ravel(), parts.ravel(), grad.ravel()
            Jr = Jr.reshape(len(self.rows), nx)
            norms = np.sum(np.abs(Jr), axis=1)
            JK = Jr[kept] if kept else np.zeros((0, nx))
        self.xs = xs
        pulled = [k for k, i in enumerate(kept) if i in near and lam[k] * norms[i]
                  < -tol.DEGENERATE_RTOL * multiplier_scale(grad, lam, norms[kept])]
        if pulled:  # near a bound but pulled away from it: inactive after all
            kept = [i for k, i in enumerate(kept) if k not in pulled]
            JK = Jr[kept] if kept else np.zeros((0, nx))
            lam = np.linalg.lstsq(JK.T, grad, rcond=None)[0] if kept else np.zeros(0)
        self.active = kept
        self.lam = lam
        self.JS = JK
        self.stationarity = float(np.linalg.norm(grad - JK.T @ lam, np.inf)) / (
            1.0 + float(np.linalg.norm(grad, np.inf)))
        if self.stationarity > tol.SENSITIVITY_STATIONARITY_RTOL:
            self.warnings.append(
                f"stationarity on the identified active set is only met to "
                f"{self.stationarity:.1e} (relative): the active set may be misread and the "
                "derivative wrong")
        dscale = multiplier_scale(grad, lam[[k for k, i in enumerate(kept)
                                             if rows.kinds[i] != "zero"]],
                                  norms[[i for i in kept if rows.kinds[i] != "zero"]])
        dtol = tol.DEGENERATE_RTOL * dscale
        share = np.abs(lam) * norms[kept] if kept else np.zeros(0)
        bad = [k for k, i in enumerate(kept) if rows.kinds[i] != "zero" and i not in near
               and lam[k] * norms[i] < -1e3 * dtol]
        if bad:
            self.warnings.append("negative multiplier on active constraint(s) "
                                 + ", ".join(self.label(k) for k in bad)
                                 + ": the solution may not be optimal to full accuracy")
        self.degenerate = [k for k, i in enumerate(kept) if rows.kinds[i] != "zero"
                           and share[k] <= dtol]
        self.broken: list[int] = []
        self._dropped_J = (Jr[self.dropped] if self.dropped else np.zeros((0, nx)))
        empty = np.zeros((0, 0))
        self.K, self.B, self.Vx, self.Vp, self.gP, self.gPd = (empty,) * 6
        self.V0 = np.zeros(0)
        self.evaluated = False
        self.singular = False
        self.rnames: list[str] = []

    # -- pieces ----------------------------------------------------------------------------
    def _refine(self, xs, kept, p, vals, Jr, parts):
        """``(x, lam)`` from :func:`invstat.problem.kkt.newton` on the kept rows, or None."""
        form, rows = self.form, self.rows_info
        if any(rows.kinds[i] == "soc" for i in kept) or not kept:
            return None
        if any(i not in rows.eq_rows and i not in rows.in_rows for i in kept):
            return None
        if sorted(i for i in kept if rows.kinds[i] == "zero") != rows.eq_rows:
            return None  # a dependent equality was set aside: the system would be singular
        fns = self.cp.functions if form is self.cp.form else None
        if fns is None:
            return None
        S = np.zeros(len(rows.in_rows), bool)
        pos = {i: j for j, i in enumerate(rows.in_rows)}
        for i in kept:
            if i in pos:
                S[pos[i]] = True
        Je, Jc = Jr[rows.eq_rows], Jr[rows.in_rows]
        out = newton(fns, p, xs, S, Je=Je, e0=vals[rows.eq_rows], Jc=Jc,
                     c0=vals[rows.in_rows])
        if out is None:
            return None
        x, yv, _ = out
        scale = max(1.0, float(np.max(np.abs(xs[list(form.force_index)]), initial=0.0)))
        if float(np.abs(x - xs).max(initial=0.0)) > tol.NEAR_ACTIVE_RTOL * scale:
            return None
        v2, J2, _, _ = (np.asarray(v, float) for v in self.rows_info.fn(x, p))
        v2 = v2.ravel()
        scales = row_scales(J2.reshape(len(self.rows), form.nx), x)
        ineq = [i for i, k in enumerate(rows.kinds) if k != "zero"]
        if ineq and float(np.min(v2[ineq] / scales[ineq])) < -tol.ACTIVE_RTOL:
            return None
        # the multipliers in the order of `kept` (equalities first in newton's y)
        ne = len(rows.eq_rows)
        order = rows.eq_rows + [rows.in_rows[j] for j in np.flatnonzero(S)]
        lam_of = dict(zip(order, yv[:ne].tolist() + yv[ne:].tolist(), strict=True))
        return x, np.array([lam_of[i] for i in kept])

    def label(self, k: int) -> str:
        return self.rows_info.label(self.active[k])

    def kkt_function(self):
        """The cached ``casadi.Function`` ``(x, lam, p) -> K, B, Vx, Vp, V, gP, R`` of this
        active set and these parameters."""
        form, eq, idx, active = self.form, self.eq, self.idx, tuple(self.active)

        def build():
            x, P = form.x, form.p
            psel = ca.vertcat(*[P[i] for i in idx])
            exprs = [self.rows[i][1] for i in active]
            gS = ca.vertcat(*exprs) if exprs else ca.SX(0, 1)
            grad = ca.gradient(form.objective, x)
            lsym = ca.SX.sym("lam", len(active))
            Rz = ca.vertcat(grad - ca.jtimes(gS, x, lsym, True), gS)
            z = ca.vertcat(x, lsym)
            V, rnames = _output_expression(eq, form)
            f_ = ca.Function("kkt", [x, lsym, P], [
                ca.jacobian(Rz, z), ca.jacobian(Rz, psel),
                ca.jacobian(V, x), ca.jacobian(V, psel), V,
                ca.jacobian(gS, psel), Rz])
            dropped = [self.rows[i][1] for i in self.dropped]
            fd = (ca.Function("Jd", [x, P], [ca.jacobian(ca.vertcat(*dropped), psel)])
                  if dropped else None)
            return f_, Rz, z, V, rnames, fd

        return self.cp.memo(("kkt", self.form_key, active, idx, tuple(self.dropped)), build)

    def evaluate(self, values=None) -> None:
        """Set the KKT matrices (from ``values``, the outputs of :meth:`kkt_function` at this
        case if already evaluated, e.g. by a mapped call)."""
        fun, self.Rz, self.z, self.V, self.rnames, fd = self.kkt_function()
        if values is None:
            values = [np.asarray(v, float) for v in fun(self.xs, self.lam, self.p)]
        K, B, Vx, Vp, V0, gP, _ = values
        q = len(self.idx)
        na = len(self.active)
        nv = int(self.V.numel())
        self.K = np.asarray(K, float).reshape(self.form.nx + na, self.form.nx + na)
        self.B = np.asarray(B, float).reshape(-1, q)
        self.Vx = np.asarray(Vx, float).reshape(nv, self.form.nx)
        self.Vp = np.asarray(Vp, float).reshape(nv, q)
        self.gP = np.asarray(gP, float).reshape(na, q)
        self.V0 = np.asarray(V0, float).ravel()
        self.gPd = (np.asarray(fd(self.xs, self.p), float).reshape(len(self.dropped), q)
                    if fd is not None else np.zeros((0, q)))
        self.evaluated = True
        self.singular = self.solve_with(self.degenerate) is None

    @property
    def regular(self) -> bool:
        """No degenerate or set-aside rows and no cone apex: one linear system gives it all."""
        return not self.degenerate and not self.dropped and not self.apex

    def solve_with(self, kept):
        """dx/dp, dlam/dp with only the degenerate rows in ``kept`` (others released)."""
        nx, na = self.form.nx, len(self.active)
        drop = [k for k in self.degenerate if k not in kept]
        ii = list(range(nx)) + [nx + k for k in range(na) if k not in drop]
        Ks = self.K[np.ix_(ii, ii)]
        if Ks.size and np.linalg.cond(Ks) > 1.0 / tol.KKT_SINGULAR_RCOND:
            return None
        dz = -np.linalg.solve(Ks, self.B[ii])
        dl = np.zeros((na, len(self.idx)))
        dl[[k for k in range(na) if k not in drop]] = dz[nx:]
        return dz[:nx], dl

    def jacobians(self):
        """(right, left) derivatives of the outputs V = (forces, reactions), (nv, q) each."""
        q = len(self.idx)
        nv = len(self.V0)
        plus = np.full((nv, q), np.nan)
        minus = np.full((nv, q), np.nan)
        deg = self.degenerate
        if not deg:
            s = self.solve_with([])
            if s is not None:
                plus = minus = self.Vx @ s[0] + self.Vp
                # the dependent active rows set aside must stay satisfied along the solution;
                # if a parameter breaks that structure (e.g. splits a tie) there is no
                # derivative along it
                rate = self._dropped_J @ s[0] + self.gPd
                atol = tol.DEGENERATE_RTOL * max(1.0, float(np.abs(self.B).max(initial=0.0)))
                self.broken = [j for j in range(q) if np.any(np.abs(rate[:, j]) > atol)]
                if self.broken:
                    plus = plus.copy()
                    plus[:, self.broken] = np.nan
                    minus = plus
            return plus, minus
        if len(deg) > tol.SENSITIVITY_MAX_DEGENERATE:
            self.warnings.append(f"{len(deg)} degenerate active constraints: too many "
                                 "combinations to resolve the one-sided derivatives")
            return plus, minus
        sols = {}
        for r_ in range(len(deg) + 1):
            for kept in itertools.combinations(deg, len(deg) - r_):
                sols[kept] = self.solve_with(list(kept))
        atol = tol.DEGENERATE_RTOL * max(1.0, float(np.abs(self.B).max(initial=0.0)))
        for j in range(q):
            for sign, target in ((1.0, plus), (-1.0, minus)):
                for kept, s in sols.items():
                    if s is None:
                        continue
                    dx, dl = s
                    ok = all(sign * dl[k, j] >= -atol for k in kept) and all(
                        sign * (self.JS[k] @ dx[:, j] + self.gP[k, j]) >= -atol
                        for k in deg if k not in kept)
                    if ok:
                        target[:, j] = self.Vx @ dx[:, j] + self.Vp[:, j]
                        break
        return plus, minus


def _tie_break_analysis(cp, a: _Analysis, p, idx) -> _Analysis:
    """The analysis of the tie-break stage (its formulation cached per active set)."""
    form = a.form
    strong = [k for k in range(len(a.active)) if k not in a.degenerate
              and a.rows[a.active[k]][0] != "zero"]
    key = ("lexicographic", tuple(a.active), tuple(a.degenerate))
    form2 = cp.memo(key, lambda: _lexicographic_form(form, a))
    lam_E = [a.lam[k] for k in range(len(a.active)) if a.rows[a.active[k]][0] == "zero"]
    xs2 = np.concatenate([a.xs, [a.lam[k] for k in strong], lam_E])
    a2 = _Analysis(cp, form2, key, xs2, None, p, idx, quiet_dependent=True)
    a2.evaluate()
    return a2


def _lexicographic_form(form: Formulation, a: _Analysis) -> Formulation:
    """The tie-break stage as a formulation: minimise |F|^2 over the optimal set.

    The optimal set of the convex first stage near ``x^`` is
    ``{x : g_E = 0, g_i = 0 for rows with lambda_i > 0, grad f(x) = J_+^T mu, other rows >= 0}``
    (``mu`` are new variables, the first-stage multipliers of the strongly active rows), so the
    minimum-norm solution is a smooth function of ``p`` while that structure holds.
    """
    x = form.x
    strong = [k for k in range(len(a.active)) if k not in a.degenerate
              and a.rows[a.active[k]][0] != "zero"]
    mu = ca.SX.sym("mu", len(strong))
    eqs = [a.rows[i][1] for i in a.active if a.rows[i][0] == "zero"]
    gplus = ca.vertcat(*[a.rows[a.active[k]][1] for k in strong]) if strong else ca.SX(0, 1)
    grad = ca.gradient(form.objective, x)
    stat = grad - (ca.jtimes(gplus, x, mu, True) if strong else 0)
    # the equality multipliers are free: project them out by adding them as variables too
    ne = len(eqs)
    nu = ca.SX.sym("nu", ne)
    gE = ca.vertcat(*eqs) if eqs else ca.SX(0, 1)
    if ne:
        stat = stat - ca.jtimes(gE, x, nu, True)
    blocks = [Block("zero", gE, "equilibrium"),
              Block("zero", gplus, "face", tuple(a.label(k) for k in strong)),
              Block("zero", stat, "face", tuple(f"optimality in {v}"
                                                for v in form.variable_names))]
    # every first-stage inequality row stays a constraint (weakly active or inactive ones)
    strong_rows = {a.active[k] for k in strong}
    for i, (kind, e, g_, lab, _) in enumerate(a.rows):
        if kind == "nonneg" and i not in strong_rows:
            blocks.append(Block(kind, ca.vec(e), g_, (lab,)))
    blocks.append(Block("nonneg", mu, "face_multipliers"))
    F = x[list(form.force_index)]
    x2 = ca.vertcat(x, mu, nu)
    return Formulation(criterion=form.criterion + " (tie-break)", x=x2, p=form.p,
                       objective=ca.sumsqr(F), blocks=tuple(blocks),
                       force_index=form.force_index, reaction_index=form.reaction_index,
                       x0=ca.vertcat(form.x0, ca.SX.zeros(len(strong) + ne)),
                       variable_names=form.variable_names
                       + tuple(f"mu{k}" for k in range(len(strong)))
                       + tuple(f"nu{k}" for k in range(ne)))


def _analyse(cp, xs, y, p, idx, tie_break: bool) -> tuple[_Analysis, str, list[str], dict]:
    """The analysis that gives the derivative of one solution: the first stage, or the
    tie-break stage where the first stage's KKT matrix is singular because of a tie."""
    a = _Analysis(cp, cp.form, "main", xs, y, p, idx)
    a.evaluate()
    warnings: list[str] = []
    info: dict = {"stationarity_residual": a.stationarity}
    method = "kkt_active_set"
    if a.singular and not a.degenerate and tie_break:
        a2 = _tie_break_analysis(cp, a, p, idx)
        warnings += a.warnings
        info["tie_break_stage"] = True
        info["stage2_stationarity_residual"] = a2.stationarity
        info["active_constraints"] = [a.label(k) for k in range(len(a.active))
                                      if a.rows[a.active[k]][0] != "zero"]
        a = a2
        method = "kkt_tie_break"
    else:
        info["active_constraints"] = [a.label(k) for k in range(len(a.active))
                                      if a.rows[a.active[k]][0] != "zero"]
    return a, method, warnings, info


def _finish(eq, a: _Analysis, idx, plus, minus):
    """(J (nv, q) with NaN where one-sided, one_sided (n,), one_sided_params, warnings)."""
    warnings: list[str] = []
    n = eq.n_muscles
    if a.broken:
        names = ", ".join(eq.p_names[idx[j]] for j in a.broken)
        warnings.append(f"changing {names} breaks the structure of the optimum (dependent "
                        f"active constraints {', '.join(a.dropped_labels)}: e.g. a tie between "
                        "muscles is split), so the solution is not differentiable along it "
                        "(NaN in those columns)")
    if a.singular and not a.degenerate:
        warnings.append("the KKT matrix on the active set is singular: the solution is not "
                        "differentiable here (non-unique optimum without a tie-break, or a "
                        "kink); the Jacobian is NaN")
    if a.apex:
        warnings.append("a friction cone sits at its apex (zero reaction): the derivative is "
                        "not defined there")
    same = np.isclose(plus, minus, rtol=1e-7, atol=1e-9)
    J = np.where(same, plus, np.nan)
    one_sided = np.zeros(n, bool)
    one_sided_params = {}
    deg_labels = {a.rows[a.active[k]][3] for k in a.degenerate}
    for i, m in enumerate(eq.model.muscles):
        diff = [eq.p_names[idx[j]] for j in range(len(idx))
                if not same[i, j] and np.isfinite(plus[i, j]) and np.isfinite(minus[i, j])]
        if diff or (m in deg_labels):
            one_sided[i] = True
            if diff:
                one_sided_params[m] = tuple(diff)
    if a.degenerate:
        warnings.append("degenerate active set (" + ", ".join(a.label(k) for k in a.degenerate)
                        + "): where the right and left derivatives differ the Jacobian is NaN "
                        "(see jacobian_plus / jacobian_minus)")
    return J, one_sided, one_sided_params, warnings


def optimisation_derivatives(cp, result, p, idx, hessian: bool | str) -> dict:
    """The derivatives of ``result`` (the compiled problem ``cp``'s solution at ``p``) with
    respect to the parameter entries ``idx``, as :func:`invstat.sensitivity` expects.

    Raises
    ------
    SolverError
        If the solve at the point has no solution.
    """
    if not st.has_solution(result.status) or not result.variables:
        raise SolverError(f"criterion {cp.name!r}: the solve at the point of "
                          f"differentiation ended with status {result.status!r} "
                          f"({' '.join(result.message.split())}); no derivative there")
    eq, form = cp.eq, cp.form
    warnings = []
    if result.status == "optimal_inaccurate":
        warnings.append("the solve at the point was flagged optimal_inaccurate; derivatives "
                        "inherit its accuracy")
    xs = result.decision_vector
    y = form.stack_multipliers(result.multipliers)
    a, method, w2, info = _analyse(cp, xs, y, p, idx, result.tie_break is not None)
    info = {"backend": cp.backend, **info}
    warnings += w2 + a.warnings
    info["degenerate_constraints"] = [a.label(k) for k in a.degenerate]
    plus, minus = a.jacobians()
    J, one_sided, one_sided_params, w3 = _finish(eq, a, idx, plus, minus)
    warnings += w3
    n = eq.n_muscles
    if cp.backend == "ipopt" and form.eliminated and method == "kkt_active_set":
        Jn = _nlpsol_jacobian(cp, xs, p, idx)
        if Jn is not None:
            info["nlpsol_vs_kkt"] = float(np.nanmax(np.abs(Jn - J), initial=0.0))
    out = {"forces": np.asarray(result.x, float), "jacobian": J[:n], "reactions": a.V0[n:],
           "reaction_jacobian": J[n:], "reaction_names": a.rnames, "method": method,
           "reaction_split": split_of_solution(eq, form, xs, p),
           "one_sided": one_sided, "one_sided_params": one_sided_params,
           "warnings": warnings, "info": info}
    if a.degenerate:
        out["jacobian_plus"] = plus[:n]
        out["jacobian_minus"] = minus[:n]
    if hessian:
        Hs = None
        if not a.singular and not a.degenerate:
            Hs = _kkt_hessian(cp, a, p, idx)
        if Hs is None:
            Hs = np.full((len(a.V0), len(idx), len(idx)), np.nan)
            if a.degenerate:
                warnings.append("no Hessian at a degenerate active set (NaN)")
        Hs[np.isnan(J)] = np.nan
        out["hessian"], out["reaction_hessian"] = Hs[:n], Hs[n:]
    return out


def jacobians_many(cp, chunk: CaseChunk, results: CaseResults, idx,
                   done: np.ndarray | None = None) -> np.ndarray:
    """(c, n, q) ``dF/dp`` of every solved case of a batch (NaN for a case without solution
    and where a derivative is one-sided), equal to :func:`invstat.sensitivity`'s. ``done``
    ((c,) bool): rows the caller differentiated already (skipped, NaN).

    The cases whose active set is regular (no degenerate or dependent row, no tie-break
    stage) and shared are evaluated together: one mapped call of the KKT function of that
    active set, one stacked linear solve; the others one by one, as :func:`invstat.sensitivity`
    does.
    """
    c, n, q = chunk.n_cases, cp.eq.n_muscles, len(idx)
    J = np.full((c, n, q), np.nan)
    X, Y = results.variables, results.multipliers
    if X is None or Y is None:
        return J
    tied = (results.tie_break if results.tie_break is not None else np.zeros(c, bool))
    groups: dict[tuple, list[tuple[int, _Analysis]]] = {}
    solved = np.isfinite(results.forces).all(axis=1) & np.isfinite(X).all(axis=1)
    if done is not None:  # rows already differentiated by the caller (left NaN here)
        solved &= ~done
    for i in np.flatnonzero(solved):
        p = chunk.parameters(int(i))
        a = _Analysis(cp, cp.form, "main", X[i], Y[i], p, idx)
        if a.regular:
            groups.setdefault(tuple(a.active), []).append((int(i), a))
            continue
        J[i] = _one(cp, a, p, idx, bool(tied[i]))
    for members in groups.values():
        fun = members[0][1].kkt_function()[0]
        m = len(members)
        per: list[list[np.ndarray] | None] = [None]  # one case: evaluate() computes it
        if m > 1:
            xs = np.column_stack([a.xs for _, a in members])
            lam = np.column_stack([a.lam for _, a in members])
            P = np.column_stack([a.p for _, a in members])
            outs = [np.asarray(v, float) for v in fun.map(m)(xs, lam, P)]
            per = [[o[:, j * (o.shape[1] // m):(j + 1) * (o.shape[1] // m)] for o in outs]
                   for j in range(m)]
        for (row, a), values in zip(members, per, strict=True):
            a.evaluate(values)
            if a.singular:
                J[row] = _one(cp, a, a.p, idx, bool(tied[row]))
                continue
            plus, minus = a.jacobians()
            Ji, *_ = _finish(cp.eq, a, idx, plus, minus)
            J[row] = Ji[:n]
    return J


def _one(cp, a: _Analysis, p, idx, tie_break: bool) -> np.ndarray:
    """(n, q) dF/dp of one case by the one-at-a-time path (as :func:`invstat.sensitivity`)."""
    if not a.evaluated:
        a.evaluate()
    if a.singular and not a.degenerate and tie_break:
        a = _tie_break_analysis(cp, a, p, idx)
    plus, minus = a.jacobians()
    J, *_ = _finish(cp.eq, a, idx, plus, minus)
    return J[:cp.eq.n_muscles]


def _effective_parameters(n_p: int, idx):
    """MX inputs ``(Pn, S)`` and ``P = Pn`` with the entries ``idx`` replaced by ``S``."""
    q = len(idx)
    E = np.zeros((n_p, q))
    E[list(idx), range(q)] = 1.0
    keep = np.ones(n_p)
    keep[list(idx)] = 0.0
    Pn = ca.MX.sym("Pn", n_p)
    S = ca.MX.sym("S", q)
    return Pn, S, ca.diag(ca.DM(keep)) @ Pn + ca.DM(E) @ S


def _kkt_hessian(cp, a: _Analysis, p, idx):
    """Second derivatives of the outputs: a rootfinder on the KKT residual, differentiated
    twice (cached per formulation, active set and parameters)."""
    q = len(idx)
    nv = int(a.V.numel())
    form = a.form
    x, P = form.x, form.p
    Rz, z, V = a.Rz, a.z, a.V

    def build():
        rf = ca.rootfinder("kkt_root", "newton", ca.Function("R", [z, P], [Rz]),
                           {"abstol": 1e-13, "error_on_fail": False})
        Vf = ca.Function("V", [x, P], [V])
        Pn, S, Peff = _effective_parameters(int(P.numel()), idx)
        Z0 = ca.MX.sym("Z0", int(z.numel()))
        out = Vf(rf(Z0, Peff)[:form.nx], Peff)
        Hm = ca.jacobian(ca.vec(ca.jacobian(out, S)), S)
        return ca.Function("H", [Pn, S, Z0], [Hm])

    fH = cp.memo(("hessian", a.form_key, tuple(a.active), tuple(idx)), build)
    s0 = np.array([p[i] for i in idx], float)
    Hv = np.asarray(fH(p, s0, np.concatenate([a.xs, a.lam])), float)
    return Hv.reshape(q, nv, q).transpose(1, 0, 2)


def _nlpsol_jacobian(cp, xs, p, idx):
    """Parametric sensitivity of an Ipopt solve (casadi nlpsol, clip_inactive_lam), cached per
    formulation and parameters."""
    eq, form = cp.eq, cp.form
    x, P = form.x, form.p

    def build():
        g, lbg, ubg = nlp_constraint_rows(form.blocks)
        V, _ = _output_expression(eq, form)
        opts: dict[str, Any] = {**IPOPT_OPTIONS, "clip_inactive_lam": True}
        try:
            nlp = ca.nlpsol("invstat_sensitivity", "ipopt",
                            {"x": x, "p": P, "f": form.objective, "g": ca.vertcat(*g)}, opts)
        except RuntimeError:  # pragma: no cover - an Ipopt build without the option
            return None
        Pn, S, Peff = _effective_parameters(int(P.numel()), idx)
        X0 = ca.MX.sym("X0", form.nx)
        sol = nlp(x0=X0, p=Peff, lbg=ca.DM(lbg), ubg=ca.DM(ubg))
        out = ca.Function("V", [x, P], [V])(sol["x"], Peff)
        return ca.Function("J", [Pn, S, X0], [ca.jacobian(out, S)]), int(V.numel())

    built = cp.memo(("nlpsol", tuple(idx)), build)
    if built is None:  # pragma: no cover
        return None
    fJ, nv = built
    s0 = np.array([p[i] for i in idx], float)
    return np.asarray(fJ(p, s0, xs), float).reshape(nv, len(idx))
