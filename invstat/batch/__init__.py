"""Batch solves (``solve_batch``, ``jacobian_batch``, the streaming ``iter_batches``), sweeps and
Dask: the public entry points in :mod:`invstat.batch.batch`; the case table in
:mod:`.cases`, one chunk through the compiled problem in :mod:`.runner`, Dask in :mod:`.dask`,
the output DataFrames in :mod:`.collect`."""

from __future__ import annotations

from invstat.batch.batch import (
    COMPILED_CHUNK,
    JIT_MIN_CASES,
    LOOP_CHUNK,
    BatchDiagnostics,
    CaseSet,
    iter_batches,
    jacobian_batch,
    solve_batch,
)

__all__ = [
    "COMPILED_CHUNK",
    "JIT_MIN_CASES",
    "LOOP_CHUNK",
    "BatchDiagnostics",
    "CaseSet",
    "iter_batches",
    "jacobian_batch",
    "solve_batch",
]
