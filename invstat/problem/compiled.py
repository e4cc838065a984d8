"""The compiled problem: one criterion on one model, built once, solving one case or many.

:func:`invstat.problem.compile_problem` returns the :class:`CompiledProblem` of a (criterion,
model) pair, cached in one place. Every route to an answer goes through its public methods:
``invstat.solve`` calls :meth:`CompiledProblem.solve`, every batch path
:meth:`CompiledProblem.solve_many`, the sensitivities read the solution it returns. Three
kinds exist, chosen by the criterion's hooks (:class:`invstat.Criterion`):

* a compiled closed form (:class:`~invstat.problem.closed_form.CompiledClosedForm`) when
  ``forces_expression(eq)`` is an SX expression (``spring``);
* a compiled optimisation problem (:class:`~invstat.problem.compiled_optimisation.
  CompiledOptimisation`) when ``formulate(eq)`` returns a formulation;
* :class:`CompiledCriterion` otherwise: the criterion's own ``solve``, case by case.

Every kind screens a batch with the one geometry-and-mechanism check
(:mod:`invstat.statics.checks`), so a case ``invstat.solve`` refuses gets the status
``"plan_error"`` or ``"mechanism"`` and that error's message, never numbers.
"""

from __future__ import annotations

import threading
import warnings
from collections import OrderedDict
from collections.abc import Callable
from typing import ClassVar, TypeVar

import casadi as ca
import numpy as np

import invstat.statics.checks as checks
from invstat import status as st
from invstat.errors import InvstatError, InvstatWarning
from invstat.problem.cases import CaseChunk, CaseResults
from invstat.problem.jit import MappedFunction
from invstat.result import Result

__all__ = ["MEMO_SIZE", "CompiledCriterion", "CompiledProblem"]

#: Derived objects (derivative functions per active set, ...) kept per compiled problem.
MEMO_SIZE = 256

T = TypeVar("T")


class CompiledProblem:
    """Base class: one criterion on one :class:`~invstat.statics.Equilibrium`.

    Attributes
    ----------
    criterion : invstat.Criterion
    eq : invstat.statics.Equilibrium
    kind : str
        ``"closed_form"``, ``"optimisation"`` or ``"criterion"``.
    """

    kind: ClassVar[str] = ""

    def __init__(self, criterion, eq):
        self.criterion = criterion
        self.eq = eq
        self._lock = threading.RLock()
        self._memo: OrderedDict[object, object] = OrderedDict()
        self._memo_lock = threading.Lock()

    @property
    def name(self) -> str:
        """The criterion's registered name."""
        return self.criterion.name

    @property
    def compiled_kernels(self) -> bool:
        """True when :meth:`solve_many` runs one compiled, mapped CasADi function (worth JIT
        and large chunks): closed forms, and the compiled solvers of optimisation criteria."""
        return False

    @property
    def chunk_cases(self) -> int | None:
        """Cases per batch chunk this problem's solver works best with (None: the batch's
        default for its kind, :func:`invstat.batch.batch.default_chunk_size`)."""
        return None

    @property
    def jit_min_cases(self) -> int | None:
        """Cases from which a batch with ``jit=None`` JIT-compiles this problem's kernels
        (None: the batch's default, :data:`invstat.batch.batch.JIT_MIN_CASES`)."""
        return None

    # -- the two verbs ---------------------------------------------------------------------
    def solve(self, p) -> Result:
        """The :class:`~invstat.Result` at one parameter vector ``p`` ((n_p,) float).

        The caller has applied :func:`invstat.statics.checks.check` (``invstat.solve`` does).
        """
        raise NotImplementedError

    def solve_many(self, chunk: CaseChunk, *, wrt: tuple[str, ...] = (), jit: bool = False,
                   threads: int = 1, diagnostics: bool = True,
                   reactions: bool = False) -> CaseResults:
        """Solve every case of ``chunk`` (see :class:`~invstat.problem.cases.CaseResults`).

        Parameters
        ----------
        chunk : CaseChunk
        wrt : tuple of str
            Parameters to differentiate with respect to in the same call, where the problem
            can (compiled closed forms); others leave ``jacobian`` None.
        jit, threads : bool, int
            JIT compilation and map threads (compiled closed forms).
        diagnostics : bool
            False lets a compiled closed form skip the residual (status and residual None).
        reactions : bool
            Compiled closed forms also return the minimum-norm reaction components
            (``CaseResults.reactions``) from the same call; others leave them None.
        """
        raise NotImplementedError

    # -- shared pieces ---------------------------------------------------------------------
    def memo(self, key, build: Callable[[], T]) -> T:
        """An object derived from this problem (e.g. a derivative function), built once by
        ``build()`` and kept with the problem (at most :data:`MEMO_SIZE`, least recently used
        out first): the one cache of everything compiled for a (criterion, model) pair."""
        with self._memo_lock:
            if key in self._memo:
                self._memo.move_to_end(key)
                return self._memo[key]  # type: ignore[return-value]
        value = build()
        with self._memo_lock:
            self._memo[key] = value
            while len(self._memo) > MEMO_SIZE:
                self._memo.popitem(last=False)
        return value

    def screen(self, chunk: CaseChunk) -> dict[int, tuple[str, str]]:
        """``{row: (status, message)}`` of the cases the geometry-and-mechanism check rejects:
        :func:`~invstat.statics.checks.screen_expression` for every case (one mapped call of
        the screen specialised to the chunk's varied entries, the others folded in as
        constants), the exact :func:`~invstat.statics.checks.check` for the flagged ones."""
        eq = self.eq

        def build():
            x = ca.SX.sym("x", len(chunk.index))
            pos = {i: j for j, i in enumerate(chunk.index)}
            pe = ca.vertcat(*[x[pos[i]] if i in pos else ca.SX(float(chunk.base[i]))
                              for i in range(chunk.base.size)])
            return MappedFunction("screen", x, [checks.screen_expression(eq, p=pe)], False)

        fn = self.memo(("screen", chunk.index, np.asarray(chunk.base, float).tobytes()), build)
        g = fn(chunk.X)[0].ravel()  # one mapped call per block of cases (no DM copies)
        suspect = ~(g == 0.0)
        if not suspect.any():
            return {}
        rows = np.flatnonzero(suspect)
        found = checks.reject(eq, chunk.subset(rows).P, np.ones(rows.size, bool))
        return {int(rows[j]): v for j, v in found.items()}


class CompiledCriterion(CompiledProblem):
    """A criterion without closed form or formulation: its own ``solve``, case by case."""

    kind = "criterion"

    def solve(self, p) -> Result:
        return self.criterion.solve(self.eq, np.asarray(p, float))

    def solve_many(self, chunk: CaseChunk, *, wrt: tuple[str, ...] = (), jit: bool = False,
                   threads: int = 1, diagnostics: bool = True,
                   reactions: bool = False) -> CaseResults:
        c, n = chunk.n_cases, self.eq.n_muscles
        out = CaseResults(forces=np.full((c, n), np.nan), status=np.empty(c, np.int8),
                          residual=np.full(c, np.nan), nit=np.zeros(c, np.int32),
                          nonunique=np.zeros(c, bool), message=[""] * c, method="loop")
        assert out.message is not None and out.status is not None and out.residual is not None
        rejected: dict[int, tuple[str, str]] = {}
        for i in range(c):
            p = chunk.parameters(i)
            try:
                checks.check(self.eq, p)
            except InvstatError as exc:
                rejected[i] = (st.status_of_error(exc), st.error_message(exc))
                continue
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", InvstatWarning)
                    res = self.solve(p)
            except InvstatError as exc:
                out.status[i] = st.codes([st.status_of_error(exc)])[0]
                out.message[i] = st.error_message(exc)
                continue
            out.forces[i] = res.x
            out.status[i] = st.codes([res.status])[0]
            out.residual[i] = res.residual
            out.nit[i] = res.nit
            out.nonunique[i] = res.nonunique
            out.message[i] = res.message
        out.reject(rejected)
        return out
