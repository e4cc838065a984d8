"""The cases of a batch: the case table (names, values, row labels) and its chunks."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from invstat.errors import PlanError
from invstat.model.parameters import check_parameter_values
from invstat.statics.equilibrium import Equilibrium
from invstat.statics.plan import PLAN_KEYS
from invstat.statics.pose import POSE_KEYS, validate_pose

__all__ = ["CaseSet", "case_table", "checked_chunks", "chunks_of"]


@dataclass(frozen=True)
class CaseSet:
    """The cases of a batch: the names of the varied entries of ``p`` and a base vector.

    Attributes
    ----------
    names : tuple of str
        Plan keys and/or model-parameter names, one per column of the case table.
    base : (n_p,) float
        Parameter vector every case starts from (``plan=``/``params=`` applied).
    values : (N, len(names)) float or None
        The case table (None for lazily generated cases such as a grid).
    index : pandas.Index or None
        Row labels of the output (the input DataFrame's index).
    """

    names: tuple[str, ...]
    base: np.ndarray
    values: np.ndarray | None
    index: Any = None

    @property
    def n_cases(self) -> int:
        return 0 if self.values is None else int(self.values.shape[0])


def case_table(plans, keys: Sequence[str] | None, eq: Equilibrium,
               base: np.ndarray) -> tuple[tuple[str, ...], np.ndarray, Any]:
    """The case table of a batch: ``(names, (N, k) float array, index)`` from a DataFrame, an
    array with ``keys`` or a list of plan mappings.

    Every check of the values of a batch's cases is here (one function, so a check added here
    applies to every batch entry point): known names, plan keys the model can apply
    (:func:`invstat.statics.plan.check_plan_keys`; a key whose segment or pivot the model
    lacks may still be given as all zeros, as for one plan), numbers (no booleans), finite
    values, and the model file's rules for each value
    (:func:`invstat.model.parameters.check_parameter_values`).

    Raises
    ------
    PlanError
        Naming the case and the column.
    """
    import pandas as pd

    index = None
    if isinstance(plans, pd.DataFrame):
        if keys is not None:
            raise PlanError("keys= is only for array plans; a DataFrame's columns are its keys")
        names = tuple(str(c) for c in plans.columns)
        for c in plans.columns:
            col = plans[c]
            if pd.api.types.is_bool_dtype(col.dtype) or (
                    col.dtype == object and any(isinstance(v, (bool, np.bool_)) for v in col)):
                raise PlanError(f"plan column {str(c)!r} holds booleans (true/false); every "
                                "column must hold numbers (mm, deg or the parameter's unit)")
        try:
            values = plans.to_numpy(dtype=float, copy=True)
        except (TypeError, ValueError) as exc:
            raise PlanError(f"every column of the plans DataFrame must be numeric ({exc})") \
                from None
        index = plans.index
    elif isinstance(plans, Mapping):
        raise PlanError("plans must be many cases: a DataFrame (columns = plan keys), an (N, k) "
                        "array with keys=, or a list of plan mappings; for one plan use "
                        "invstat.solve(model, criterion, plan=...)")
    elif (isinstance(plans, Sequence) and not isinstance(plans, (str, bytes))
          and plans and all(isinstance(r, Mapping) for r in plans)):
        if keys is not None:
            raise PlanError("keys= is only for array plans; the mappings name their keys")
        names = tuple(dict.fromkeys(k for r in plans for k in r))
        values = np.empty((len(plans), len(names)))
        for j, name in enumerate(names):
            default = base[eq.index(name)]
            for i, r in enumerate(plans):
                v = r.get(name, default)
                if isinstance(v, bool) or not isinstance(v, (int, float, np.integer,
                                                             np.floating)):
                    raise PlanError(f"case {i}: {name!r} must be a number, got {v!r}")
                values[i, j] = float(v)
    else:
        if np.asarray(plans).dtype == bool:
            raise PlanError("array plans hold booleans; every entry must be a number")
        try:
            values = np.array(plans, dtype=float, copy=True)
        except (TypeError, ValueError) as exc:
            raise PlanError(f"plans must be a DataFrame, an (N, k) numeric array with keys= or "
                            f"a list of plan mappings ({exc})") from None
        if keys is None:
            raise PlanError("array plans need keys=[...] naming each column (plan keys such as "
                            f"{', '.join(PLAN_KEYS[:3])}, ... or model-parameter names)")
        names = tuple(str(k) for k in keys)
        if values.ndim == 1 and len(names) == 1:
            values = values[:, None]
        if values.ndim != 2 or values.shape[1] != len(names):
            raise PlanError(f"array plans must have shape (N, {len(names)}) for keys "
                            f"{list(names)}, got {values.shape}")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise PlanError(f"plan column(s) {dup} appear more than once")
    # unknown names, missing segments/pivots -> PlanError; as for one plan, a plan key whose
    # segment or pivot the model lacks may still be given as all zeros
    for nm in names:
        eq.index(nm)
    eq.validate_params([nm for j, nm in enumerate(names)
                        if (nm not in PLAN_KEYS and nm not in POSE_KEYS)
                        or np.any(values[:, j] != 0.0)])
    bad = ~np.isfinite(values)
    if bad.any():
        i, j = map(int, np.argwhere(bad)[0])
        raise PlanError(f"case {i}: {names[j]!r} is {float(values[i, j])}; every value must "
                        f"be finite ({int(bad.sum())} non-finite value(s) in the plans)")
    check_parameter_values(names, values, dict(zip(eq.p_names, base, strict=True)))
    if "gape" in names:
        gape = values[:, names.index("gape")]
        wrong = np.flatnonzero((gape < 0.0) | (gape > eq.pose_geometry.max_gape))
        if wrong.size:
            validate_pose({"gape": float(gape[wrong[0]])}, eq.model)  # raises, naming it
    return names, values, index


def chunks_of(values: np.ndarray, size: int) -> Iterator[np.ndarray]:
    """The rows of ``values`` in chunks of ``size``."""
    for start in range(0, values.shape[0], size):
        yield values[start:start + size]


def checked_chunks(chunks: Iterable[np.ndarray], names) -> Iterator[np.ndarray]:
    """Chunks of cases given directly (``iter_batches(chunks=...)``), shape and values checked.

    Raises
    ------
    PlanError
        A chunk of the wrong shape or with a non-finite value.
    """
    for X in chunks:
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != len(names):
            raise PlanError(f"a chunk of cases must have shape (c, {len(names)}), got {X.shape}")
        if not np.isfinite(X).all():
            raise PlanError("every case value must be finite")
        yield X
