"""The Ipopt backend: any smooth objective, through ``casadi.nlpsol``.

Rows of nonnegative blocks that are a single variable with coefficient +-1 become variable
bounds; the rest are ``g`` rows. A second-order cone ``|v| <= t`` is imposed smoothly as
``t >= 0, t^2 - |v|^2 >= 0``. The solver object is built once per formulation and reused (warm
start from the previous solution when asked). Ipopt's multipliers (``lam_g``, ``lam_x``, with
``grad f + J_g^T lam_g + lam_x = 0``) are mapped back to every block in invstat's convention
(``grad f = sum_b J_b^T y_b``).
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from invstat import status as st
from invstat.problem.backends.base import Backend, Solution, ordered_blocks

__all__ = ["IPOPT_OPTIONS", "IPOPT_WARM_START", "IpoptBackend", "IpoptProblem",
           "nlp_constraint_rows"]

#: Ipopt options used by invstat.
IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                 "ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-10,
                 "ipopt.max_iter": 500, "ipopt.bound_relax_factor": 0.0,
                 "ipopt.honor_original_bounds": "yes"}

#: Ipopt options of the warm-started solver of :meth:`IpoptProblem.solve_many` (on top of
#: :data:`IPOPT_OPTIONS`): cases of a sweep are neighbours, so a small initial barrier.
IPOPT_WARM_START = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                    "ipopt.warm_start_bound_push": 1e-8,
                    "ipopt.warm_start_mult_bound_push": 1e-8,
                    "ipopt.warm_start_slack_bound_push": 1e-8}


def nlp_constraint_rows(blocks) -> tuple[list, list[float], list[float]]:
    """Constraint blocks as NLP rows ``lbg <= g <= ubg``: ``(g, lbg, ubg)``.

    A second-order cone ``t >= |v|`` becomes ``t >= 0, t^2 - |v|^2 >= 0`` (smooth, for Ipopt);
    zero rows get ``0 <= g <= 0`` and nonnegative rows ``0 <= g``.
    """
    g: list = []
    lbg: list[float] = []
    ubg: list[float] = []
    for block in blocks:
        if block.kind == "soc":
            t, v = block.expr[0], block.expr[1:]
            g += [t, t ** 2 - ca.sumsqr(v)]
            lbg += [0.0, 0.0]
            ubg += [math.inf, math.inf]
            continue
        for i in range(int(block.expr.numel())):
            g.append(block.expr[i])
            lbg.append(0.0)
            ubg.append(0.0 if block.kind == "zero" else math.inf)
    return g, lbg, ubg


class IpoptBackend(Backend):
    name = "ipopt"
    capabilities = frozenset({"linear", "quadratic", "smooth", "zero", "nonneg", "soc"})

    def compile(self, form, **options) -> IpoptProblem:
        self.check(form)
        return IpoptProblem(form, **options)


class IpoptProblem:
    """A formulation compiled for Ipopt (one ``nlpsol`` reused for every ``p``).

    Attributes
    ----------
    form : Formulation
    nlp : casadi.Function
        The ``nlpsol`` object (inputs x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0).
    g : SX
        The constraint rows given to Ipopt; :attr:`lbg`, :attr:`ubg` their bounds.
    """

    solver_name = "ipopt"

    def __init__(self, form, **options):
        self.form = form
        x, p = form.x, form.p
        nx = form.nx
        lb = [ca.SX(-math.inf)] * nx
        ub = [ca.SX(math.inf)] * nx
        g: list = []
        lbg: list[float] = []
        ubg: list[float] = []
        # where each block row went: ("g", i) | ("bound", j, coef, c(p)) | ("soc", i_t, i_q)
        self._where: list[list[tuple]] = [[] for _ in form.blocks]
        position = {id(b): i for i, b in enumerate(form.blocks)}
        zero_x = ca.SX.zeros(nx)
        bound_exprs: list = []
        for b in ordered_blocks(form):  # the row order of invstat 0.1
            rows = self._where[position[id(b)]]
            if b.kind == "soc":
                gi, lo, hi = nlp_constraint_rows([b])
                rows.append(("soc", len(g), len(g) + 1))
                g += gi
                lbg += lo
                ubg += hi
                continue
            J = ca.jacobian(b.expr, x)
            for i in range(int(b.expr.numel())):
                row = J[i, :]
                if b.kind == "nonneg" and row.nnz() == 1 and row.is_constant():
                    j = int(row.sparsity().get_col()[0])
                    coef = float(ca.DM(row)[0, j])
                    if abs(coef) == 1.0:
                        # +-x_j + c(p) >= 0
                        c = ca.substitute(b.expr[i], x, zero_x)
                        if coef > 0:
                            lb[j] = ca.fmax(lb[j], -c)
                        else:
                            ub[j] = ca.fmin(ub[j], c)
                        rows.append(("bound", j, coef, len(bound_exprs)))
                        bound_exprs.append(c)
                        continue
                rows.append(("g", len(g)))
                g.append(b.expr[i])
                lbg.append(0.0)
                ubg.append(0.0 if b.kind == "zero" else math.inf)
        self.g = ca.vertcat(*g) if g else ca.SX(0, 1)
        self.lbg = np.array(lbg, float)
        self.ubg = np.array(ubg, float)
        self._bounds = ca.Function("bounds", [p], [ca.vertcat(*lb), ca.vertcat(*ub),
                                                   ca.vertcat(*bound_exprs) if bound_exprs
                                                   else ca.SX(0, 1)])
        self._x0 = ca.Function("x0", [p], [form.x0])
        opts = {**IPOPT_OPTIONS, **options}
        self.nlp = ca.nlpsol(f"invstat_{form.criterion}", "ipopt",
                             {"x": x, "p": p, "f": form.objective, "g": self.g}, opts)
        lam_g = ca.SX.sym("lam_g", self.g.numel())
        lam_x = ca.SX.sym("lam_x", nx)
        grad = ca.gradient(form.objective, x) + ca.jtimes(self.g, x, lam_g, True) + lam_x
        self._kkt = ca.Function("kkt", [x, p, lam_g, lam_x],
                                [grad, ca.gradient(form.objective, x), self.g])
        self._last: dict | None = None
        self._bound_groups: dict[tuple[int, float], list[tuple[int, int, int]]] = {}
        self._soc_value: dict[int, ca.Function] = {}
        for bi, (b, rows) in enumerate(zip(form.blocks, self._where, strict=True)):
            if b.kind == "soc":
                self._soc_value[bi] = ca.Function("cone", [x, p], [b.expr])
            for k, r in enumerate(rows):
                if r[0] == "bound":
                    self._bound_groups.setdefault((r[1], r[2]), []).append((bi, k, r[3]))

    def bounds(self, p):
        """``(lbx, ubx)`` at ``p``."""
        lo, hi, _ = self._bounds(np.asarray(p, float))
        return np.asarray(lo, float).ravel(), np.asarray(hi, float).ravel()

    def _multipliers(self, x, p, lam_g, lam_x, consts) -> np.ndarray:
        """The stacked block multipliers (invstat's convention) from Ipopt's."""
        out = [np.zeros(int(b.expr.numel())) for b in self.form.blocks]
        for bi, rows in enumerate(self._where):
            for k, r in enumerate(rows):
                if r[0] == "g":
                    out[bi][k] = -lam_g[r[1]]
                elif r[0] == "soc":
                    # d/de of m1 t + m2 (t^2 - |v|^2), e = [t; v]
                    m1, m2 = -lam_g[r[1]], -lam_g[r[2]]
                    e = np.asarray(self._soc_value[bi](x, p), float).ravel()
                    out[bi] = np.concatenate([[m1 + 2.0 * m2 * e[0]], -2.0 * m2 * e[1:]])
        # a bound row coef * x_j + c >= 0 (coef +-1): lam_x[j] < 0 at a lower bound, > 0 at an
        # upper one; where several rows bound x_j on one side, the binding one carries it
        for (j, coef), members in self._bound_groups.items():
            lam = -float(lam_x[j]) * coef
            if lam <= 0.0:
                continue
            bi, k, _ = min(members, key=lambda m: coef * x[j] + consts[m[2]])
            out[bi][k] = lam
        return np.concatenate(out) if out else np.zeros(0)

    def solve(self, p, *, warm_start: bool = False) -> Solution:
        """Solve at ``p``; ``warm_start`` starts from the previous solution and multipliers."""
        p = np.asarray(p, float)
        lo, hi, consts = self._bounds(p)
        lbx, ubx = np.asarray(lo, float).ravel(), np.asarray(hi, float).ravel()
        consts = np.asarray(consts, float).ravel()
        args = {"p": p, "lbx": lbx, "ubx": ubx, "lbg": self.lbg, "ubg": self.ubg}
        if warm_start and self._last is not None:
            args.update(self._last)
        else:
            x0 = np.asarray(self._x0(p), float).ravel()
            args["x0"] = np.clip(x0, lbx, ubx)
        t0 = time.perf_counter()
        sol = self.nlp(**args)
        elapsed = time.perf_counter() - t0
        stats = self.nlp.stats()
        native = str(stats.get("return_status", "unknown"))
        status = st.from_native("ipopt", native)
        x = np.asarray(sol["x"], float).ravel()
        lam_g = np.asarray(sol["lam_g"], float).ravel()
        lam_x = np.asarray(sol["lam_x"], float).ravel()
        kkt = math.nan
        if st.has_solution(status):
            self._last = {"x0": x, "lam_x0": lam_x, "lam_g0": lam_g}
            stat, grad, gv = (np.asarray(v, float).ravel()
                              for v in self._kkt(x, p, lam_g, lam_x))
            gv = gv if gv.size else np.zeros(0)
            viol = np.concatenate([np.maximum(self.lbg - gv, 0), np.maximum(gv - self.ubg, 0),
                                   np.maximum(lbx - x, 0), np.maximum(x - ubx, 0)])
            kkt = max(float(np.linalg.norm(stat, np.inf))
                      / (1.0 + float(np.linalg.norm(grad, np.inf))),
                      float(np.max(viol, initial=0.0)))
            y = self._multipliers(x, p, lam_g, lam_x, consts)
        else:
            x = np.full(self.form.nx, np.nan)
            y = np.full(self.form.n_multipliers, np.nan)
        return Solution(x=x, status=status, native_status=native, fun=float(sol["f"]),
                        nit=int(stats.get("iter_count", 0)), solve_time=elapsed,
                        kkt_residual=kkt, solver="ipopt", multipliers=y,
                        duals={"lam_g": lam_g, "lam_x": lam_x})

    def solve_many(self, P: np.ndarray, *, warm_start: bool = True) -> list[Solution]:
        """Solve at every column of ``P`` ((n_p, c) float), each case warm-started from the
        previous one's solution (``warm_start``); the first case starts cold, so the answers
        do not depend on how a batch is cut into calls."""
        self._last = None
        return [self.solve(P[:, i], warm_start=warm_start) for i in range(P.shape[1])]

