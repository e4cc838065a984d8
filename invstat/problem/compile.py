"""``compile_problem(criterion, eq)``: the compiled problem of a criterion on a model, cached
in one place.

The cache is keyed by the model's content (its TOML text) and the criterion (class and
options), so two loads of the same model file share one compiled problem, its backend
structures and its JIT-compiled kernels (``invstat.solve``, batches, Dask workers and
sensitivities alike). It holds at most :data:`CACHE_SIZE` problems (least recently used out
first); :func:`clear_cache` empties it.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import invstat.problem.jit as jit
from invstat.problem.closed_form import CompiledClosedForm
from invstat.problem.compiled import CompiledCriterion, CompiledProblem
from invstat.problem.compiled_optimisation import CompiledOptimisation

__all__ = ["CACHE_SIZE", "clear_cache", "compile_problem", "criterion_key"]

#: Compiled problems kept (least recently used out first).
CACHE_SIZE = 64

_CACHE: OrderedDict[tuple, CompiledProblem] = OrderedDict()
_LOCK = threading.RLock()
_MODEL_KEYS: dict[int, tuple[object, str]] = {}


def _model_key(model) -> str:
    """A content hash of the model (cached per model object)."""
    hit = _MODEL_KEYS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    key = hashlib.sha1(model.to_toml().encode()).hexdigest()
    if len(_MODEL_KEYS) > 4 * CACHE_SIZE:
        _MODEL_KEYS.clear()
    _MODEL_KEYS[id(model)] = (model, key)
    return key


def criterion_key(criterion) -> tuple:
    """What identifies a criterion instance: its class, name and options."""
    cls = type(criterion)
    return (cls.__module__, cls.__qualname__, criterion.name,
            repr(sorted(criterion.params.items(), key=lambda kv: kv[0])))


def compile_problem(criterion, eq) -> CompiledProblem:
    """The compiled problem of ``criterion`` on ``eq`` (built once, cached; see the module
    docstring).

    Parameters
    ----------
    criterion : invstat.Criterion
    eq : invstat.statics.Equilibrium

    Returns
    -------
    CompiledProblem
        A :class:`~invstat.problem.closed_form.CompiledClosedForm` when the criterion has a
        closed form (``forces_expression``), a :class:`~invstat.problem.
        compiled_optimisation.CompiledOptimisation` when it has a formulation
        (``formulate``), else a :class:`~invstat.problem.compiled.CompiledCriterion`.

    Raises
    ------
    OptionError, ModelFileError
        From the criterion's hooks (e.g. a missing stiffness, a backend that cannot take the
        problem).
    """
    key = (_model_key(eq.model), *criterion_key(criterion))
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    problem = _build(criterion, eq)
    with _LOCK:
        _CACHE[key] = problem
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return problem


def _build(criterion, eq) -> CompiledProblem:
    forces = criterion.forces_expression(eq)
    if forces is not None:
        return CompiledClosedForm(criterion, eq, forces)
    form = criterion.formulate(eq)
    if form is not None:
        return CompiledOptimisation(criterion, eq, form)
    return CompiledCriterion(criterion, eq)


def clear_cache() -> None:
    """Forget every compiled problem (their JIT libraries are removed with them)."""
    with _LOCK:
        _CACHE.clear()
        _MODEL_KEYS.clear()


jit.on_exit(clear_cache)
