"""Batch solves: many plans (or model-parameter sets) of one model under one criterion.

``solve_batch(model, criterion, plans)`` returns one row of muscle forces per case;
``jacobian_batch`` adds the derivatives of every force with respect to chosen plan keys or model
parameters. Cases are processed in chunks, so a million-case sweep streams through
:func:`iter_batches` in bounded memory; ``scheduler=`` spreads the chunks over a Dask cluster.

Every chunk goes through the criterion's compiled problem
(:func:`invstat.problem.compile_problem`, the object ``invstat.solve`` uses too):
``CompiledProblem.solve_many`` screens the cases with the one geometry-and-mechanism check and
solves them (a JIT-compiled closed form, a batched Clarabel/Ipopt path whose unclear cases are
re-solved one at a time, or the criterion's own solve); see ``docs/batch.md``.

Every case is one column of the parameter vector ``p = [plan ; model parameters]``
(:class:`invstat.statics.Equilibrium`): the plan's columns name entries of ``p`` (plan keys such
as ``dtr``, or model-parameter names such as ``loads.bite_right_first_molar.magnitude``); every
other entry keeps its value from ``plan=``/``params=`` or the model.
"""

from __future__ import annotations

import importlib
import os
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import invstat.problem.jit as jit_tools
from invstat import status as st
from invstat.batch.cases import CaseSet, case_table, checked_chunks, chunks_of
from invstat.batch.collect import BatchDiagnostics, collect
from invstat.batch.condylar import CONDYLAR_FIELDS, condylar_frame
from invstat.batch.dask import Job, client_for, close_owned, dask_results
from invstat.batch.runner import check_differentiable, solve_chunk
from invstat.errors import OptionError, PlanError
from invstat.model.model import Model, load_model
from invstat.problem.cases import CaseChunk
from invstat.problem.compile import compile_problem
from invstat.problem.compiled import CompiledProblem
from invstat.problem.compiled_optimisation import LP_CHUNK
from invstat.problem.criterion import Criterion
from invstat.problem.registry import criterion_with_options
from invstat.statics.equilibrium import equilibrium
from invstat.statics.plan import supported_plan_keys

__all__ = ["COMPILED_CHUNK", "CONDYLAR_FIELDS", "JIT_MIN_CASES", "LOOP_CHUNK", "LP_CHUNK",
           "BatchDiagnostics", "CaseSet", "default_chunk_size", "iter_batches",
           "jacobian_batch", "solve_batch"]

#: Cases per chunk for compiled criteria (closed forms, the dual Newton solver).
COMPILED_CHUNK = 100_000
#: Cases per chunk for criteria solved case by case.
LOOP_CHUNK = 200
#: ``jit=None`` compiles only when a run has at least this many cases (compiling costs ~0.5 s).
JIT_MIN_CASES = 20_000


def positive_int(value, what: str) -> int | None:
    """``value`` (None or a positive int, not a bool or a string) as an int; else OptionError."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise OptionError(f"{what} must be a positive integer, got {value!r}")
    return int(value)


def default_chunk_size(cp: CompiledProblem) -> int:
    """Cases per chunk when ``chunk_size`` is not given: the problem's own
    (:attr:`~invstat.problem.compiled.CompiledProblem.chunk_cases`), else
    :data:`COMPILED_CHUNK` for compiled kernels and :data:`LOOP_CHUNK` for case-by-case
    solves."""
    return cp.chunk_cases or (COMPILED_CHUNK if cp.compiled_kernels else LOOP_CHUNK)


def iter_batches(model: str | Path | Model, criterion: str | Criterion = "spring",
                 plans=None, *, keys: Sequence[str] | None = None,
                 plan: Mapping[str, float] | None = None,
                 params: Mapping[str, float] | None = None,
                 options: Mapping[str, Any] | None = None, wrt: Sequence[str] | None = None,
                 chunk_size: int | None = None, jit: bool | None = None,
                 threads: int | None = None, scheduler=None,
                 diagnostics: bool = True,
                 chunks: Iterable[np.ndarray] | None = None, n_cases: int | None = None,
                 progress: Callable[[int], None] | None = None,
                 pose: Mapping[str, float] | None = None,
                 reactions: bool = False,
                 ) -> Iterator[tuple[Any, dict[str, Any]]]:
    """Solve cases chunk by chunk, yielding ``(index, arrays)`` in case order.

    ``arrays`` holds ``"forces"`` ((c, n) N), ``"status"`` ((c,) str), ``"residual"`` ((c,)),
    ``"nit"``, ``"nonunique"`` ((c,) bool), ``"message"`` (list of str or None), ``"rejected"``
    ({row in the chunk: message} of the cases the geometry-and-mechanism check rejects, status
    ``"plan_error"`` or ``"mechanism"``; their forces are NaN), ``"cases"`` ((c, k) the case
    values) and, with ``wrt``, ``"jacobian"`` ((c, n, len(wrt)), N per mm / N per deg / N per
    unit of a model parameter).
    ``diagnostics=False`` lets a compiled closed form skip the residual (``"status"`` and
    ``"residual"`` are then None). Memory stays bounded by a few chunks, so
    this is the streaming form of :func:`solve_batch` (``invstat sweep`` writes its output with it).

    Parameters
    ----------
    model, criterion, plans, keys, plan, params, options, chunk_size, jit, threads, scheduler, pose
        As in :func:`solve_batch`.
    wrt : sequence of str, optional
        Plan keys or model-parameter names to differentiate the forces with respect to.
    chunks : iterable of (c, k) float arrays, optional
        Instead of ``plans``: the case table already cut into chunks (e.g. a lazily generated
        grid); then ``keys`` names the columns.
    n_cases : int, optional
        Total number of cases when ``chunks`` is given (decides ``jit=None``).
    progress : callable, optional
        Called with the number of cases finished after each chunk.
    reactions : bool
        In-process, compiled closed forms also return ``"reactions"`` ((c, 3 n_supports),
        the minimum-norm reaction components, N, model frame) from the same compiled call,
        and optimisation criteria with reaction variables return theirs with
        ``"reaction_split"`` (how each optimum splits the indeterminate part).
    """
    m = load_model(model)
    crit = criterion_with_options(criterion, options)
    eq = equilibrium(m)
    base = eq.parameter_vector(plan, params, pose)
    wrt_t = tuple(str(w) for w in (wrt or ()))
    if len(set(wrt_t)) != len(wrt_t):
        raise PlanError(f"wrt names a parameter more than once: {list(wrt_t)}")
    eq.validate_params(wrt_t)
    cp = compile_problem(crit, eq)
    if wrt_t:
        check_differentiable(cp)
    closed = cp.compiled_kernels
    size = positive_int(chunk_size, "chunk_size") or default_chunk_size(cp)
    threads = positive_int(threads, "threads")
    if chunks is None:
        if plans is None:
            raise PlanError("solve_batch needs plans (a DataFrame, an array with keys= or a "
                            "list of plan mappings)")
        names, values, index = case_table(plans, keys, eq, base)
        total = values.shape[0]
        chunk_iter = chunks_of(values, size)
        offsets_index = index
    else:
        if keys is None:
            raise PlanError("chunks= needs keys= naming the columns")
        names = tuple(keys)
        eq.validate_params(names)
        total = n_cases
        chunk_iter = iter(chunks)
        offsets_index = None
    if jit is None:
        jit = closed and jit_tools.find_compiler() is not None and (
            total is None or total >= (cp.jit_min_cases or JIT_MIN_CASES))
    index_of = tuple(eq.index(nm) for nm in names)
    client, owned = client_for(scheduler)
    results: Iterator[dict]
    try:
        if client is None:
            n_threads = int(threads or os.cpu_count() or 1)
            results = (solve_chunk(cp, CaseChunk(index_of, names, base, X), wrt_t, bool(jit),
                                   n_threads, diagnostics, reactions) | {"cases": X}
                       for X in checked_chunks(chunk_iter, names))
        else:
            job = Job(model_toml=m.to_toml(), model_name=m.name or "", criterion=crit,
                      names=names, base=base,
                      wrt=wrt_t, jit=bool(jit), threads=int(threads or 1),
                      diagnostics=diagnostics)
            results = dask_results(client, job, checked_chunks(chunk_iter, names))
        done = 0
        for out in results:
            c = out["forces"].shape[0]
            idx = (offsets_index[done:done + c] if offsets_index is not None
                   else range(done, done + c))
            out = dict(out)
            if out["status"] is not None:
                out["status"] = st.words(out["status"])
            done += c
            if progress is not None:
                progress(done)
            yield idx, out
    finally:
        if owned:
            close_owned(client)


def solve_batch(model: str | Path | Model, criterion: str | Criterion = "spring", plans=None, *,
                keys: Sequence[str] | None = None, plan: Mapping[str, float] | None = None,
                params: Mapping[str, float] | None = None,
                options: Mapping[str, Any] | None = None, diagnostics: bool = False,
                chunk_size: int | None = None, jit: bool | None = None,
                threads: int | None = None, scheduler=None,
                progress: Callable[[int], None] | None = None,
                pose: Mapping[str, float] | None = None,
                outputs: Sequence[str] = ("forces",)):
    """Muscle forces of many cases: one row per case, one column per muscle.

    Parameters
    ----------
    model : str, path or Model
        A model file, a bundled name or a loaded :class:`~invstat.Model`.
    criterion : str or Criterion, default "spring"
    plans : pandas.DataFrame, (N, k) array or list of mappings
        The cases. A DataFrame's columns (an array's ``keys``) name plan keys (``dtr`` mm,
        ``drot`` deg, ...), pose keys (``open`` deg, ``glide`` mm, ``gape`` mm) or model
        parameters (``Model.parameters()`` names); entries not named keep the value from
        ``plan``/``pose``/``params``/the model.
    keys : sequence of str, optional
        Column names for an array ``plans``.
    plan, params : mapping, optional
        The base plan and model-parameter overrides every case starts from.
    pose : mapping, optional
        The base jaw pose every case starts from (``open``, ``glide``, ``gape``).
    options : mapping, optional
        Criterion options.
    diagnostics : bool, default False
        Also return a :class:`BatchDiagnostics` (status, residual, iterations, message per case).
    chunk_size : int, optional
        Cases per chunk (default 100,000 for compiled criteria: closed forms and the dual Newton
        solver; 4,096 for the compiled LP solver; 200 case-by-case).
    jit : bool, optional
        JIT-compile compiled criteria (closed forms, the dual Newton solver, the compiled LP
        solver's data kernels) with the C compiler. None (default): when a compiler is found
        and there are at least :data:`JIT_MIN_CASES` cases (the dual Newton solver:
        200,000, its compile takes longer). Without a compiler the CasADi
        virtual machine is used (with a warning if ``jit=True`` was asked for).
    threads : int, optional
        Threads of CasADi's map over the cases of a chunk (default: all cores in-process, one
        per Dask worker).
    scheduler : None, str or distributed.Client, optional
        None or ``"in-process"`` (default); ``"local:N"`` (a LocalCluster of N processes), a
        scheduler address, or a Client. Each chunk runs the same batch path on a worker, so the
        results equal the in-process ones.
    progress : callable, optional
        ``progress(n_done)`` after each chunk.
    outputs : sequence of {"forces", "condylar_loads"}, default ("forces",)
        ``("forces", "condylar_loads")`` also returns the condylar loads of every case.

    Returns
    -------
    forces : pandas.DataFrame, (N, n_muscles), N
        Indexed like ``plans`` (a DataFrame) or 0..N-1. A case that failed has NaN forces.
    condylar_loads : pandas.DataFrame, (N, n_supports * 7)
        Only with ``"condylar_loads"`` in ``outputs``: columns ``(support, field)`` with the
        fields of :data:`~invstat.batch.condylar.CONDYLAR_FIELDS`: the reaction ``Rx, Ry, Rz``
        (N, model frame), the ``compressive`` load along the joint normal (N), the
        ``magnitude`` (N), the ``angle_deg`` to the normal and ``determinate`` (bool: magnitude
        and angle do not depend on an indeterminate split; see :mod:`invstat.condylar`). The
        closed forms (and optimisation criteria without reaction variables) give them from the
        batch's forces with the minimum-norm reactions; criteria whose reactions are decision
        variables from the batch's reaction variables and each case's split (as
        :func:`invstat.solve` reports it); criteria solved case by case, and batches on Dask,
        from each case's own solve.
    diagnostics : BatchDiagnostics
        Only with ``diagnostics=True``.

    Raises
    ------
    PlanError
        Unknown key, wrong shape, non-finite value, a key whose segment or pivot is missing.
    OptionError, UnknownCriterionError, ModelFileError

    Warns
    -----
    InvstatWarning
        Without ``diagnostics``, when cases were rejected (below), naming the first.

    Notes
    -----
    A case for which :func:`invstat.solve` raises (the one geometry-and-mechanism check,
    :func:`invstat.statics.checks.check`): a plan or parameter values that move a muscle
    insertion onto or past its origin or make the statics non-finite
    (:class:`~invstat.errors.PlanError`), or a model the muscles cannot hold
    (:class:`~invstat.errors.MechanismError`), gets a row of NaN forces (and NaN derivatives)
    and, in the diagnostics, status ``"plan_error"`` or ``"mechanism"`` with that error's
    message; the other cases are solved as usual. Every case is screened (for the compiled
    closed forms in the same call as the forces); cases near a limit are checked exactly, so
    batch and one-at-a-time reject exactly the same cases.

    Examples
    --------
    >>> import pandas as pd, invstat
    >>> plans = pd.DataFrame({"dtr": [0.0, 5.0], "drot": [0.0, -2.0]})
    >>> F = invstat.solve_batch("default", "spring", plans)
    >>> float(round(F.loc[0, "superficial_masseter_right"], 1))
    137.1
    """
    outputs = tuple(outputs)
    bad = [o for o in outputs if o not in ("forces", "condylar_loads")]
    if bad or "forces" not in outputs:
        raise OptionError(f"outputs must be ('forces',) or ('forces', 'condylar_loads'), got "
                          f"{outputs!r}")
    m = load_model(model)
    want_loads = "condylar_loads" in outputs
    gen = iter_batches(m, criterion, plans, keys=keys, plan=plan, params=params, pose=pose,
                       options=options, chunk_size=chunk_size, jit=jit, threads=threads,
                       scheduler=scheduler, progress=progress, diagnostics=diagnostics,
                       reactions=want_loads)
    forces, _, diag = collect(gen, tuple(m.muscles), (), diagnostics)
    R = forces.attrs.pop("reactions", None)
    split = forces.attrs.pop("reaction_split", None)
    if not want_loads:
        return (forces, diag) if diagnostics else forces
    eq = equilibrium(m)
    cp = compile_problem(criterion_with_options(criterion, options), eq)
    base = eq.parameter_vector(plan, params, pose)
    names, values, _ = case_table(plans, keys, eq, base)
    chunk = CaseChunk(tuple(eq.index(nm) for nm in names), names, base, values)
    loads = condylar_frame(cp, chunk, forces, R, split)
    return (forces, loads, diag) if diagnostics else (forces, loads)


def jacobian_batch(model: str | Path | Model, criterion: str | Criterion = "spring",
                   plans=None, *, wrt: Sequence[str] | None = None,
                   keys: Sequence[str] | None = None, plan: Mapping[str, float] | None = None,
                   params: Mapping[str, float] | None = None,
                   options: Mapping[str, Any] | None = None, diagnostics: bool = False,
                   chunk_size: int | None = None, jit: bool | None = None,
                   threads: int | None = None, scheduler=None,
                   progress: Callable[[int], None] | None = None,
                   pose: Mapping[str, float] | None = None):
    """Muscle forces and their derivatives for many cases.

    Parameters
    ----------
    wrt : sequence of str, optional
        Plan keys or model-parameter names to differentiate with respect to (default: every
        plan key the model's segments allow, :func:`invstat.supported_plan_keys`).
    others
        As in :func:`solve_batch`.

    Returns
    -------
    forces : pandas.DataFrame, (N, n_muscles), N
    jacobian : pandas.DataFrame, (N, n_muscles * len(wrt))
        Columns are a MultiIndex ``(muscle, wrt)``; values are ``dF_muscle / d wrt`` (N per mm,
        N per degree, or N per unit of the model parameter).
        ``jacobian.to_numpy().reshape(N, n_muscles, len(wrt))`` gives the array.
    diagnostics : BatchDiagnostics
        Only with ``diagnostics=True``.

    Notes
    -----
    Derivatives are decided as for :func:`invstat.sensitivity` (closed form, the criterion's
    ``jacobian`` hook, or implicit differentiation of the KKT conditions on the active set of
    each case's solution, the cases of one active set evaluated together) and equal its
    Jacobian; a one-sided derivative is NaN.
    """
    m = load_model(model)
    if wrt is None:
        wrt = supported_plan_keys(m)
    gen = iter_batches(m, criterion, plans, keys=keys, plan=plan, params=params, pose=pose,
                       options=options, wrt=wrt, chunk_size=chunk_size, jit=jit,
                       threads=threads, scheduler=scheduler, progress=progress,
                       diagnostics=diagnostics)
    forces, jac, diag = collect(gen, tuple(m.muscles), tuple(wrt), diagnostics)
    return (forces, jac, diag) if diagnostics else (forces, jac)




#: Names of invstat 0.1's flat batch module that moved: name -> (module, new name).
_MOVED = {"find_compiler": ("invstat.problem.jit", "find_compiler"),
          "MAP_BLOCK": ("invstat.problem.jit", "MAP_BLOCK"),
          "JIT_FLAGS": ("invstat.problem.jit", "JIT_FLAGS"),
          "IPOPT_WARM_START": ("invstat.problem.backends", "IPOPT_WARM_START"),
          "GEOMETRY_MARGIN": ("invstat.tolerances", "GEOMETRY_SCREEN_MARGIN")}


def __getattr__(name: str):
    """Deprecated aliases of the names that moved out of this module (see :data:`_MOVED`)."""
    if name in _MOVED:
        module, new = _MOVED[name]
        warnings.warn(f"invstat.batch.batch.{name} is deprecated; use {module}.{new}",
                      DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(module), new)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
