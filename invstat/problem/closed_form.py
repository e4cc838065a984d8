"""The compiled closed form: a criterion whose forces are an explicit SX expression of ``p``.

For one case :meth:`CompiledClosedForm.solve` is the criterion's own ``solve`` (with its
criterion-specific extras, e.g. the spring's rigid displacement). For many cases the forces
expression is turned into ONE CasADi function of the varied entries of the parameter vector
(:class:`ClosedFormKernel`): the fixed entries are substituted as constants (so the expression
folds to a few hundred operations), the Jacobian is differentiated from the same reduced
expression (never a symbolic solve of the full KKT system), the equilibrium residual
(:meth:`~invstat.statics.Equilibrium.residual_expression`) and the geometry-and-mechanism
screen (:func:`~invstat.statics.checks.screen_expression`) are built into the same function,
which is JIT-compiled and mapped over the cases (:class:`~invstat.problem.jit.MappedFunction`).
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import casadi as ca
import numpy as np

import invstat.statics.checks as checks
from invstat import status as st
from invstat import tolerances as tol
from invstat.problem.cases import CaseChunk, CaseResults
from invstat.problem.compiled import CompiledProblem
from invstat.problem.jit import MappedFunction, case_inputs, fold_unvaried
from invstat.result import Result

__all__ = ["ClosedFormKernel", "CompiledClosedForm"]

#: Kernels kept per compiled closed form (one per varied names, base vector, wrt, options).
KERNEL_CACHE_SIZE = 32


class ClosedFormKernel:
    """One CasADi function of the varied parameters ``x`` -> forces, screen (+ Jacobian,
    residual), mapped over cases.

    Attributes
    ----------
    inputs : tuple of str
        The names of the function's input columns (the varied names).
    jit : bool
    n_instructions : int
    """

    def __init__(self, eq, forces, names: tuple[str, ...], base: np.ndarray,
                 wrt: tuple[str, ...], jit: bool, label: str, residual: bool = True,
                 reactions: bool = False):
        x, pe, inputs = case_inputs(eq, names, base, wrt)
        self.n = eq.n_muscles
        self.k = len(wrt)
        self.residual = bool(residual)
        # every output symbolic in eq.p first, then ONE substitution of the fixed entries, so
        # the outputs share their subexpressions (G, the lines of action) in one graph
        symbolic = [forces]
        if residual:
            symbolic.append(eq.residual_expression(forces))
        # the minimum-norm reaction of every support (condylar loads), from the same forces
        self.reactions = bool(reactions)
        if reactions:
            symbolic.append(eq.support_vector_expression(eq.reactions(forces))[1])
        subst = ca.substitute(symbolic, [eq.p], [pe])
        F = subst[0]
        outs = [F, checks.screen_expression(eq, F, pe)]  # the screen: always on
        if wrt:
            xw = ca.vertcat(*[x[inputs.index(w)] for w in wrt])
            outs.append(ca.reshape(ca.jacobian(F, xw), self.n * self.k, 1))  # column-major
        outs += subst[1:]
        # wrt keys that are not varied: differentiate first, then fold their base values
        outs, x = fold_unvaried(eq, outs, x, names, inputs, base)
        self.inputs = names
        self.fn = MappedFunction(label, x, outs, jit)
        self.jit = self.fn.jit
        self.n_instructions = self.fn.n_instructions

    def __call__(self, X: np.ndarray, threads: int) -> dict[str, np.ndarray]:
        """Evaluate ``X`` ((c, len(inputs)) float): ``forces`` (c, n), ``screen`` (c,),
        ``jacobian`` (c, n, k), ``residual`` (c,), ``reactions`` (c, 3 n_supports)."""
        outs = self.fn(X, threads)
        c = X.shape[0]
        res = {"forces": outs[0], "screen": outs[1].reshape(c)}
        j = 2
        if self.k:
            # column-major (n, k) per case
            res["jacobian"] = np.ascontiguousarray(
                outs[j].reshape(c, self.k, self.n).transpose(0, 2, 1))
            j += 1
        if self.residual:
            res["residual"] = outs[j].reshape(c)
            j += 1
        if self.reactions:
            res["reactions"] = outs[j]
        return res


class CompiledClosedForm(CompiledProblem):
    """A criterion with a closed form (``forces_expression``), see the module docstring."""

    kind = "closed_form"

    def __init__(self, criterion, eq, forces):
        super().__init__(criterion, eq)
        self.forces = forces
        self._kernels: OrderedDict[tuple, ClosedFormKernel] = OrderedDict()
        self._kernel_lock = threading.Lock()

    @property
    def compiled_kernels(self) -> bool:
        return True

    def solve(self, p) -> Result:
        return self.criterion.solve(self.eq, np.asarray(p, float))

    def kernel(self, names: tuple[str, ...], base: np.ndarray, wrt: tuple[str, ...] = (),
               jit: bool = False, residual: bool = True,
               reactions: bool = False) -> ClosedFormKernel:
        """The kernel of the varied ``names`` around ``base`` (built once, cached)."""
        key = (names, np.asarray(base, float).tobytes(), wrt, bool(jit), bool(residual),
               bool(reactions))
        with self._kernel_lock:
            hit = self._kernels.get(key)
            if hit is not None:
                self._kernels.move_to_end(key)
                return hit
        digest = hashlib.sha1(repr((self.name, id(self), key)).encode()).hexdigest()[:10]
        kern = ClosedFormKernel(self.eq, self.forces, names, base, wrt, jit,
                                label=f"invstat_{self.name}_{digest}", residual=residual,
                                reactions=reactions)
        with self._kernel_lock:
            self._kernels[key] = kern
            while len(self._kernels) > KERNEL_CACHE_SIZE:
                self._kernels.popitem(last=False)
        return kern

    def solve_many(self, chunk: CaseChunk, *, wrt: tuple[str, ...] = (), jit: bool = False,
                   threads: int = 1, diagnostics: bool = True,
                   reactions: bool = False) -> CaseResults:
        kern = self.kernel(chunk.names, chunk.base, tuple(wrt), jit, residual=diagnostics,
                           reactions=reactions)
        out = kern(chunk.X, threads)
        c = chunk.n_cases
        F = out["forces"]
        suspect = ~(out["screen"] == 0.0)
        rejected = (checks.reject(self.eq, chunk.subset(suspect).P, np.ones(int(suspect.sum()),
                                                                          bool))
                    if suspect.any() else {})
        rows = np.flatnonzero(suspect)
        rejected = {int(rows[j]): v for j, v in rejected.items()}
        status = residual = message = None
        if diagnostics:
            residual = out["residual"]
            finite = np.isfinite(F).all(axis=1) & np.isfinite(residual)
            words = np.where(residual <= tol.EQUILIBRIUM_RTOL, "optimal", "optimal_inaccurate")
            words = np.where(finite, words, "solver_error")
            status = st.codes(words)
            bad = np.flatnonzero(status != st.codes(["optimal"])[0])
            if bad.size:
                message = [""] * c
                for i in bad:
                    message[i] = (st.message("residual", residual=residual[i],
                                             tolerance=tol.EQUILIBRIUM_RTOL)
                                  if words[i] == "optimal_inaccurate" else
                                  "non-finite forces: the closed form is singular here")
        res = CaseResults(forces=F, status=status, residual=residual,
                          nit=np.zeros(c, np.int32), nonunique=np.zeros(c, bool),
                          message=message, method="jit" if kern.jit else "casadi_vm",
                          jacobian=out.get("jacobian"), reactions=out.get("reactions"))
        res.reject(rejected)
        return res
