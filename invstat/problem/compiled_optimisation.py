"""The compiled optimisation problem of an optimisation criterion on one model.

Built once from the criterion's :class:`~invstat.problem.formulation.Formulation`: the backend's
compiled problem (Clarabel for linear/quadratic objectives and cones, Ipopt otherwise, or as the
``backend`` option says), the objective and constraint functions of the KKT conditions
(:mod:`invstat.problem.kkt`) and, lazily, the tie-break stage (:mod:`invstat.problem.uniqueness`).
One case (:meth:`CompiledOptimisation.solve`):

1. the backend solves; infeasible: the binding limits are named
   (:func:`~invstat.problem.diagnosis.diagnose_infeasible`), no forces;
2. every Ipopt optimum, and any optimum the backend reports inaccurate (Ipopt's
   Solved_To_Acceptable_Level, Clarabel's AlmostSolved) or whose reported forces leave the
   equilibrium above ``tolerances.EQUILIBRIUM_RTOL``, is polished on its active set
   (:func:`~invstat.problem.kkt.polish`); the polished point replaces the solver's, with status
   ``"optimal"``, only when it is a verified KKT point (``info["polish"]`` lists the active
   rows);
3. where the optimum may not be unique in ``F`` (:func:`~invstat.problem.uniqueness.
   may_be_nonunique`), the minimum-norm tie-break stage runs (``tie_break="min_norm"``,
   conic problems): :attr:`invstat.Result.tie_break`, ``nonunique``;
4. the forces as reported (:func:`reported_forces`) and the solution's decision variables and
   multipliers go into the :class:`~invstat.Result`.

Many cases (:meth:`CompiledOptimisation.solve_many`) run the same steps batched: the backend's
``solve_many`` (Clarabel: the one kept solver given each case's data, exactly as
:meth:`solve`; Ipopt: warm-started from the previous case, then polished, the unpolished cases
re-solved cold), the same polish, uniqueness test
(a mapped Hessian prefilter first) and tie-break stage (2 width LPs instead of the ``2 n``
force-range LPs for the ``nonunique`` flag), one mapped residual call. Any case whose fast path
is not plainly ``optimal`` (infeasible, iteration limit, residual above tolerance, a failed
tie-break stage) is re-solved with :meth:`solve`, so its status, message and forces are the
one-at-a-time ones (the reference path; ``CaseResults.fallback`` counts them). A compiled,
certified solver plugs in as another backend: its uncertified cases take the same fallback.

The compiled LP solver (:mod:`invstat.problem.backends.active_set`) is that solver for linear
objectives without cones, and for quadratic ones whose Hessian is zero in the forces
(:func:`~invstat.problem.backends.active_set.eligible`): under ``backend="auto"`` (and
``tie_break="min_norm"``) both :meth:`CompiledOptimisation.solve` and
:meth:`CompiledOptimisation.solve_many` run it first (its data kernel specialised to a
chunk's varied entries in a batch); its certified cases are reported as they are (the exact
minimum-norm tie-break and ``nonunique`` flag included; the force ranges in ``solve()``
only), the others by the reference backend as above. Whatever the route, the tie-break of
such an objective is the exact one
(:class:`~invstat.problem.uniqueness.ExactTieBreak`).

**The compiled dual Newton solver.** With ``backend="auto"``, a criterion with separable muscle
costs (:meth:`invstat.Criterion.separable`) and the reactions eliminated is solved by the
dual Newton solver (:mod:`invstat.problem.backends.dual_newton`): one JIT-compiled, mapped
CasADi function gives the forces, multipliers, certificate and (with ``wrt``) Jacobians of
every case; :meth:`solve` evaluates the same algorithm for its one case. A case it certifies
is the answer (solver ``"dual_newton"``); any other case is solved by the reference backend
exactly as above (:meth:`solve` and the batch alike; ``CaseResults.fallback`` counts them).
``backend="clarabel"`` or ``"ipopt"`` force the reference backend.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np

import invstat.statics.checks as checks
from invstat import status as st
from invstat import tolerances as tol
from invstat.errors import InvstatError, InvstatWarning
from invstat.problem.backends import (
    DUAL_NEWTON_JIT_MIN_CASES,
    IPOPT_WARM_START,
    ActiveSetProblem,
    ClarabelProblem,
    DualNewton,
    IpoptProblem,
    Solution,
    dual_newton_not_applicable,
    dual_newton_steps,
    get_backend,
    select_backend,
)
from invstat.problem.backends.active_set import FaceSolutions, eligible
from invstat.problem.cases import CaseChunk, CaseResults
from invstat.problem.compiled import CompiledProblem
from invstat.problem.diagnosis import diagnose_infeasible
from invstat.problem.formulation import Formulation
from invstat.problem.jit import MappedFunction
from invstat.problem.kkt import KKTFunctions, Polished, polish
from invstat.problem.results import result_from_forces
from invstat.problem.uniqueness import (
    ExactTieBreak,
    TieBreakStage,
    hessian_may_tie,
    may_be_nonunique,
    uniqueness_pieces,
)
from invstat.result import Result, TieBreak
from invstat.statics.determinacy import (
    reactions_of_solutions,
    split_of_solution,
    splits_of_solutions,
)

__all__ = ["LP_CHUNK", "CompiledOptimisation", "reported_forces"]


def reported_forces(form: Formulation, X: np.ndarray) -> np.ndarray:
    """(c, n) muscle forces as reported from decision vectors ``X`` ((c, nx) or (nx,)): a
    force below the solver's tolerance (``tolerances.FACE_RTOL`` of the largest, at least 1 N)
    is exactly zero, and under tension only a negative at the feasibility tolerance is a zero
    (the equilibrium of the reported forces is still checked)."""
    X = np.atleast_2d(np.asarray(X, float))
    fi = np.asarray(form.force_index)
    if fi.size and np.array_equal(fi, np.arange(fi[0], fi[0] + fi.size)):
        F = X[:, fi[0]:fi[0] + fi.size].copy()  # a block of columns: one plain copy
    else:
        F = np.take(X, fi, axis=1)
    mag = np.abs(F)
    small = tol.FACE_RTOL * np.maximum(np.max(mag, axis=1, initial=0.0), 1.0)
    np.copyto(F, 0.0, where=mag < small[:, None])
    if "tension" in form.groups:
        np.maximum(F, 0.0, out=F)
    return F


#: Cases per batch chunk for criteria solved by the compiled LP solver (batched numpy).
LP_CHUNK = 4096


class CompiledOptimisation(CompiledProblem):
    """An optimisation criterion compiled on one model (see the module docstring).

    Attributes
    ----------
    form : Formulation
    backend : str
        ``"clarabel"`` or ``"ipopt"``.
    backend_problem : ClarabelProblem or IpoptProblem
        The backend's compiled problem.
    functions : KKTFunctions
    tie_break_enabled : bool
        ``tie_break="min_norm"`` and a conic problem.
    dual_newton : DualNewton or None
        The compiled, certified solver (``backend="auto"``, separable costs, reactions
        eliminated); None otherwise.
    dual_newton_reason : str
        Why it is None (empty when it is not).
    """

    kind = "optimisation"

    def __init__(self, criterion, eq, form: Formulation):
        super().__init__(criterion, eq)
        self.form = form
        backend = select_backend(criterion.params.get("backend", "auto"), form)
        self.backend = backend.name
        self.backend_problem = backend.compile(form)
        self.functions = KKTFunctions(form)
        self.tie_break_enabled = (criterion.params.get("tie_break", "min_norm") == "min_norm"
                                  and form.conic)
        # -- the compiled LP solver: exact tie-break for every route of a linear
        # formulation; under backend="auto" it solves first and Clarabel takes what it does
        # not certify
        self.exact_tie_break: ExactTieBreak | None = None
        self.compiled_lp: ActiveSetProblem | None = None
        if (self.tie_break_enabled and eligible(form)
                and isinstance(self.backend_problem, ClarabelProblem)):
            lp = ActiveSetProblem(form, reference=self.backend_problem)
            self.exact_tie_break = ExactTieBreak(form, lp)
            if criterion.params.get("backend", "auto") == "auto":
                self.compiled_lp = lp
        self._tie: TieBreakStage | None = None
        self._warm: IpoptProblem | None = None
        self._residual: ca.Function | None = None
        self.dual_newton: DualNewton | None = None
        self.dual_newton_reason = ("backend forced by the option backend"
                                   if criterion.params.get("backend", "auto") != "auto"
                                   else (dual_newton_not_applicable(form)
                                         or ("" if eq.k else "no equilibrium rows to solve")))
        if not self.dual_newton_reason:
            steps = criterion.params.get("newton_steps", "auto")
            self.dual_newton = DualNewton(form, eq, dual_newton_steps(form.separable)
                                          if steps == "auto" else int(steps))

    @property
    def compiled_kernels(self) -> bool:
        """True when batches run a compiled (JIT-able, mapped) solver: the dual Newton one, or
        the compiled LP solver (its data kernels)."""
        return self.dual_newton is not None or self.compiled_lp is not None

    @property
    def chunk_cases(self) -> int | None:
        """:data:`LP_CHUNK` for the compiled LP solver (batched numpy), else None."""
        return LP_CHUNK if self.dual_newton is None and self.compiled_lp is not None else None

    @property
    def jit_min_cases(self) -> int | None:
        # compiling the dual Newton kernel takes 1-4 s; the virtual machine does ~10 us/case
        return DUAL_NEWTON_JIT_MIN_CASES if self.dual_newton is not None else None

    # -- pieces ----------------------------------------------------------------------------
    @property
    def tie_break_stage(self) -> TieBreakStage:
        """The minimum-norm second stage (compiled on first use)."""
        if self._tie is None:
            self._tie = TieBreakStage(self.form, self.functions)
        return self._tie

    def objective(self, x, p) -> float:
        """The objective at ``x``."""
        return float(self.functions.f(x, p))

    def balance(self, p, x) -> float:
        """Relative equilibrium residual of the forces reported from ``x`` (inf if not
        finite)."""
        F = reported_forces(self.form, x)[0]
        if not np.all(np.isfinite(F)):
            return np.inf
        r = (np.asarray(x, float)[self.form.reaction_index]
             if self.form.reaction_index is not None else None)
        return self.eq.residual(F, r, p)

    def may_be_nonunique(self, p, x, multipliers) -> bool:
        """The uniqueness test (:func:`~invstat.problem.uniqueness.may_be_nonunique`)."""
        return may_be_nonunique(self.form, self.functions, p, x, multipliers)

    # -- one case --------------------------------------------------------------------------
    def solve(self, p) -> Result:
        t0 = time.perf_counter()
        res = self._solve(np.asarray(p, float))
        return replace(res, solve_time=time.perf_counter() - t0)

    def _solve(self, p: np.ndarray) -> Result:
        if self.dual_newton is not None:
            t0 = time.perf_counter()
            out = self.dual_newton.solve_all(p)
            if out["certified"]:
                sol = self.dual_newton_solution(out, time.perf_counter() - t0)
                return self.result_from_solution(p, sol)
            res = self.solve_reference(p)
            return replace(res, info={**res.info, "dual_newton": (
                f"not certified (KKT residual {float(out['kkt']):.1e}, equilibrium residual "
                f"{float(out['residual']):.1e}, or a degenerate or near-changing active set); "
                f"solved by the reference backend {self.backend}")})
        if self.compiled_lp is not None:
            with self._lock:
                face, refs = self.compiled_lp.solve_faces(p[:, None])
            if face.certified[0]:
                res = self.result_from_face(p, face, 0, ranges=True)
                if res.status == "optimal":
                    return res
            return self.solve_reference(p, refs[0])
        return self.solve_reference(p)

    def solve_reference(self, p: np.ndarray, sol: Solution | None = None) -> Result:
        """The reference backend's answer at ``p`` (``sol``: its solution, if already made)."""
        if sol is None:
            with self._lock:
                sol = self.backend_problem.solve(p)
        return self.result_from_solution(p, sol)

    def result_from_face(self, p, face: FaceSolutions, j: int, *, ranges: bool) -> Result:
        """The :class:`~invstat.Result` of case ``j`` of the compiled LP solver's certified
        ``face`` at ``p`` (``ranges``: with the force ranges of a tie, as :meth:`solve`)."""
        assert self.compiled_lp is not None
        form, eq = self.form, self.eq
        sol = self.compiled_lp.solution(face, j)
        x, y = sol.x, sol.multipliers
        message = st.message("optimal", objective_class=form.objective_class,
                             solver=self.compiled_lp.solver_name)
        info = {"objective_class": form.objective_class,
                "reactions_eliminated": form.eliminated, "native_status": sol.native_status,
                "active_set": {"strong": int(face.S[j].sum()), "weak": int(face.W[j].sum())}}
        tie = None
        nonunique = bool(face.nonunique[j])
        if face.tied[j]:
            force_ranges: dict[str, tuple[float, float]] = {}
            if ranges:
                assert self.exact_tie_break is not None
                with self._lock:
                    lo, hi = self.exact_tie_break.ranges(p, face.S[j], x)
                force_ranges = {m: (a, b) for m, a, b in zip(eq.model.muscles, lo, hi,
                                                             strict=True)}
                if nonunique:
                    scale = max(float(np.max(np.abs(x[form.force_index]), initial=0.0)), 1.0)
                    free = [m for m, a, b in zip(eq.model.muscles, lo, hi, strict=True)
                            if b - a > tol.NONUNIQUE_RTOL * scale]
                    message += st.message("nonunique", free=", ".join(free))
            elif nonunique:
                message += st.message("nonunique_batch")
            tie = TieBreak(rule="min_norm", solver=self.compiled_lp.solver_name, applied=True,
                           force_ranges=force_ranges)
        F = reported_forces(form, x)[0]
        r = x[form.reaction_index] if form.reaction_index is not None else None
        return result_from_forces(
            eq, p, F, status="optimal", message=message, reaction_scalars=r,
            reaction_split=split_of_solution(eq, form, x, p), fun=self.objective(x, p),
            nonunique=nonunique, info=info, criterion=self.name,
            solver=self.compiled_lp.solver_name, nit=sol.nit,
            kkt_residual=self.compiled_lp.kkt_residual(p, x, y),
            variables=dict(zip(form.variable_names, x.tolist(), strict=True)),
            multipliers=form.split_multipliers(y), tie_break=tie)

    def dual_newton_solution(self, out: dict, seconds: float) -> Solution:
        """The :class:`~invstat.problem.backends.Solution` of one certified case of the dual
        Newton solver (``out``: one row of its outputs)."""
        assert self.dual_newton is not None
        return Solution(x=np.asarray(out["forces"], float), status="optimal",
                        native_status="certified", fun=float(out["fun"]),
                        nit=self.dual_newton.steps, solve_time=seconds,
                        kkt_residual=float(out["kkt"]), solver="dual_newton",
                        multipliers=np.asarray(out["multipliers"], float))

    def polish(self, p, x) -> Polished | None:
        """The verified KKT point of the active set of ``x`` (:func:`invstat.problem.kkt.
        polish`), or None."""
        return polish(self.form, self.functions, p, x)

    def result_from_solution(self, p, sol: Solution) -> Result:
        """The :class:`~invstat.Result` of a backend's solution at ``p``: the diagnosis of an
        infeasible problem, the polish, the uniqueness test and tie-break, the reported forces
        (steps 1-4 of the module docstring)."""
        p = np.asarray(p, float)
        form, eq = self.form, self.eq
        n = eq.n_muscles
        common: dict[str, Any] = {"criterion": self.name, "solver": sol.solver, "nit": sol.nit,
                                  "kkt_residual": sol.kkt_residual}
        info = {"objective_class": form.objective_class,
                "reactions_eliminated": form.eliminated, "native_status": sol.native_status}
        if sol.status == "infeasible":
            msg = diagnose_infeasible(self.name, eq, form, p)
            return result_from_forces(eq, p, np.full(n, np.nan), status="infeasible",
                                      message=msg, info=info, **common)
        if not st.has_solution(sol.status):
            msg = st.message("stopped", solver=sol.solver, native=sol.native_status,
                             status=sol.status, why=sol.message or "no usable solution")
            if sol.status == "iteration_limit":
                msg += ("Try backend=\"ipopt\" or check the model's scale."
                        if sol.solver != "ipopt"
                        else "Check the model's scale and the criterion's options.")
            return result_from_forces(eq, p, np.full(n, np.nan), status=sol.status,
                                      message=msg, info=info, **common)
        x, y = sol.x, sol.multipliers
        warn: list[str] = []
        status = sol.status
        message = st.message("optimal", objective_class=form.objective_class,
                             solver=sol.solver)
        if sol.status == "optimal_inaccurate":
            message = st.message("inaccurate", solver=sol.solver, native=sol.native_status)
        fun1 = sol.fun
        # polish what the solver left inaccurate, and every Ipopt point (its answer near a
        # degenerate bound depends on the start; the polished one does not). Not the other
        # accurate Clarabel points: the batch reports those unpolished too.
        if (status == "optimal_inaccurate" or sol.solver == "ipopt"
                or self.balance(p, x) > tol.EQUILIBRIUM_RTOL):
            polished = self.polish(p, x)
            if polished is not None:
                x, y = polished.x, polished.multipliers
                fun1 = self.objective(x, p)
                common["kkt_residual"] = polished.kkt_residual
                info["polish"] = {"active": polished.active,
                                  "kkt_residual": polished.kkt_residual,
                                  "iterations": polished.iterations}
                if status != "optimal":
                    message = (f"optimal ({form.objective_class} objective, {sol.solver} "
                               f"{sol.native_status}, polished: Newton on the KKT conditions "
                               f"of the active set, verified to {tol.KKT_RTOL:g})")
                status = "optimal"
        nonunique = False
        tie = None
        exact = None
        if self.tie_break_enabled and self.exact_tie_break is not None:
            # the exact tie-break (one definition with the compiled solver): the row sets of
            # this point, refined and certified; where certified it decides the point
            face = self.exact_tie_break.from_point(p, x, y)
            if face.certified[0]:
                exact = face
        if exact is not None:
            if exact.tied[0]:
                x = exact.x[0]
                nonunique = bool(exact.nonunique[0])
                with self._lock:
                    lo, hi = self.exact_tie_break.ranges(  # type: ignore[union-attr]
                        p, exact.S[0], x)
                scale = max(float(np.max(np.abs(x[form.force_index]), initial=0.0)), 1.0)
                tie = TieBreak(rule="min_norm", solver=ExactTieBreak.solver, applied=True,
                               force_ranges={m: (a, b) for m, a, b in
                                             zip(eq.model.muscles, lo, hi, strict=True)})
                if nonunique:
                    free = [m for m, a, b in zip(eq.model.muscles, lo, hi, strict=True)
                            if b - a > tol.NONUNIQUE_RTOL * scale]
                    message += st.message("nonunique", free=", ".join(free))
        elif (self.tie_break_enabled and sol.solver != "dual_newton"
              and self.may_be_nonunique(p, x, y)):  # a certified dual Newton optimum is unique
            with self._lock:
                s2, lo, hi = self.tie_break_stage.solve(p, x, fun1)
            if st.has_solution(s2.status):
                F2 = s2.x[form.force_index]
                scale = max(float(np.max(np.abs(F2), initial=0.0)), 1.0)
                width = hi - lo
                nonunique = bool(np.nanmax(width, initial=0.0) > tol.NONUNIQUE_RTOL * scale)
                # the second stage's relaxed face rows carry large numbers (grad f . x*), so
                # its equilibrium can be less accurate than the first stage's: where the
                # optimum is unique anyway, keep the first stage unless the second balances the
                # load as well
                applied = nonunique or self.balance(p, s2.x) <= tol.EQUILIBRIUM_RTOL
                if applied:
                    x = s2.x
                tie = TieBreak(rule="min_norm", solver=self.tie_break_stage.solver,
                               applied=applied,
                               force_ranges={m: (a, b) for m, a, b in
                                             zip(eq.model.muscles, lo, hi, strict=True)})
                if nonunique:
                    free = [m for m, w_ in zip(eq.model.muscles, width, strict=True)
                            if w_ > tol.NONUNIQUE_RTOL * scale]
                    message += st.message("nonunique", free=", ".join(free))
            else:
                warn.append(f"the minimum-norm tie-break stage failed ({s2.native_status}); "
                            "the first-stage solution is reported and may not be unique")
        F = reported_forces(form, x)[0]
        r = x[form.reaction_index] if form.reaction_index is not None else None
        return result_from_forces(
            eq, p, F, status=status, message=message, reaction_scalars=r,
            reaction_split=split_of_solution(eq, form, x, p), fun=self.objective(x, p),
            nonunique=nonunique, warnings=tuple(warn), info=info,
            variables=dict(zip(form.variable_names, x.tolist(), strict=True)),
            multipliers=form.split_multipliers(y), tie_break=tie, **common)

    # -- many cases ------------------------------------------------------------------------
    def _first_stage(self, P: np.ndarray):
        """Backend solutions of every column of ``P``, polished as :meth:`solve` polishes (an
        Ipopt point the polish declines gets the status ``"unpolished"``: not plainly
        optimal, so it is re-solved by :meth:`solve`)."""
        c = P.shape[1]
        if self.backend == "clarabel":
            sols = self.backend_problem.solve_many(P)
        else:
            if self._warm is None:
                self._warm = get_backend("ipopt").compile(self.form, **IPOPT_WARM_START)
            sols = self._warm.solve_many(P, warm_start=True)
        X = np.full((c, self.form.nx), np.nan)
        Y = np.full((c, self.form.n_multipliers), np.nan)
        status = np.empty(c, object)
        nit = np.zeros(c, np.int32)
        fun = np.full(c, np.nan)
        for i, sol in enumerate(sols):
            X[i], Y[i], status[i], nit[i], fun[i] = (sol.x, sol.multipliers, sol.status,
                                                      sol.nit, sol.fun)
            if self.backend == "ipopt" and st.has_solution(sol.status):
                polished = self.polish(P[:, i], sol.x)
                if polished is not None:
                    X[i], Y[i], status[i] = polished.x, polished.multipliers, "optimal"
                else:
                    # an unpolished Ipopt point depends on its start (warm here, cold in
                    # solve()) where a bound is degenerate: the reference path decides
                    status[i] = "unpolished"
        return X, Y, status, nit, fun

    def _tied(self, P, X, Y, ok) -> np.ndarray:
        """:meth:`may_be_nonunique` for the ``ok`` cases, after a mapped Hessian prefilter
        (each stage's CasADi pieces from one mapped call)."""
        out = np.zeros(P.shape[1], bool)
        cols = np.flatnonzero(ok)
        if not cols.size:
            return out
        nx = self.form.nx
        H = self.functions.H
        Hall = np.asarray(H.map(cols.size)(X[cols].T, P[:, cols]) if cols.size > 1
                          else H(X[cols[0]], P[:, cols[0]]), float).reshape(nx, cols.size, nx)
        cand = np.array([i for j, i in enumerate(cols)
                         if hessian_may_tie(Hall[:, j, :], self.form.force_index)], np.intp)
        if cand.size:
            pieces = uniqueness_pieces(self.functions, P[:, cand], X[cand])
            for i, piece in zip(cand, pieces, strict=True):
                out[i] = may_be_nonunique(self.form, self.functions, P[:, i], X[i], Y[i],
                                          pieces=piece)
        return out

    def solve_many(self, chunk: CaseChunk, *, wrt: tuple[str, ...] = (), jit: bool = False,
                   threads: int = 1, diagnostics: bool = True,
                   reactions: bool = False) -> CaseResults:
        out = self._solve_many(chunk, tuple(wrt), jit, threads)
        if reactions and self.form.reaction_index is not None and out.variables is not None:
            # the criterion's own reactions (decision variables) and their split, as solve()
            rows = np.flatnonzero(np.all(np.isfinite(out.variables), axis=1))
            ns = len(self.eq.model.supports)
            R = np.full((chunk.n_cases, 3 * ns), np.nan)
            split = ["minimum_norm"] * chunk.n_cases
            if rows.size:
                X, P = out.variables[rows], chunk.P[:, rows]
                R[rows] = reactions_of_solutions(
                    self.eq, X[:, self.form.reaction_index], P).reshape(rows.size, -1)
                for i, s in zip(rows, splits_of_solutions(self.eq, self.form, X, P),
                                strict=True):
                    split[i] = s
            out.reactions, out.reaction_split = R, split
        return out

    def _solve_many(self, chunk: CaseChunk, wrt: tuple[str, ...], jit: bool,
                    threads: int) -> CaseResults:
        if self.dual_newton is not None:
            return self._solve_compiled(chunk, wrt, jit, threads)
        rejected = self.screen(chunk)
        keep = np.setdiff1d(np.arange(chunk.n_cases),
                            np.fromiter(rejected, np.intp, len(rejected)))
        c, n, form = chunk.n_cases, self.eq.n_muscles, self.form
        out = CaseResults(forces=np.full((c, n), np.nan),
                          status=np.full(c, st.codes(["plan_error"])[0], np.int8),
                          residual=np.full(c, np.nan), nit=np.zeros(c, np.int32),
                          nonunique=np.zeros(c, bool), message=[""] * c,
                          method=(f"batch_{self.compiled_lp.solver_name}"
                                  if self.compiled_lp is not None else f"batch_{self.backend}"),
                          variables=np.full((c, form.nx), np.nan),
                          multipliers=np.full((c, form.n_multipliers), np.nan),
                          tie_break=np.zeros(c, bool))
        if keep.size:
            every = keep.size == c  # (sorted, distinct): keep is 0..c-1, no copies
            sub = chunk if every else chunk.subset(keep)
            with self._lock:  # one solver state per compiled problem (Dask workers: threads)
                part = (self._solve_kept_compiled(sub, jit, threads, wrt)
                        if self.compiled_lp is not None else self._solve_kept(sub))
            for name in ("forces", "status", "residual", "nit", "nonunique", "variables",
                         "multipliers", "tie_break"):
                if every:
                    setattr(out, name, getattr(part, name))
                else:
                    getattr(out, name)[keep] = getattr(part, name)
            assert out.message is not None and part.message is not None
            if every:
                out.message = list(part.message)
            else:
                for j, i in enumerate(keep):
                    out.message[i] = part.message[j]
            out.fallback = part.fallback
        out.reject(rejected)
        return out

    def _solve_kept(self, chunk: CaseChunk) -> CaseResults:
        P = chunk.P
        c = chunk.n_cases
        form = self.form
        X, Y, status, nit, fun = self._first_stage(P)
        ok = status == "optimal"
        failed2 = np.zeros(c, bool)
        nonunique = np.zeros(c, bool)
        tie = np.zeros(c, bool)
        if self.exact_tie_break is not None and ok.any():
            # the exact tie-break of every solved case, as solve() does; a case it does not
            # certify is left to the one-at-a-time path
            for i in np.flatnonzero(ok):
                face = self.exact_tie_break.from_point(P[:, i], X[i], Y[i])
                if not face.certified[0]:
                    failed2[i] = True
                elif face.tied[0]:
                    X[i] = face.x[0]
                    nonunique[i] = face.nonunique[0]
                    tie[i] = True
        elif self.tie_break_enabled and ok.any():
            tied = self._tied(P, X, Y, ok)
            if tied.any():
                cols = np.flatnonzero(tied)
                x2, good, nonu, width_ok = self.tie_break_stage.solve_many(
                    P[:, cols], X[cols], fun[cols])
                X[cols[good]] = x2[good]
                failed2[cols[~(good & width_ok)]] = True  # the one-at-a-time solve decides
                nonunique[cols] = nonu & good & width_ok
                tie[cols] = good
        F = reported_forces(form, X)
        residual = np.full(c, np.nan)
        if ok.any():
            cols = np.flatnonzero(ok)
            residual[cols] = self._residuals(P[:, cols], F[cols], X[cols])
        fallback = ~ok | ~(residual <= tol.EQUILIBRIUM_RTOL) | failed2
        return self._finish_batch(P, F, X, Y, residual, nit, nonunique, tie, fallback,
                                  self.backend)

    def _solve_kept_compiled(self, chunk: CaseChunk, jit: bool = False, threads: int = 1,
                             wrt: tuple[str, ...] = ()) -> CaseResults:
        """The compiled LP solver's batch (:meth:`ActiveSetProblem.solve_faces`, the data from
        its kernel specialised to the chunk's varied entries; with ``wrt``, the kernel of the
        batch's derivatives, whose data they reuse): certified cases as they are, the others
        re-solved by the reference backend."""
        lp = self.compiled_lp
        assert lp is not None
        P = chunk.P
        c = chunk.n_cases
        form = self.form
        k = lp.kernel(chunk.index, chunk.base, tuple(self.eq.index(w) for w in wrt), jit)
        data = lp.evaluate_kernel(k, P, threads)
        face, _ = lp.solve_faces(P, data)
        ok = face.certified.copy()
        X = face.x.copy()
        Y = np.where(ok[:, None], lp.stack_many(face.y, face.z), np.nan)
        F = reported_forces(form, X)
        residual = np.full(c, np.nan)
        if ok.any():
            cols = np.flatnonzero(ok)
            residual[cols] = self._chunk_residuals(chunk, cols, F, X, jit, threads)
        fallback = ~ok | ~(residual <= tol.EQUILIBRIUM_RTOL)
        nit = np.where(ok, 1, 0).astype(np.int32)
        return self._finish_batch(P, F, X, Y, residual, nit, face.nonunique & ok,
                                  face.tied & ok, fallback, lp.solver_name)

    def _finish_batch(self, P, F, X, Y, residual, nit, nonunique, tie, fallback,
                      solver: str) -> CaseResults:
        """Messages and statuses of a batch; the ``fallback`` cases re-solved one at a time by
        :meth:`solve` (the whole one-case path, so that their answers are the one-at-a-time
        ones whatever the batch tried before)."""
        c = P.shape[1]
        form = self.form
        message = [st.message("optimal", objective_class=form.objective_class,
                              solver=solver)] * c
        for i in np.flatnonzero(nonunique):
            message[i] += st.message("nonunique_batch")
        codes = np.full(c, st.codes(["optimal"])[0], np.int8)
        rows = np.flatnonzero(fallback)
        self._one_at_a_time(P[:, rows], rows, F=F, X=X, Y=Y, residual=residual,
                            status=codes, nit=nit, message=message, nonunique=nonunique,
                            tie_break=tie)
        return CaseResults(forces=F, status=codes, residual=residual, nit=nit,
                           nonunique=nonunique, message=message,
                           method=f"batch_{solver}", variables=X, multipliers=Y,
                           tie_break=tie, fallback=int(fallback.sum()))

    def _one_at_a_time(self, P: np.ndarray, rows, *, F, X, Y, residual, status, nit, message,
                       nonunique, tie_break) -> None:
        """Re-solve the cases ``rows`` (their parameter vectors: the columns of ``P``) with
        :meth:`solve` and write its answers into the batch's arrays (in place): the reference
        path of the batch."""
        form = self.form
        for j, i in enumerate(rows):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", InvstatWarning)
                try:
                    res = self.solve(np.array(P[:, j], float))
                except InvstatError as exc:
                    F[i] = X[i] = Y[i] = np.nan
                    residual[i] = np.nan
                    nit[i] = 0
                    nonunique[i] = tie_break[i] = False
                    status[i] = st.codes([st.status_of_error(exc)])[0]
                    message[i] = st.error_message(exc)
                    continue
            F[i] = res.x
            residual[i] = res.residual
            status[i] = st.codes([res.status])[0]
            nit[i] = res.nit
            message[i] = res.message
            nonunique[i] = res.nonunique
            X[i] = res.decision_vector if res.variables else np.nan
            Y[i] = (form.stack_multipliers(res.multipliers) if res.multipliers else np.nan)
            tie_break[i] = res.tie_break is not None

    def _chunk_residuals(self, chunk: CaseChunk, cols, F, X, jit: bool,
                         threads: int) -> np.ndarray:
        """:meth:`~invstat.statics.Equilibrium.residual` of the cases ``cols`` of ``chunk``
        (the one residual expression, specialised to the chunk's varied entries and mapped)."""
        eq, form = self.eq, self.form
        reactions = form.reaction_index is not None

        def build():
            k = len(chunk.index)
            xs = ca.SX.sym("x", k + eq.n_muscles + (eq.n_reactions if reactions else 0))
            pos = {i: j for j, i in enumerate(chunk.index)}
            pe = ca.vertcat(*[xs[pos[i]] if i in pos else ca.SX(float(chunk.base[i]))
                              for i in range(chunk.base.size)])
            Fs = xs[k:k + eq.n_muscles]
            rs = xs[k + eq.n_muscles:] if reactions else None
            fn = eq.residual_function(reactions)
            out = fn(pe, Fs, rs) if reactions else fn(pe, Fs)
            return MappedFunction("invstat_residual", xs, [out], jit)

        key = ("lp_residual", chunk.index, np.asarray(chunk.base, float).tobytes(), jit)
        fn = self.memo(key, build)
        parts = [chunk.X[cols], F[cols]]
        if reactions:
            parts.append(X[cols][:, form.reaction_index])
        return fn(np.hstack(parts), threads)[0].ravel()

    def _residuals(self, P, F, X) -> np.ndarray:
        """Mapped :meth:`~invstat.statics.Equilibrium.residual` of many cases."""
        c = P.shape[1]
        if self.form.reaction_index is None:
            fn = self.eq.residual_function(False)
            args = [P, F.T]
        else:
            fn = self.eq.residual_function(True)
            args = [P, F.T, X[:, self.form.reaction_index].T]
        return np.asarray(fn.map(c)(*args) if c > 1 else fn(*[a[:, 0] for a in args]),
                          float).ravel()

    def _solve_compiled(self, chunk: CaseChunk, wrt: tuple[str, ...], jit: bool,
                        threads: int) -> CaseResults:
        """The dual Newton kernel for every case of ``chunk`` (the screen in the same call,
        flagged cases checked exactly), the reference path (:meth:`solve`) for the cases it
        does not certify."""
        assert self.dual_newton is not None
        form, c = self.form, chunk.n_cases
        kern = self.dual_newton.kernel(chunk.names, chunk.base, wrt, jit)
        res = kern(chunk.X, threads)
        suspect = np.flatnonzero(~(res["screen"] == 0.0))
        rejected = {}
        if suspect.size:
            found = checks.reject(self.eq, chunk.subset(suspect).P, np.ones(suspect.size, bool))
            rejected = {int(suspect[j]): v for j, v in found.items()}
        # (the kernel's outputs are this call's own arrays: filled in place, no copies)
        ok = res["certified"]
        ok[list(rejected)] = True  # no fallback: rejected below
        F = reported_forces(form, res["forces"])
        X = res["forces"]
        Y = res["multipliers"]
        residual = res["residual"]
        nit = np.full(c, self.dual_newton.steps, np.int32)
        codes = np.full(c, st.codes(["optimal"])[0], np.int8)
        message = [st.message("optimal", objective_class=form.objective_class,
                              solver="dual_newton")] * c
        nonunique = np.zeros(c, bool)
        tie = np.zeros(c, bool)
        J = res.get("jacobian")
        pending = np.zeros(c, bool) if wrt else None
        fallback = np.flatnonzero(~ok)
        if fallback.size:
            self._one_at_a_time(chunk.subset(fallback).P, fallback, F=F, X=X, Y=Y,
                                residual=residual, status=codes, nit=nit, message=message,
                                nonunique=nonunique, tie_break=tie)
            if J is not None and pending is not None:
                J[fallback] = np.nan
                pending[fallback] = True  # the reference derivatives of these solutions decide
        out = CaseResults(forces=F, status=codes, residual=residual, nit=nit,
                          nonunique=nonunique, message=message,
                          method="jit_dual_newton" if kern.jit else "dual_newton",
                          variables=X, multipliers=Y, tie_break=tie, jacobian=J,
                          jacobian_pending=pending, fallback=int(fallback.size))
        out.reject(rejected)
        return out
