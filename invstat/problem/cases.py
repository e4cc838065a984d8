"""Many cases of one problem: the chunk a compiled problem solves, and what it returns.

A case is one parameter vector ``p = [plan ; model parameters]``; a :class:`CaseChunk` holds the
varied entries of a few thousand of them (the rest keep a base vector), and
:meth:`invstat.problem.CompiledProblem.solve_many` returns :class:`CaseResults`, arrays with
one row per case.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from invstat import status as st

__all__ = ["CaseChunk", "CaseResults"]


@dataclass(frozen=True)
class CaseChunk:
    """Cases that differ from ``base`` in the entries ``names``.

    Attributes
    ----------
    index : tuple of int
        Position of each name in the parameter vector (``eq.index(name)``).
    names : tuple of str
        Plan keys and/or model-parameter names (the columns of ``X``).
    base : (n_p,) float
        The parameter vector every case starts from.
    X : (c, len(names)) float
        The varied values, one row per case.
    """

    index: tuple[int, ...]
    names: tuple[str, ...]
    base: np.ndarray
    X: np.ndarray

    @property
    def n_cases(self) -> int:
        return int(self.X.shape[0])

    @cached_property
    def P(self) -> np.ndarray:
        """(n_p, c) float, column-major: every case's full parameter vector (casadi's layout);
        built once per chunk and read-only (the solve and its derivatives share it)."""
        Pt = np.repeat(np.asarray(self.base, float)[None, :], self.n_cases, axis=0)
        Pt[:, list(self.index)] = self.X
        Pt.flags.writeable = False
        return Pt.T

    def parameters(self, i: int) -> np.ndarray:
        """(n_p,) float: the full parameter vector of case ``i``."""
        p = np.array(self.base, float)
        p[list(self.index)] = self.X[i]
        return p

    def subset(self, rows) -> CaseChunk:
        """The cases ``rows`` (indices or a mask) only."""
        return CaseChunk(self.index, self.names, self.base, self.X[rows])


@dataclass
class CaseResults:
    """What a compiled problem returns for a chunk of ``c`` cases (one row each).

    Attributes
    ----------
    forces : (c, n) float, N
        NaN for a case without a solution.
    status : (c,) int8
        :func:`invstat.status.codes` of the status words (:data:`invstat.status.CASE_STATUSES`).
    residual : (c,) float or None
        Relative equilibrium residual (None when not computed: a closed form without
        diagnostics).
    nit : (c,) int32
    nonunique : (c,) bool
    message : list of str or None
        Per case; None when every case is plainly optimal and no message was built.
    method : str
        ``"jit"``, ``"casadi_vm"`` (compiled closed form), ``"batch_clarabel"``,
        ``"batch_ipopt"`` (optimisation), ``"batch_active_set"`` (the compiled LP solver) or
        ``"loop"`` (the criterion's own solve).
    rejected : dict of int to str
        Cases the geometry-and-mechanism check rejects: row -> message (status
        ``plan_error`` or ``mechanism``).
    variables : (c, nx) float or None
        Decision variables of an optimisation criterion.
    multipliers : (c, n_multipliers) float or None
        Their multipliers, stacked by block.
    jacobian : (c, n, q) float or None
        ``dF/dp`` where computed in the same call (compiled closed forms).
    reactions : (c, 3 n_supports) float or None
        Reaction components (N, model frame, ``SUPPORT.x|y|z``) where computed in the same
        call when asked for: the minimum-norm ones of a compiled closed form, or the reaction
        variables of an optimisation criterion that has them.
    reaction_split : list of str or None
        With the reaction variables of an optimisation criterion: how each case's optimum
        splits the indeterminate reactions (:func:`invstat.statics.determinacy.
        split_of_solution`, as in :func:`invstat.solve`).
    tie_break : (c,) bool or None
        The minimum-norm tie-break stage ran (and solved) at the case
        (:attr:`invstat.Result.tie_break` is not None).
    fallback : int
        Cases re-solved one at a time (the reference path) because the fast path was not
        plainly optimal (for the compiled LP and dual Newton solvers: not certified).
    jacobian_pending : (c,) bool or None
        Rows of ``jacobian`` the compiled call left to the reference derivatives (the cases
        it re-solved with the reference backend); None when every row is computed or no
        ``jacobian`` is given.
    """

    forces: np.ndarray
    status: np.ndarray | None
    residual: np.ndarray | None
    nit: np.ndarray
    nonunique: np.ndarray
    message: list[str] | None
    method: str
    rejected: dict[int, str] = field(default_factory=dict)
    variables: np.ndarray | None = None
    multipliers: np.ndarray | None = None
    jacobian: np.ndarray | None = None
    reactions: np.ndarray | None = None
    reaction_split: list[str] | None = None
    tie_break: np.ndarray | None = None
    fallback: int = 0
    jacobian_pending: np.ndarray | None = None

    @property
    def n_cases(self) -> int:
        return int(self.forces.shape[0])

    def rows(self, rows) -> CaseResults:
        """The results of the cases ``rows`` (indices or a mask) only (copies)."""
        def pick(a):
            return None if a is None else np.asarray(a)[rows].copy()
        idx = np.arange(self.n_cases)[rows]
        msg = None if self.message is None else [self.message[i] for i in idx]
        return CaseResults(forces=self.forces[rows].copy(), status=pick(self.status),
                           residual=pick(self.residual), nit=self.nit[rows].copy(),
                           nonunique=self.nonunique[rows].copy(), message=msg,
                           method=self.method, variables=pick(self.variables),
                           multipliers=pick(self.multipliers), jacobian=pick(self.jacobian),
                           reactions=pick(self.reactions),
                           reaction_split=(None if self.reaction_split is None else
                                           [self.reaction_split[i] for i in idx]),
                           tie_break=pick(self.tie_break),
                           jacobian_pending=pick(self.jacobian_pending))

    def status_words(self) -> np.ndarray | None:
        """(c,) object array of status words (None without status)."""
        return None if self.status is None else st.words(self.status)

    def reject(self, rejected: dict[int, tuple[str, str]]) -> None:
        """Mark cases as rejected (``{row: (status, message)}``, see
        :func:`invstat.statics.checks.reject`): NaN forces, their status and message."""
        if not rejected:
            return
        rows = np.fromiter(rejected, np.intp, len(rejected))
        self.forces[rows] = np.nan
        if self.jacobian_pending is not None:
            self.jacobian_pending[rows] = False
        for arr in (self.residual, self.jacobian, self.variables, self.multipliers,
                    self.reactions):
            if arr is not None:
                arr[rows] = np.nan
        self.nonunique[rows] = False
        if self.tie_break is not None:
            self.tie_break[rows] = False
        self.nit[rows] = 0
        if self.status is not None:
            if self.message is None:
                self.message = [""] * self.n_cases
            for i, (word, msg) in rejected.items():
                self.status[i] = st.codes([word])[0]
                self.message[i] = msg
        self.rejected.update({i: msg for i, (_, msg) in rejected.items()})
