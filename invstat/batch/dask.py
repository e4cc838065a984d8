"""Batches on a Dask cluster: the job a worker runs, the client, results in case order.

Cases are cut into chunks; each chunk is one task running exactly the in-process batch path
(:func:`invstat.batch.runner.solve_chunk`) on a worker. The model travels as its TOML text; the
compiled problem is cached per worker process (:func:`invstat.problem.compile_problem`).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from invstat.batch.runner import solve_chunk
from invstat.errors import OptionError
from invstat.model.model import model_from_toml
from invstat.problem.cases import CaseChunk
from invstat.problem.compile import compile_problem
from invstat.problem.compiled import CompiledProblem
from invstat.problem.criterion import Criterion
from invstat.statics.equilibrium import equilibrium

__all__ = ["MAX_LOCAL_WORKERS", "Job", "client_for", "close_owned", "dask_results",
           "local_client", "max_local_workers", "run_job_chunk"]


@dataclass(frozen=True)
class Job:
    """Everything a worker needs to solve chunks (picklable: the model travels as TOML)."""

    model_toml: str
    model_name: str
    criterion: Criterion  # the instance (pickled: plug-ins registered in-session work too)
    names: tuple[str, ...]
    base: np.ndarray
    wrt: tuple[str, ...]
    jit: bool
    threads: int
    diagnostics: bool = True

    def problem(self) -> CompiledProblem:
        """The compiled problem on this worker (the model is parsed once per process)."""
        key = hashlib.sha1(self.model_toml.encode()).hexdigest()
        model = _MODELS.get(key)
        if model is None:
            model = model_from_toml(self.model_toml, file=self.model_name or "<dask job>")
            if len(_MODELS) > 16:
                _MODELS.clear()
            _MODELS[key] = model
        return compile_problem(self.criterion, equilibrium(model))


_MODELS: dict[str, Any] = {}


def run_job_chunk(job: Job, X: np.ndarray) -> dict[str, Any]:
    """Dask task: one chunk through the batch path."""
    cp = job.problem()
    chunk = CaseChunk(tuple(cp.eq.index(nm) for nm in job.names), job.names, job.base, X)
    return solve_chunk(cp, chunk, job.wrt, job.jit, job.threads, job.diagnostics)


def dask_results(client, job: Job, chunks: Iterator[np.ndarray]) -> Iterator[dict]:
    """Submit chunks to Dask with bounded look-ahead; yield results in order."""
    n_workers = max(len(client.scheduler_info().get("workers", {})), 1)
    ahead = 2 * n_workers
    job_f = client.scatter(job, broadcast=True)
    pending: deque = deque()
    for X in chunks:
        pending.append((client.submit(run_job_chunk, job_f, X, pure=False), X))
        if len(pending) >= ahead:
            fut, Xd = pending.popleft()
            yield fut.result() | {"cases": Xd}
    while pending:
        fut, Xd = pending.popleft()
        yield fut.result() | {"cases": Xd}


def client_for(scheduler):
    """(client or None, whether we own it) for ``scheduler``.

    None, ``"in-process"`` or ``"none"``: no Dask. ``"local:N"``: a new LocalCluster of N worker
    processes with one thread each (closed after the run). An address (``tcp://host:8786``): a
    client of that scheduler. A ``distributed.Client``: used as is.
    """
    if scheduler is None or (isinstance(scheduler, str)
                             and scheduler.strip().lower() in ("", "in-process", "none")):
        return None, False
    try:
        import distributed
    except ImportError:  # pragma: no cover - depends on the environment
        raise OptionError("scheduler= needs Dask: pip install 'invstat[dask]'") from None
    if isinstance(scheduler, distributed.Client):
        return scheduler, False
    if not isinstance(scheduler, str):
        raise OptionError(f"scheduler must be None, 'in-process', 'local:N', a scheduler "
                          f"address or a distributed.Client, got {scheduler!r}")
    text = scheduler.strip()
    if text.lower().startswith("local"):
        _, _, count = text.partition(":")
        limit = max_local_workers()
        try:
            n = int(count) if count else (os.cpu_count() or 1)
        except ValueError:
            n = 0
        if not 1 <= n <= limit or text.lower().partition(":")[0] != "local":
            raise OptionError(f"scheduler {scheduler!r}: expected local:N with N a whole number "
                              f"of worker processes from 1 to {limit} (4 per core, at most "
                              f"{MAX_LOCAL_WORKERS})")
        return local_client(distributed, n), True
    host, _, port = text.split("://", 1)[-1].rpartition(":")
    if not host or not port.isdigit():
        raise OptionError(f"scheduler {scheduler!r}: expected 'local:N', 'in-process' or a Dask "
                          "scheduler address such as tcp://HOST:PORT")
    try:
        return distributed.Client(text, timeout="10s"), True
    except (OSError, ValueError, TypeError) as exc:
        raise OptionError(f"cannot use the Dask scheduler at {text!r} ({exc}); give "
                          "tcp://HOST:PORT of a running `dask scheduler`, or use "
                          "--scheduler local:N") from None


#: Largest N of ``scheduler="local:N"`` (also at most 4 worker processes per core).
MAX_LOCAL_WORKERS = 64


def max_local_workers() -> int:
    """Largest N of ``scheduler="local:N"`` on this machine: 4 per core, at most
    :data:`MAX_LOCAL_WORKERS`."""
    return min(MAX_LOCAL_WORKERS, 4 * (os.cpu_count() or 1))


def local_client(distributed, n: int):
    """A Client of a new LocalCluster of ``n`` one-thread worker processes, private to this
    machine: scheduler and workers listen on 127.0.0.1, no dashboard, and every scratch file
    (Dask's ``dask-scratch-space``, the workers' JIT builds) in one temporary folder that is
    removed when the client closes (``client.close()``; see :func:`close_owned`)."""
    import dask

    scratch = tempfile.mkdtemp(prefix="invstat-dask-")
    try:
        # the scheduler's scratch folder and its HTTP server: no routes (no dashboard, no
        # metrics), on a free port of 127.0.0.1 (Dask always opens one, default :8787)
        with dask.config.set({"temporary-directory": scratch,
                              "distributed.scheduler.http.routes": []}):
            cluster = distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, local_directory=scratch,
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                env={"INVSTAT_SCRATCH": scratch})
            client = distributed.Client(cluster)
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    client._invstat_scratch = scratch
    return client


def close_owned(client) -> None:
    """Close a client this module started, its LocalCluster and its scratch folder."""
    cluster = getattr(client, "cluster", None)
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    finally:
        scratch = getattr(client, "_invstat_scratch", None)
        if scratch:
            shutil.rmtree(scratch, ignore_errors=True)
