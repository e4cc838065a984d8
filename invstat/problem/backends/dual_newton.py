"""The compiled, certified solver of separable smooth criteria: dual Newton, unrolled.

For a criterion with separable muscle costs (:class:`~invstat.problem.separable.SeparableCost`)
and the reactions eliminated (``G F = h``, ``k <= 6`` rows), the problem

    minimise  sum_i phi_i(F_i)   subject to   G F = h,  0 <= F (<= Fmax)

has the concave dual ``q(lam) = min_{0 <= F <= Fmax} sum_i [phi_i(F_i) - s_i F_i] + lam . h``
with ``s = G^T lam``, and the minimiser is explicit in the multipliers: ``F_i(s_i)`` solves
``phi_i'(F_i) = s_i`` on the box (a power, a square root, a division; several power terms: a
fixed number of monotone Newton steps), clipped to the bounds. The dual gradient is
``h - G F(lam)``, its Hessian ``-G diag(dF/ds) G^T`` (``k x k``). :class:`DualNewton` writes a
fixed number of Newton steps on ``q`` (option ``newton_steps``, the first two
(:data:`LINE_SEARCH_STEPS`) with a backtracking Armijo line search over ``1, 1/2, 1/4,
1/8``) from the minimum-energy start, as one CasADi SX expression of the parameter
vector, so :class:`~invstat.problem.jit.MappedFunction` JIT-compiles it and maps it over the
cases exactly as the spring closed form.

**Certificate** (per case, in the same function): the forces are in their bounds and meet
stationarity and complementarity by construction; the case is certified when in addition

* the equilibrium rows hold to ``tolerances.KKT_RTOL`` of their scale and the one residual rule
  (:meth:`~invstat.statics.Equilibrium.residual_expression`) to ``tolerances.EQUILIBRIUM_RTOL``;
* the stationarity of the inner solve (several power terms) holds to ``tolerances.KKT_RTOL``;
* the active set is clear, as :func:`invstat.problem.kkt.identify` reads it: no free force
  within ``tolerances.NEAR_ACTIVE_RTOL`` of a bound, no bound multiplier below
  ``tolerances.DEGENERATE_RTOL`` of the multiplier scale (a degenerate bound: the derivative is
  one-sided there);
* every cost is strictly convex at the case (its power coefficients are positive) and every
  number is finite.

An uncertified case (not converged within the steps, infeasible, degenerate or near a bound
change) is re-solved by the reference backend (:class:`~invstat.problem.
CompiledOptimisation`); a certified one is the exact optimum (unique: the costs are strictly
convex).

**Jacobians** come from the same function: at the final multipliers ``lam*`` the Newton map's
derivative with respect to the parameters, ``lam`` held fixed, is the implicit derivative on the
active set, ``dlam/dp = (G D G^T)^-1 d(h - G F(lam, p))/dp``, and ``dF/dp = dF/dlam dlam/dp +
dF/dp|_lam``.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from typing import Any

import casadi as ca
import numpy as np

import invstat.statics.checks as checks
from invstat import tolerances as tol
from invstat.problem.jit import MappedFunction, case_inputs, fold_unvaried

__all__ = ["JIT_MIN_CASES", "LINE_SEARCH_STEPS", "QUADRATIC_STEPS", "STEPS", "DualNewton",
           "DualNewtonKernel", "auto_steps", "not_applicable"]

#: Newton steps with the backtracking line search (the rest take full steps). From the
#: minimum-energy start two damped steps suffice wherever the fixed count converges at all
#: (the same certified cases as five on random plans of the bundled models); each damped step
#: costs four evaluations of the forces, most of the kernel's instructions.
LINE_SEARCH_STEPS = 2
#: Step lengths tried by the line search, longest first (the last is taken if none passes).
LINE_SEARCH_LENGTHS = (1.0, 0.5, 0.25, 0.125)
#: Armijo's sufficient-increase fraction.
ARMIJO = 1e-4
#: Newton steps of ``newton_steps = "auto"``: every cost quadratic (exponents 1 and 2), other.
#: For quadratic costs the dual is piecewise quadratic and the steps end at the optimum once
#: the active set is right: on 160,000 random plans of the bundled hinge and 24-muscle models
#: (with and without upper bounds) 4 steps certified exactly the cases 12 steps certify.
QUADRATIC_STEPS = 6
STEPS = 12
#: Newton steps of the inner solve ``phi'(F) = s`` of a cost with several power terms.
INNER_STEPS = 8
#: Relative regularisation of the dual Hessian (the minimum-energy metric) in the steps.
HESSIAN_REGULARISATION = 1e-10
#: A batch with ``jit=None`` JIT-compiles the kernel from this many cases (compiling takes
#: 1-4 s; CasADi's virtual machine runs the kernel at ~10 us per case, JIT at 2-7 us).
JIT_MIN_CASES = 200_000
#: Kernels kept per solver.
KERNEL_CACHE_SIZE = 32

#: The groups of constraint blocks the solver takes.
_GROUPS = {("zero", "equilibrium"), ("nonneg", "tension"), ("nonneg", "upper_bounds")}


def not_applicable(form) -> str | None:
    """Why the dual Newton solver cannot take ``form`` (a sentence), or None if it can."""
    if form.separable is None:
        return "the objective is not declared separable (Criterion.separable)"
    if not form.eliminated:
        return ("the reactions are decision variables (unilateral supports, friction or a "
                "reaction objective)")
    if form.nx != len(form.force_index):
        return "the formulation has variables besides the muscle forces"
    other = sorted({f"{b.kind}:{b.group}" for b in form.blocks} - {f"{k}:{g}" for k, g in
                                                                   _GROUPS})
    if other:
        return f"the formulation has constraints it does not take ({', '.join(other)})"
    if "tension" not in form.groups:
        return "the forces are not tension-only"
    return None


def auto_steps(cost) -> int:
    """The Newton steps of ``newton_steps = "auto"`` for a separable cost
    (:class:`~invstat.problem.separable.SeparableCost`): :data:`QUADRATIC_STEPS` where every
    exponent is 1 or 2, else :data:`STEPS`."""
    return QUADRATIC_STEPS if all(e in (1.0, 2.0) for e in cost.exponents) else STEPS


class _Costs:
    """The per-muscle cost pieces: linear coefficient, power terms, phi, phi', phi''."""

    def __init__(self, cost, n: int):
        coefs = cost.coefficients(n)
        self.linear = ca.SX.zeros(n)
        self.terms: list[tuple[Any, float]] = []
        for c, e in zip(coefs, cost.exponents, strict=True):
            if e == 1.0:
                self.linear = self.linear + c
            else:
                self.terms.append((c, e))

    def phi(self, F):
        out = self.linear * F
        for c, e in self.terms:
            out = out + c * _pow(F, e)
        return out

    def dphi(self, F):
        out = self.linear
        for c, e in self.terms:
            out = out + c * e * _pow(F, e - 1.0)
        return out

    def d2phi(self, F):
        out = ca.SX.zeros(F.numel())
        for c, e in self.terms:
            out = out + c * e * (e - 1.0) * _pow(F, e - 2.0)
        return out

    def convex(self):
        """(n,) SX: 1 where every power coefficient is >= 0 and their sum > 0."""
        total = ca.SX.zeros(self.linear.numel())
        ok = ca.SX.ones(self.linear.numel())
        for c, _ in self.terms:
            total = total + c
            ok = ok * (c >= 0)
        return ok * (total > 0)

    def evaluate(self, t, U):
        """``(F, phi(F), D)`` at ``t = s - linear`` ((n,) SX each): the Lagrangian's minimiser
        over the box, its cost and ``dF/ds`` (zero at a bound). One power term: one root per
        muscle (``c F^e = F t / e`` and ``phi'' = (e - 1) t / F`` where free)."""
        if len(self.terms) != 1:
            F = self.minimiser(t)
            if U is not None:
                F = ca.fmin(F, U)
            free = (t > 0) * ((F < U) if U is not None else 1)
            D = ca.if_else(free, 1.0 / ca.fmax(self.d2phi(F), 1e-300), 0.0)
            return F, self.phi(F), D
        (c, e), = self.terms
        pos = t > 0
        tp = ca.fmax(t, 0.0)
        F = ca.if_else(pos, _root(tp / (c * e), 1.0 / (e - 1.0)), 0.0)
        phi = self.linear * F + F * tp / e
        D = ca.if_else(pos, F / ((e - 1.0) * ca.fmax(tp, 1e-300)), 0.0)
        if U is not None:
            up = F >= U
            F = ca.if_else(up, U, F)
            phi = ca.if_else(up, self.linear * U + c * _pow(U, e), phi)
            D = ca.if_else(up, 0.0, D)
        return F, phi, D

    def minimiser(self, t):
        """(n,) SX: the ``F >= 0`` with ``phi'(F) - linear = t`` (0 where ``t <= 0``)."""
        pos = t > 0
        tp = ca.fmax(t, 0.0)
        single = [ca.if_else(pos, _root(tp / (c * e), 1.0 / (e - 1.0)), 0.0)
                  for c, e in self.terms]
        F = single[0]
        for s in single[1:]:
            F = ca.fmin(F, s)  # each term alone needs at least the force of the whole sum
        if len(self.terms) > 1:
            for _ in range(INNER_STEPS):
                g = self.dphi(F) - self.linear - tp
                d2 = self.d2phi(F)
                step = ca.if_else(d2 > 0, g / d2, 0.0)
                F = ca.if_else(pos, ca.fmin(ca.fmax(F - step, 0.25 * F), F + ca.fabs(step)),
                               0.0)
        return F


def _pow(x, e: float):
    if e == 0.0:
        return ca.SX.ones(x.numel())
    if e == 1.0:
        return x
    if e == 2.0:
        return x * x
    if float(e).is_integer() and e > 0:
        return x ** int(e)
    return ca.fabs(x) ** e


def _root(x, r: float):
    """``x ** r`` for ``x >= 0``: exact forms for r = 1, 1/2, 2."""
    if r == 1.0:
        return x
    if r == 0.5:
        return ca.sqrt(x)
    if r == 2.0:
        return x * x
    return x ** r


class DualNewton:
    """The dual Newton solver of one formulation on one model (see the module docstring).

    Parameters
    ----------
    form : Formulation
        Separable, reactions eliminated (:func:`not_applicable` is None).
    eq : invstat.statics.Equilibrium
    steps : int
        Newton steps.

    Attributes
    ----------
    n, k : int
        Muscles and equilibrium rows.
    upper : bool
        The upper bounds ``F <= Fmax`` are in the problem.
    """

    def __init__(self, form, eq, steps: int):
        reason = not_applicable(form)
        if reason is not None:
            raise ValueError(f"dual Newton cannot take this problem: {reason}")
        self.form, self.eq, self.steps = form, eq, int(steps)
        self.n, self.k = eq.n_muscles, eq.k
        self.upper = "upper_bounds" in form.groups
        self.costs = _Costs(form.separable, self.n)
        self._kernels: OrderedDict[tuple, DualNewtonKernel] = OrderedDict()
        self._lock = threading.Lock()
        self._symbolic: dict | None = None

    # -- the algorithm, symbolic in eq.p -----------------------------------------------------
    def forces_of(self, lam, G, U):
        """(n,) SX: the minimiser ``F(lam)`` of the Lagrangian over the box."""
        return self.costs.evaluate(G.T @ lam - self.costs.linear, U)[0]

    def at(self, lam, G, h, U):
        """``(F, D, q)`` at the multipliers ``lam``: forces, ``dF/ds``, the dual value."""
        s = G.T @ lam
        F, phi, D = self.costs.evaluate(s - self.costs.linear, U)
        return F, D, ca.sum1(phi) - ca.dot(s, F) + ca.dot(lam, h)

    def symbolic(self) -> dict:
        """The unrolled solve as SX expressions of ``eq.p`` (built once): ``F``, ``lam``,
        ``fun``, ``kkt`` (residual), ``certified`` (0/1) and the pieces of the Jacobian."""
        if self._symbolic is not None:
            return self._symbolic
        eq, n = self.eq, self.n
        G, h = eq.G, eq.h
        U = eq.fmax if self.upper else None
        costs = self.costs
        # the minimum-energy start: the forces of the quadratic model with the curvature
        # of every cost at the force scale of the least-squares forces
        F_ls = G.T @ ca.solve(G @ G.T, h)
        fbar = ca.fmax(ca.mmax(ca.fabs(F_ls)), 1e-300)
        W = 1.0 / ca.fmax(costs.d2phi(ca.repmat(fbar, n, 1)), 1e-300)
        M0 = G @ ca.diag(W) @ G.T
        F_sur = W * (G.T @ ca.solve(M0, h))
        lam = ca.solve(M0, G @ (W * (costs.dphi(ca.fmax(F_sur, 0.0)))))
        reg = HESSIAN_REGULARISATION * M0
        F, D, q = self.at(lam, G, h, U)
        for it in range(self.steps):
            g = h - G @ F
            H = G @ ca.diag(D) @ G.T + reg
            d = ca.solve(H, g)
            if it < LINE_SEARCH_STEPS:
                slope = ca.dot(g, d)
                chosen = None
                for a in reversed(LINE_SEARCH_LENGTHS):
                    trial = lam + a * d
                    qt = self.at(trial, G, h, U)[2]
                    ok = qt >= q + ARMIJO * a * slope
                    chosen = trial if chosen is None else ca.if_else(ok, trial, chosen)
                assert chosen is not None
                lam = chosen
            else:
                lam = lam + d
            F, D, q = self.at(lam, G, h, U)
        self._symbolic = {"F": F, "lam": lam, **self._certificate(F, lam, G, h, U)}
        return self._symbolic

    def _certificate(self, F, lam, G, h, U) -> dict:
        eq, costs = self.eq, self.costs
        s = G.T @ lam
        grad = costs.dphi(F)
        # equilibrium rows to KKT_RTOL of their scale
        rows = G @ F - h
        rscale = ca.fmax(ca.fabs(G) @ ca.fabs(F) + ca.fabs(h), 1.0)
        prim = ca.mmax(ca.fabs(rows) / rscale) if self.k else ca.SX(0.0)
        # bound multipliers (stationarity grad = G^T lam + z_lo - z_up) and the free forces
        t = s - costs.linear
        at_lo = t <= 0
        at_up = (F >= U) * (1 - at_lo) if U is not None else ca.SX.zeros(self.n)
        free = (1 - at_lo) * (1 - at_up)
        z_lo = at_lo * (grad - s)
        z_up = at_up * (s - grad)
        # relative to the largest gradient entry (objectives come in any units)
        stat = ca.mmax(free * ca.fabs(grad - s)) / ca.fmax(ca.mmax(ca.fabs(grad)), 1e-300)
        mscale = ca.fmax(ca.fmax(ca.mmax(ca.fabs(grad)), ca.mmax(z_lo + z_up)), 1e-300)
        degenerate = ca.mmax((at_lo + at_up) * ((z_lo + z_up) <= tol.DEGENERATE_RTOL * mscale))
        xscale = ca.fmax(1.0, ca.mmax(ca.fabs(F)))
        near = free * (F <= tol.NEAR_ACTIVE_RTOL * xscale)
        if U is not None:
            near = near + free * (U - F <= tol.NEAR_ACTIVE_RTOL * xscale)
        residual = eq.residual_expression(F)
        convex = ca.mmin(costs.convex())
        kkt = ca.fmax(prim, stat)
        certified = ((kkt <= tol.KKT_RTOL) * (residual <= tol.EQUILIBRIUM_RTOL)
                     * (1 - degenerate) * (1 - ca.mmax(near)) * convex)
        fun = ca.sum1(costs.phi(F))
        y = ca.vertcat(lam, z_lo, z_up) if U is not None else ca.vertcat(lam, z_lo)
        return {"fun": fun, "kkt": kkt, "residual": residual, "certified": certified,
                "multipliers": y}

    def jacobian_expression(self, lam_final, idx):
        """(n, q) SX of ``eq.p``: ``dF/dp`` of the entries ``idx`` on the active set of the
        multipliers ``lam_final`` (the implicit derivative, see the module docstring)."""
        eq = self.eq
        G, h = eq.G, eq.h
        U = eq.fmax if self.upper else None
        lb = ca.SX.sym("lam_bar", self.k)
        psel = ca.vertcat(*[eq.p[i] for i in idx])
        Fb = self.forces_of(lb, G, U)
        R = h - G @ Fb
        dlam = -ca.solve(ca.jacobian(R, lb), ca.jacobian(R, psel))
        JF = ca.jacobian(Fb, lb) @ dlam + ca.jacobian(Fb, psel)
        return ca.substitute(JF, lb, lam_final)

    # -- kernels ---------------------------------------------------------------------------
    def kernel(self, names: tuple[str, ...], base: np.ndarray, wrt: tuple[str, ...] = (),
               jit: bool = False) -> DualNewtonKernel:
        """The mapped function of the varied ``names`` around ``base`` (built once, cached)."""
        key = (names, np.asarray(base, float).tobytes(), tuple(wrt), bool(jit))
        with self._lock:
            hit = self._kernels.get(key)
            if hit is not None:
                self._kernels.move_to_end(key)
                return hit
        digest = hashlib.sha1(repr((self.form.criterion, id(self), key)).encode()).hexdigest()
        kern = DualNewtonKernel(self, names, np.asarray(base, float), tuple(wrt), jit,
                                label=f"invstat_dual_newton_{digest[:10]}")
        with self._lock:
            self._kernels[key] = kern
            while len(self._kernels) > KERNEL_CACHE_SIZE:
                self._kernels.popitem(last=False)
        return kern

    def solve_all(self, p) -> dict[str, np.ndarray]:
        """One case at the full parameter vector ``p`` ((n_p,) float), CasADi's virtual
        machine: ``forces``, ``multipliers``, ``fun``, ``kkt``, ``residual``, ``certified``."""
        names = tuple(self.eq.p_names)
        # every entry is an input: one kernel (the base is never read) for every p
        kern = self.kernel(names, np.zeros(len(names)))
        return {k: v[0] for k, v in kern(np.asarray(p, float)[None, :], 1).items()}


class DualNewtonKernel:
    """One CasADi function of the varied parameters ``x`` (the chunk's columns) -> forces,
    multipliers, objective, KKT residual, equilibrium residual, certificate (+ Jacobian),
    JIT-compiled where asked and mapped over cases (:class:`~invstat.problem.jit.
    MappedFunction`)."""

    OUTPUTS = ("forces", "multipliers", "fun", "kkt", "residual", "certified", "jacobian",
               "screen")

    def __init__(self, solver: DualNewton, names, base, wrt, jit: bool, label: str):
        eq = solver.eq
        sym = solver.symbolic()
        x, pe, inputs = case_inputs(eq, names, base, wrt)
        outs = [sym["F"], sym["multipliers"], sym["fun"], sym["kkt"], sym["residual"],
                sym["certified"]]
        self.k = len(wrt)
        self.n = solver.n
        if wrt:
            J = solver.jacobian_expression(sym["lam"], [eq.index(w) for w in wrt])
            outs.append(ca.reshape(J, self.n * self.k, 1))  # column-major
        else:
            outs.append(ca.SX(0.0))
        outs = ca.substitute(outs, [eq.p], [pe])
        # the geometry-and-mechanism screen of the batch, in the same function
        outs.append(checks.screen_expression(eq, outs[0], pe))
        outs, x = fold_unvaried(eq, outs, x, names, inputs, base)
        self.inputs = tuple(names)
        self.fn = MappedFunction(label, x, list(outs), jit)
        self.jit = self.fn.jit
        self.n_instructions = self.fn.n_instructions

    def __call__(self, X: np.ndarray, threads: int) -> dict[str, np.ndarray]:
        """Evaluate ``X`` ((c, len(inputs)) float): ``forces`` (c, n), ``multipliers`` (c,
        n_multipliers), ``fun``, ``kkt``, ``residual`` (c,), ``certified`` (c,) bool (finite
        numbers only), ``screen`` (c,) (non-zero: check the case exactly,
        :func:`invstat.statics.checks.screen_expression`) and ``jacobian`` (c, n, q)."""
        outs = self.fn(X, threads)
        c = X.shape[0]
        res = {name: outs[j] for j, name in enumerate(self.OUTPUTS)}
        for name in ("fun", "kkt", "residual", "screen"):
            res[name] = res[name].reshape(c)
        finite = (np.isfinite(res["forces"]).all(axis=1)
                  & np.isfinite(res["multipliers"]).all(axis=1) & np.isfinite(res["kkt"])
                  & np.isfinite(res["residual"]))
        res["certified"] = (res["certified"].reshape(c) == 1.0) & finite
        if self.k:
            res["jacobian"] = np.ascontiguousarray(
                outs[6].reshape(c, self.k, self.n).transpose(0, 2, 1))
        else:
            del res["jacobian"]
        return res
