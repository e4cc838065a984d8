"""The outputs of a batch: DataFrames of forces and Jacobians, per-case diagnostics."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from invstat.arrays import product_index
from invstat.errors import InvstatWarning

__all__ = ["BatchDiagnostics", "collect", "join_index"]


@dataclass(frozen=True)
class BatchDiagnostics:
    """Per-case diagnostics of a batch solve (returned with ``diagnostics=True``).

    Attributes
    ----------
    table : pandas.DataFrame
        One row per case: ``status`` (a :data:`invstat.STATUSES` word, or ``"plan_error"`` /
        ``"mechanism"`` for a case the geometry-and-mechanism check rejects, for which
        ``invstat.solve`` raises: NaN forces, that error's message), ``residual`` (relative
        equilibrium residual, as :attr:`invstat.Result.residual`), ``nit``, ``nonunique``
        (bool, as :attr:`invstat.Result.nonunique`: the optimum is not unique in the muscle
        forces and the minimum-norm forces are reported) and ``message``.
    method : str
        ``"jit"`` (compiled closed form), ``"casadi_vm"`` (closed form, CasADi virtual
        machine), ``"batch_clarabel"``, ``"batch_ipopt"`` (compiled optimisation problem),
        ``"batch_active_set"`` (the compiled LP solver, Clarabel for the cases it does not
        certify), ``"jit_dual_newton"`` or ``"dual_newton"`` (the compiled, certified solver
        of separable criteria, JIT or CasADi's virtual machine) or ``"loop"`` (the
        criterion's own solve, case by case).
    fallback : int
        Cases the fast path did not settle (for the compiled solvers: not certified) and
        that were re-solved one at a time by the reference path (their rows equal
        :func:`invstat.solve`'s).
    """

    table: Any
    method: str
    fallback: int = 0

    @property
    def status(self):
        return self.table["status"]

    @property
    def residual(self):
        return self.table["residual"]

    @property
    def all_optimal(self) -> bool:
        return bool((self.table["status"] == "optimal").all())


def collect(gen, muscles, wrt, want_diag):
    """``(forces, jacobian or None, BatchDiagnostics or None)`` DataFrames from the chunks of
    :func:`invstat.batch.iter_batches`."""
    import pandas as pd

    F_parts, J_parts, idx_parts, diag_parts, R_parts = [], [], [], [], []
    S_parts: list = []
    method = ""
    n_rejected, first = 0, None
    n_fallback = 0
    for idx, out in gen:
        n_fallback += int(out.get("fallback") or 0)
        rejected = out.get("rejected") or {}
        if rejected and first is None:
            i = min(rejected)
            first = (idx[i], rejected[i])
        n_rejected += len(rejected)
        F_parts.append(out["forces"])
        R_parts.append(out.get("reactions"))
        S_parts.append(out.get("reaction_split"))
        idx_parts.append(idx)
        if wrt:
            J_parts.append(out["jacobian"])
        method = out["compiled"]
        if want_diag:
            c = out["forces"].shape[0]
            msgs = out["message"] if out["message"] is not None else [""] * c
            diag_parts.append(pd.DataFrame({"status": out["status"],
                                            "residual": out["residual"],
                                            "nit": out["nit"], "nonunique": out["nonunique"],
                                            "message": msgs}))
    if n_rejected and not want_diag and first is not None:
        warnings.warn(f"{n_rejected} case(s) rejected (NaN forces; status \"plan_error\" or "
                      f"\"mechanism\" with diagnostics=True), the first at case {first[0]!r}: "
                      f"{first[1]}", InvstatWarning, stacklevel=3)
    n = len(muscles)
    # one copy into a column-major block, which pandas then wraps without copying
    F = np.empty((n, sum(p.shape[0] for p in F_parts))).T
    start = 0
    for part in F_parts:
        F[start:start + part.shape[0]] = part
        start += part.shape[0]
    index = join_index(idx_parts)
    forces = pd.DataFrame(F, columns=list(muscles), index=index, copy=False)
    jac = None
    if wrt:
        J = np.concatenate(J_parts) if J_parts else np.zeros((0, n, len(wrt)))
        cols = product_index([list(muscles), list(wrt)], ["muscle", "wrt"])
        jac = pd.DataFrame(J.reshape(J.shape[0], -1), columns=cols, index=index)
    diag = None
    if want_diag:
        table = (pd.concat(diag_parts, ignore_index=True) if diag_parts else
                 pd.DataFrame(columns=["status", "residual", "nit", "nonunique", "message"]))
        table.index = index
        diag = BatchDiagnostics(table=table, method=method, fallback=n_fallback)
    if R_parts and all(r is not None for r in R_parts):
        forces.attrs["reactions"] = np.concatenate(R_parts)  # read by the condylar frame
        if all(s is not None for s in S_parts):
            forces.attrs["reaction_split"] = [w for s in S_parts for w in s]
    return forces, jac, diag


def join_index(parts):
    """One pandas index from the chunks' row labels."""
    import pandas as pd

    if not parts:
        return pd.RangeIndex(0)
    if all(isinstance(p, range) for p in parts):
        return pd.RangeIndex(parts[0].start, parts[-1].stop)
    return parts[0].append(list(parts[1:])) if len(parts) > 1 else parts[0]


