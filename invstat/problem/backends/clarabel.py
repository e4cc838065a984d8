"""The Clarabel backend: linear and quadratic objectives with zero, nonnegative and
second-order-cone constraints (LP, QP, SOCP), through Clarabel's own Python API (the casadi
wheel has no Clarabel plugin).

``P, q, A, b`` of Clarabel's standard form::

    minimise 1/2 x^T P x + q^T x + c   subject to   A x + s = b,  s in K

are read off the CasADi expressions with Hessians and Jacobians compiled once into one
``casadi.Function`` of ``p`` (fixed sparsity), so a new parameter vector costs one function
evaluation and one solve. Every block ``e(x, p)`` (affine in x) becomes the rows ``A = -de/dx``,
``b = e(0, p)``, i.e. ``s = e``; Clarabel's dual ``z`` then satisfies ``grad f = J^T z`` with
``J = de/dx``: it is the block's multiplier in invstat's convention as it is. Clarabel itself
is imported lazily.

One Clarabel solver is kept per compiled problem and given each parameter vector's data
(``solver.update``: the sparsity is fixed, so Clarabel keeps its structure). Its answer is a
function of the data alone (bitwise the same whatever the solver solved before; it differs
from a newly built solver's by rounding, ~1e-13 relative), so :meth:`ClarabelProblem.solve` and
:meth:`ClarabelProblem.solve_many` give the same answer for a case by construction, wherever it
falls in a batch.
"""

from __future__ import annotations

import math
import types

import casadi as ca
import numpy as np

from invstat import status as st
from invstat.errors import OptionError
from invstat.problem.backends.base import Backend, Solution, ordered_blocks

__all__ = ["CLARABEL_SETTINGS", "ClarabelBackend", "ClarabelProblem"]

#: Clarabel settings used by invstat (tight: residuals must reach tolerances.EQUILIBRIUM_RTOL).
CLARABEL_SETTINGS = {"verbose": False, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10,
                     "tol_feas": 1e-10, "tol_ktratio": 1e-8, "max_iter": 200,
                     "presolve_enable": False}

#: Messages of native statuses that need one.
_NATIVE_MESSAGES = {"DualInfeasible": "the objective is unbounded below on the feasible set",
                    "AlmostDualInfeasible": "the objective is (almost) unbounded below"}


class ClarabelBackend(Backend):
    name = "clarabel"
    capabilities = frozenset({"linear", "quadratic", "zero", "nonneg", "soc"})

    def compile(self, form, **options) -> ClarabelProblem:
        self.check(form)
        return ClarabelProblem(form)


def _native(sol) -> str:
    return str(sol.status).split(".")[-1]


class ClarabelProblem:
    """A formulation compiled for Clarabel: ``data(p)``, ``solve(p)``, ``solve_many(P)``.

    Attributes
    ----------
    form : Formulation
    cone_dims : list of (kind, dim)
        The cones in row order of ``A`` and ``b``.
    rows : list of (Block, first row)
        Where each block's rows are.
    """

    solver_name = "clarabel"

    def __init__(self, form):
        self.form = form
        x, p = form.x, form.p
        blocks = ordered_blocks(form)
        self.rows = []
        r0 = 0
        for b in blocks:
            self.rows.append((b, r0))
            r0 += int(b.expr.numel())
        # Clarabel row order -> the formulation's block order (for the multipliers)
        start = {id(b): r for b, r in self.rows}
        self._to_blocks = np.concatenate(
            [np.arange(start[id(b)], start[id(b)] + int(b.expr.numel())) for b in form.blocks]
        ).astype(np.intp) if form.blocks else np.zeros(0, np.intp)
        e = ca.vertcat(*[b.expr for b in blocks]) if blocks else ca.SX(0, 1)
        J = ca.jacobian(e, x)
        if ca.depends_on(J, x):
            bad = [b.group for b in blocks if ca.depends_on(ca.jacobian(b.expr, x), x)]
            raise OptionError(f"criterion {form.criterion!r}: constraint block(s) "
                              f"{', '.join(bad)} are not affine in the decision variables; "
                              "the clarabel backend needs affine constraints")
        zero = ca.SX.zeros(x.numel())
        H = ca.hessian(form.objective, x)[0]
        g = ca.gradient(form.objective, x)
        # one function for all the data (nonzeros in the fixed patterns): one call per p
        Pe = ca.triu(ca.substitute(H, x, zero))
        Ae = -ca.substitute(J, x, zero)
        self.data_function = ca.Function("clarabel_data", [p], [
            ca.veccat(*Pe.nonzeros()) if Pe.nnz() else ca.SX(0, 1),  # type: ignore[call-overload]
            ca.substitute(g, x, zero), ca.substitute(form.objective, x, zero),
            ca.veccat(*Ae.nonzeros()) if Ae.nnz() else ca.SX(0, 1),  # type: ignore[call-overload]
            ca.substitute(e, x, zero)])
        self._pattern = {k: (np.asarray(sp.row(), np.int64), np.asarray(sp.colind(), np.int64),
                             (sp.size1(), sp.size2()))
                         for k, sp in (("P", Pe.sparsity()), ("A", Ae.sparsity()))}
        row, colind, _ = self._pattern["P"]
        cols = np.repeat(np.arange(colind.size - 1), np.diff(colind)).astype(np.intp)
        self._P_ij = (np.asarray(row, np.intp), cols)
        self.cone_dims = []
        nz = sum(int(b.expr.numel()) for b in blocks if b.kind == "zero")
        nn = sum(int(b.expr.numel()) for b in blocks if b.kind == "nonneg")
        if nz:
            self.cone_dims.append(("zero", nz))
        if nn:
            self.cone_dims.append(("nonneg", nn))
        self.cone_dims += [("soc", int(b.expr.numel())) for b in blocks if b.kind == "soc"]
        self._solver = None
        self._solver_settings: dict | None = None

    # -- data ------------------------------------------------------------------------------
    def _matrices(self, Pv, Av):
        import scipy.sparse

        out = []
        for key, v in (("P", Pv), ("A", Av)):
            row, col, shape = self._pattern[key]
            out.append(scipy.sparse.csc_matrix((np.asarray(v, float).ravel(), row, col),
                                               shape=shape))
        return out

    def data(self, p):
        """``P`` (upper triangle, CSC), ``q``, ``A`` (CSC), ``b``, constant ``c`` at ``p``."""
        Pv, q, c, Av, b = self.data_function(np.asarray(p, float))
        P, A = self._matrices(Pv, Av)
        return (P, np.asarray(q, float).ravel(), A, np.asarray(b, float).ravel(), float(c))

    def cones(self):
        """Clarabel cone objects in row order."""
        import clarabel

        make = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT,
                "soc": clarabel.SecondOrderConeT}
        return [make[k](d) for k, d in self.cone_dims]

    @staticmethod
    def settings(**overrides):
        import clarabel

        s = clarabel.DefaultSettings()
        for k, v in {**CLARABEL_SETTINGS, **overrides}.items():
            setattr(s, k, v)
        return s

    def _updated(self, Pv, q, Av, b):
        """The kept solver, given this data (built on first use, or when the settings of
        :data:`CLARABEL_SETTINGS` changed)."""
        import clarabel

        if self._solver is None or self._solver_settings != CLARABEL_SETTINGS:
            P, A = self._matrices(Pv, Av)
            self._solver = clarabel.DefaultSolver(P, q.copy(), A, b.copy(), self.cones(),
                                                  self.settings())
            self._solver_settings = dict(CLARABEL_SETTINGS)
        self._solver.update(P=np.ascontiguousarray(Pv, float), q=np.ascontiguousarray(q, float),
                            A=np.ascontiguousarray(Av, float), b=np.ascontiguousarray(b, float))
        return self._solver

    # -- one parameter vector -------------------------------------------------------------
    def solve(self, p, **settings) -> Solution:
        """Solve at ``p`` (the kept solver given the new data; ~0.1 ms for the bundled
        models; ``settings`` overrides: a new solver)."""
        import clarabel

        P, q, A, b, c = self.data(p)
        if settings:
            solver = clarabel.DefaultSolver(P, q, A, b, self.cones(), self.settings(**settings))
        else:
            solver = self._updated(P.data, q, A.data, b)
        sol = solver.solve()
        sigma = max(1.0, float(np.max(np.abs(b), initial=0.0)))
        if _native(sol) in ("MaxIterations", "InsufficientProgress",
                            "NumericalError") and sigma > 1.0:
            # Clarabel 0.11 can stall (MaxIterations) on simple QPs whose solution is
            # O(100-1000) N, e.g. min_energy on a three-muscle hinge under 400 N. Retry for
            # y = x / sigma: objective / sigma and A y + s / sigma = b / sigma are an exact
            # reformulation; x and s are mapped back.
            again = clarabel.DefaultSolver(P * sigma, q, A, b / sigma, self.cones(),
                                           self.settings(**settings)).solve()
            if _native(again) == "Solved":
                sol = types.SimpleNamespace(
                    status=again.status, x=sigma * np.asarray(again.x, float),
                    z=np.asarray(again.z, float), s=sigma * np.asarray(again.s, float),
                    iterations=sol.iterations + again.iterations,
                    solve_time=sol.solve_time + again.solve_time)
        return self.solution(sol, P, q, A, b, c)

    def solver(self, p, **settings):
        """A native Clarabel solver set up at ``p`` and its data ``(P, q, A, b, c)``, for
        repeated solves with :meth:`resolve` (Clarabel's data update, no new factorisation
        structure)."""
        import clarabel

        data = self.data(p)
        P, q, A, b, _ = data
        return clarabel.DefaultSolver(P, q, A, b, self.cones(), self.settings(**settings)), data

    def resolve(self, solver, data, *, p=None, q=None, b=None) -> Solution:
        """Solve again with new data in the same structure.

        Parameters
        ----------
        solver, data
            From :meth:`solver`.
        p : (n_p,) float, optional
            A new parameter vector: every datum (``P, q, A, b``) is re-evaluated and updated
            in place (the sparsity patterns are fixed, so Clarabel keeps its structure).
        q, b : (nx,), (rows,) float, optional
            Replace only these (after ``p``, if both are given).
        """
        P, q0, A, b0, c = self.data(p) if p is not None else data
        upd = {}
        if p is not None:
            upd = {"P": P.data, "A": A.data, "q": q0, "b": b0}
        if q is not None:
            upd["q"] = np.asarray(q, float)
        if b is not None:
            upd["b"] = np.asarray(b, float)
        if upd:
            solver.update(**upd)
        sol = solver.solve()
        return self.solution(sol, P, upd.get("q", q0), A, upd.get("b", b0), c)

    def solution(self, sol, P, q, A, b, c) -> Solution:
        """Map a Clarabel solution to :class:`Solution` (status, KKT residual, multipliers)."""
        native = _native(sol)
        status = st.from_native("clarabel", native)
        x = np.asarray(sol.x, float)
        z = np.asarray(sol.z, float)
        s = np.asarray(sol.s, float)
        kkt = math.nan
        fun = math.nan
        if st.has_solution(status) and x.size:
            Px = P @ x + P.T @ x - P.diagonal() * x  # P holds the upper triangle
            stat = Px + q + A.T @ z
            prim = A @ x + s - b
            comp = abs(float(s @ z))
            fun = float(0.5 * x @ Px + q @ x + c)
            inf = np.inf
            kkt = max(float(np.linalg.norm(stat, inf)) / (1.0 + float(np.linalg.norm(q, inf))),
                      float(np.linalg.norm(prim, inf)) / (1.0 + float(np.linalg.norm(b, inf))),
                      comp / (1.0 + abs(fun)))
            y = z[self._to_blocks] if z.size else np.zeros(self.form.n_multipliers)
        else:
            x = np.full(self.form.nx, np.nan)
            y = np.full(self.form.n_multipliers, np.nan)
        return Solution(x=x, status=status, native_status=native, fun=fun,
                        nit=int(sol.iterations), solve_time=float(sol.solve_time),
                        kkt_residual=kkt, solver="clarabel",
                        message=_NATIVE_MESSAGES.get(native, ""), multipliers=y,
                        duals={"z": z, "s": s})

    # -- many parameter vectors -----------------------------------------------------------
    def solve_many(self, P: np.ndarray) -> list[Solution]:
        """Solve at every column of ``P`` ((n_p, c) float): the same answers as :meth:`solve`
        (without its rescaled retry of a stalled case, whose status is then not optimal).

        The data of all cases come from one mapped call of :attr:`data_function` (fixed
        sparsity) and go to the kept solver (``solver.update``). The KKT residual is not
        computed here (NaN).
        """
        c = P.shape[1]
        nx = self.form.nx
        outs = self.data_function.map(c)(P) if c > 1 else self.data_function(P[:, 0])
        # one row per case, contiguous: handed to the solver without copies
        Pnz, q, cc, Anz, b = (np.ascontiguousarray(np.asarray(v, float).reshape(-1, c).T)
                              for v in outs)
        rows, cols = self._P_ij
        out = []
        for i in range(c):
            sol = self._updated(Pnz[i], q[i], Anz[i], b[i]).solve()
            native = _native(sol)
            status = st.from_native("clarabel", native)
            fun = math.nan
            if st.has_solution(status):
                x = np.asarray(sol.x, float)
                z = np.asarray(sol.z, float)
                Pf = np.zeros((nx, nx))
                Pf[rows, cols] = Pnz[i]  # the upper triangle, mirrored
                Pf[cols, rows] = Pnz[i]
                fun = float(0.5 * x @ (Pf @ x) + q[i] @ x + cc[i, 0])
                y = z[self._to_blocks] if z.size else np.zeros(self.form.n_multipliers)
            else:
                x = np.full(nx, np.nan)
                y = np.full(self.form.n_multipliers, np.nan)
            out.append(Solution(x=x, status=status, native_status=native, fun=fun,
                                nit=int(sol.iterations), solve_time=float(sol.solve_time),
                                kkt_residual=math.nan, solver="clarabel",
                                message=_NATIVE_MESSAGES.get(native, ""), multipliers=y))
        return out
