"""Small shared helpers for immutable results: read-only arrays, JSON numbers and the
(immutable, shared) column indexes of result tables."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["frozen_array", "json_number", "product_index"]


def frozen_array(a: Any) -> Any:
    """A read-only float copy of ``a`` (``None`` stays ``None``)."""
    if a is None:
        return None
    arr = np.array(a, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr


def json_number(x: Any) -> float | None:
    """``float(x)``, or ``None`` (JSON ``null``) when it is not finite."""
    x = float(x)
    return x if math.isfinite(x) else None


def product_index(levels: Sequence[Sequence[Any]], names: Sequence[str]) -> Any:
    """``pandas.MultiIndex.from_product(levels, names=names)``, built once per distinct
    arguments (building one takes about a millisecond, longer than filling a table of a
    thousand cases); each call returns a shallow copy (10 us), so renaming the levels of one
    table's index leaves the others alone."""
    return _product_index(tuple(tuple(lv) for lv in levels), tuple(names)).copy()


@functools.lru_cache(maxsize=256)
def _product_index(levels: tuple[tuple[Any, ...], ...], names: tuple[str, ...]) -> Any:
    import pandas as pd

    return pd.MultiIndex.from_product([list(lv) for lv in levels], names=list(names))
