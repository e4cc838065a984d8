"""One chunk of a batch through the compiled problem: forces, statuses, Jacobians.

The same function runs in-process and on a Dask worker, so a chunk's results never depend on
where it ran.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from invstat.derivatives.dispatch import batch_jacobians, derivative_kind
from invstat.problem.cases import CaseChunk
from invstat.problem.compiled import CompiledProblem

__all__ = ["check_differentiable", "solve_chunk"]


def check_differentiable(cp: CompiledProblem) -> None:
    """Raise :class:`~invstat.errors.OptionError` before any solve if ``cp``'s criterion has
    no exact derivative (the decision of :func:`invstat.derivatives.derivative_kind`)."""
    derivative_kind(cp)


def solve_chunk(cp: CompiledProblem, chunk: CaseChunk, wrt: tuple[str, ...], jit: bool,
                threads: int, diagnostics: bool = True,
                reactions: bool = False) -> dict[str, Any]:
    """Solve the cases of ``chunk``: the arrays :func:`invstat.batch.iter_batches` yields.

    Returns
    -------
    dict
        ``forces`` (c, n), ``status`` ((c,) int8 codes, or None without diagnostics for a
        closed form), ``residual``, ``nit``, ``nonunique``, ``message``, ``rejected``
        ({row: message}), ``compiled`` (the method), ``fallback``, with ``wrt``,
        ``jacobian`` (c, n, len(wrt)) and, with ``reactions``, the ``reactions``
        (c, 3 n_supports) and ``reaction_split`` of :class:`~invstat.problem.cases.CaseResults`
        where the compiled problem gives them.
    """
    res = cp.solve_many(chunk, wrt=wrt, jit=jit, threads=threads, diagnostics=diagnostics,
                        reactions=reactions)
    out: dict[str, Any] = {"forces": res.forces, "status": res.status,
                           "residual": res.residual, "nit": res.nit,
                           "nonunique": res.nonunique, "message": res.message,
                           "rejected": res.rejected, "compiled": res.method,
                           "fallback": res.fallback}
    if res.reactions is not None:
        out["reactions"] = res.reactions
    if res.reaction_split is not None:
        out["reaction_split"] = res.reaction_split
    if wrt:
        J = res.jacobian
        idx = [cp.eq.index(w) for w in wrt]
        if J is None:
            J = batch_jacobians(cp, chunk, res, idx, jit=jit, threads=threads)
        elif res.jacobian_pending is not None and res.jacobian_pending.any():
            # cases the compiled solver left to the reference path: its derivatives
            rows = np.flatnonzero(res.jacobian_pending)
            J[rows] = batch_jacobians(cp, chunk.subset(rows), res.rows(rows), idx, jit=jit,
                                      threads=threads)
        out["jacobian"] = J
    return out
