"""Model parameters: their dotted names, units and the one check of their values.

Every numeric field of a model is a *parameter* with a dotted name::

    segments.<name>.pivot.x | .y | .z                      mm
    supports.<name>.point.x | .y | .z                      mm
    muscles.<name>.origin.x | .y | .z                      mm
    muscles.<name>.insertion.x | .y | .z                   mm
    muscles.<name>.pcsa                                    cm^2, > 0
    muscles.<name>.length                                  mm, > 0
    muscles.<name>.stiffness                               N/mm, > 0
    muscles.<name>.max_stress                              N/cm^2, > 0
    muscles.<name>.optimal_length                          mm, > 0 (where given)
    muscles.<name>.tendon_ratio                            1, >= 0 and < 1 (with optimal_length)
    loads.<name>.point.x | .y | .z                         mm
    loads.<name>.direction.x | .y | .z                     1 (normalised; not all zero)
    loads.<name>.magnitude                                 N, >= 0

Every value is a finite number of magnitude at most ``tolerances.MAX_ABS_NUMBER`` (1e9: any
larger number overflows the statics long before it could be a real length or force). The same
rules (:data:`RULES`) check a value wherever it comes from: the model file
(:func:`invstat.model_from_dict`), ``params=`` of :func:`invstat.solve` and every other verb
(:meth:`invstat.statics.Equilibrium.parameter_vector`), ``--param`` and ``--set`` on the
command line, ``--grid`` axes of ``invstat sweep`` and the columns of a batch's case table
(:func:`check_parameter_values`, vectorised over the cases). ``invstat params MODEL`` lists
every name with its unit and value.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from invstat import tolerances as tol
from invstat.errors import PlanError

__all__ = [
    "NUMBER",
    "RULES",
    "SCALAR_FIELDS",
    "TABLES",
    "VECTOR_FIELDS",
    "ParameterName",
    "ValueRule",
    "check_parameter",
    "check_parameter_values",
    "check_parameters",
    "parameter_rule",
    "parameter_unit",
    "parse_parameter_name",
    "zero_directions",
]

#: The model tables whose entries have parameters, in parameter-vector order.
TABLES = ("segments", "supports", "muscles", "loads")
#: 3-vector fields of each table (parameters ``TABLE.NAME.FIELD.x|y|z``).
VECTOR_FIELDS: dict[str, tuple[str, ...]] = {
    "segments": ("pivot",), "supports": ("point",), "muscles": ("origin", "insertion"),
    "loads": ("point", "direction")}
#: Scalar fields of each table (parameters ``TABLE.NAME.FIELD``).
SCALAR_FIELDS: dict[str, tuple[str, ...]] = {
    "segments": (), "supports": (), "muscles": ("pcsa", "length", "stiffness", "max_stress",
                                                "optimal_length", "tendon_ratio"),
    "loads": ("magnitude",)}
AXES = ("x", "y", "z")


def _short(v: Any) -> str:
    """A huge number as a short literal (``1e+300``; an integer of 400 digits as ``~1e+400``)."""
    if isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_)):
        n = int(v)
        digits = len(str(abs(n)))
        return repr(n) if digits <= 15 else f"~1e+{digits - 1}" if n > 0 else f"~-1e+{digits - 1}"
    try:
        return f"{float(v):.6g}"
    except (TypeError, ValueError, OverflowError):
        return repr(v)


@dataclass(frozen=True)
class Violation:
    """What is wrong with one value (see :class:`ValueRule`)."""

    kind: str  # "type", "nonfinite", "large", "bound"
    value: Any
    rule: ValueRule

    def must(self, subject: str) -> str:
        """``"<subject> must be ..., got ..."`` (overrides, plans, batch columns)."""
        return self._render(0, subject=subject)

    def expected(self, typename: str = "") -> str:
        """``"expected <what is allowed>, got ..."`` (the model-file messages; the file,
        table and key are the error's)."""
        return self._render(1, typename=typename or type(self.value).__name__)

    def _render(self, style: int, **fields: str) -> str:
        r = self.rule
        shown_unit = r.unit if r.unit not in ("", "1") else ""
        return _MESSAGES[self.kind][style].format(
            v=self.value, short=_short(self.value), expect=r.expect, bound=r.bound,
            unit=f" {shown_unit}" if shown_unit else "",
            paren_unit=f" ({shown_unit})" if shown_unit else "",
            limit=f"{tol.MAX_ABS_NUMBER:.0e}", **fields)


#: The message of each kind of violation: (override style, model-file style).
_MESSAGES = {
    "type": ("{subject} must be a number{paren_unit}, got {v!r}",
             "expected {expect}, got {typename}"),
    "nonfinite": ("{subject} must be finite, got {v!r}",
                  "expected {expect}, got non-finite number {v!r}"),
    "large": ("{subject} is implausibly large ({short}{unit}; at most {limit} in magnitude)",
              "expected {expect}, got {short}, implausibly large (more than {limit} in "
              "magnitude; lengths are mm, forces N)"),
    "bound": ("{subject} must be {bound}, got {v!r}{unit}", "expected {expect}, got {v!r}"),
}


@dataclass(frozen=True)
class ValueRule:
    """What one kind of parameter value must be: a finite number, at most
    ``tolerances.MAX_ABS_NUMBER`` in magnitude, and above a lower bound if it has one.

    Attributes
    ----------
    unit : str
        ``"mm"``, ``"cm^2"``, ``"N/mm"``, ``"N/cm^2"``, ``"N"`` or ``"1"``.
    lower : float or None
        The lower bound, if any.
    strict : bool
        True: ``value > lower``; False: ``value >= lower``.
    upper : float or None
        An upper bound, if any (always strict: ``value < upper``).
    """

    unit: str
    lower: float | None = None
    strict: bool = False
    upper: float | None = None

    @property
    def bound(self) -> str:
        """``"> 0"``, ``">= 0"``, ``">= 0 and < 1"`` or ``"finite"``."""
        if self.lower is None:
            return "finite"
        high = "" if self.upper is None else f" and < {self.upper:g}"
        return f"{'>' if self.strict else '>='} {self.lower:g}{high}"

    @property
    def expect(self) -> str:
        """What is allowed, as the model-file messages say it (``"a finite number > 0"``)."""
        return "a finite number" + ("" if self.lower is None else f" {self.bound}")

    def violation(self, value: Any) -> Violation | None:
        """The problem with one value (any Python or numpy number), or None."""
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            return Violation("type", value, self)
        try:
            x = float(value)
        except OverflowError:  # an integer beyond any float (TOML allows 10**400)
            return Violation("large", value, self)
        bad = self.first_violation(np.array([x]))
        return None if bad is None else Violation(bad[1], value, self)

    def first_violation(self, values: np.ndarray) -> tuple[int, str] | None:
        """``(index, kind)`` of the first bad entry of a float array, or None (vectorised)."""
        x = np.asarray(values, float)
        with np.errstate(invalid="ignore"):
            nonfinite = ~np.isfinite(x)
            large = np.abs(x) > tol.MAX_ABS_NUMBER
            if self.lower is None:
                low = np.zeros(x.shape, bool)
            else:
                low = (x <= self.lower) if self.strict else (x < self.lower)
            if self.upper is not None:
                low = low | (x >= self.upper)
        bad = nonfinite | large | low
        if not bad.any():
            return None
        i = int(np.argmax(bad))
        return i, ("nonfinite" if nonfinite[i] else "large" if large[i] else "bound")


#: A coordinate, mm.
COORDINATE = ValueRule("mm")
#: Any other number (a plan value, a frame or support direction): finite, at most
#: ``tolerances.MAX_ABS_NUMBER`` in magnitude.
NUMBER = ValueRule("")
#: The rule of each field.
RULES: dict[str, ValueRule] = {
    "pivot": COORDINATE, "point": COORDINATE, "origin": COORDINATE, "insertion": COORDINATE,
    "direction": ValueRule("1"),
    "pcsa": ValueRule("cm^2", 0.0, strict=True),
    "length": ValueRule("mm", 0.0, strict=True),
    "stiffness": ValueRule("N/mm", 0.0, strict=True),
    "max_stress": ValueRule("N/cm^2", 0.0, strict=True),
    "magnitude": ValueRule("N", 0.0),
    "optimal_length": ValueRule("mm", 0.0, strict=True),
    "tendon_ratio": ValueRule("1", 0.0, upper=1.0),
}


class ParameterName(NamedTuple):
    """The parts of a dotted parameter name (``axis`` is None for a scalar field)."""

    table: str
    entity: str
    field: str
    axis: str | None = None

    def __str__(self) -> str:
        return ".".join(p for p in self if p is not None)


def parse_parameter_name(name: str) -> ParameterName | None:
    """The parts of a well-formed model-parameter name, or None (the entity is not checked
    against a model).

    Examples
    --------
    >>> parse_parameter_name("loads.bite.direction.z")
    ParameterName(table='loads', entity='bite', field='direction', axis='z')
    >>> parse_parameter_name("muscles.m.pcsa").field, parse_parameter_name("dtr")
    ('pcsa', None)
    """
    parts = str(name).split(".")
    if len(parts) == 4 and parts[0] in VECTOR_FIELDS and parts[2] in VECTOR_FIELDS[parts[0]] \
            and parts[3] in AXES:
        return ParameterName(*parts)
    if len(parts) == 3 and parts[0] in SCALAR_FIELDS and parts[2] in SCALAR_FIELDS[parts[0]]:
        return ParameterName(parts[0], parts[1], parts[2])
    return None


def parameter_rule(name: str) -> ValueRule:
    """The rule of a model-parameter name (:data:`NUMBER` for any other name)."""
    parsed = parse_parameter_name(name)
    return NUMBER if parsed is None else RULES[parsed.field]


def parameter_unit(name: str) -> str:
    """Unit of a dotted model-parameter name (``"1"`` for an unknown one).

    Examples
    --------
    >>> parameter_unit("muscles.a.stiffness"), parameter_unit("loads.b.direction.x")
    ('N/mm', '1')
    """
    parsed = parse_parameter_name(name)
    return "1" if parsed is None else RULES[parsed.field].unit


def check_parameter(name: str, value: Any, *, subject: str | None = None) -> float:
    """One parameter value as a float, checked by its rule.

    Parameters
    ----------
    name : str
        A dotted parameter name (its last field selects the rule).
    value : number
        Python or numpy; booleans and strings are refused.
    subject : str, optional
        How the message names the value (default ``"parameter '<name>'"``).

    Raises
    ------
    PlanError
        ``"parameter 'muscles.a.pcsa' must be > 0, got -2.0 cm^2"`` and the like.
    """
    bad = parameter_rule(name).violation(value)
    if bad is not None:
        raise PlanError(bad.must(subject or f"parameter {name!r}"))
    return float(value)


def check_parameters(values: Mapping[str, Any],
                     base: Mapping[str, float] | None = None) -> dict[str, float]:
    """Check parameter overrides (``params=``, ``--param``) as one row.

    Parameters
    ----------
    values : mapping of parameter name to number
    base : mapping of str to float, optional
        The other parameters' values (completes the load directions, see
        :func:`check_parameter_values`).

    Returns
    -------
    dict of str to float

    Raises
    ------
    PlanError
        For a value that is not a number or breaks its rule, naming the parameter.
    """
    out = {}
    for name, value in values.items():
        bad = parameter_rule(name).violation(value)
        if bad is not None:
            raise PlanError(bad.must(f"parameter {name!r}"))
        out[name] = float(value)
    check_parameter_values(list(out), np.fromiter(out.values(), float, len(out)), base,
                           rows=None)
    return out


def zero_directions(D: np.ndarray) -> np.ndarray:
    """(N,) bool: which rows of an (N, 3) array are too short to be a direction
    (``tolerances.ZERO_DIRECTION``)."""
    return np.linalg.norm(np.atleast_2d(np.asarray(D, float)), axis=1) < tol.ZERO_DIRECTION


def _directions(names: Sequence[str]) -> Iterator[tuple[str, list[int | None]]]:
    """``(loads.NAME.direction, [column of x, y, z or None])`` for each load direction of
    which at least one component is a column."""
    found: dict[str, list[int | None]] = {}
    for j, name in enumerate(names):
        parsed = parse_parameter_name(name)
        if parsed is not None and parsed.field == "direction":
            cols = found.setdefault(f"loads.{parsed.entity}.direction", [None, None, None])
            cols[AXES.index(parsed.axis or "x")] = j
    yield from found.items()


def check_parameter_values(names: Sequence[str], values: np.ndarray,
                           base: Mapping[str, float] | None = None, *,
                           rows: str | None = "case", offset: int = 0,
                           directions: bool = True, where: str = "") -> None:
    """Check columns of parameter values at once (one rule per column, vectorised).

    Parameters
    ----------
    names : sequence of str, length k
        Model-parameter names (plan keys and other names get the plain finite-number rule).
    values : (N, k) or (k,) float
        One row per case.
    base : mapping of str to float, optional
        The values of parameters that are not columns (for the load directions: a direction
        none of whose components is a column is not checked; one with some is completed from
        ``base``).
    rows : str or None, default "case"
        How a row is named in the message (``"case 3: ..."``); None for a single row.
    offset : int, default 0
        Number of the first row (when ``values`` is one chunk of a longer table).
    directions : bool, default True
        Also check that no load direction is zero (False: the columns alone, e.g. one axis of
        a grid whose other axes complete the direction).
    where : str, optional
        Appended to the message (e.g. ``" (5 cases)"``).

    Raises
    ------
    PlanError
        Naming the first bad case (row), the column and the rule, e.g.
        ``"case 1: parameter 'loads.bite.direction.x' is implausibly large (1e+300; at most
        1e+09 in magnitude)"``.
    """
    X = np.asarray(values, float)
    if X.ndim == 1:
        X = X[None, :]
    if X.shape[1] != len(names):
        raise ValueError(f"values has {X.shape[1]} columns for {len(names)} names")
    if X.shape[0] == 0:
        return
    first: tuple[int, int, str] | None = None  # (row, column, kind)
    for j, name in enumerate(names):
        bad = parameter_rule(name).first_violation(X[:, j])
        if bad is not None and (first is None or bad[0] < first[0]):
            first = (bad[0], j, bad[1])
    if first is not None:
        i, j, kind = first
        prefix = f"{rows} {offset + i}: " if rows else ""
        n_bad = int(sum(parameter_rule(nm).first_violation(X[i:i + 1, c]) is not None
                        for c, nm in enumerate(names)))
        also = f" (and {n_bad - 1} more value(s) of this {rows})" if rows and n_bad > 1 else ""
        raise PlanError(Violation(kind, float(X[i, j]), parameter_rule(names[j])).must(
            f"{prefix}parameter {names[j]!r}") + also + where)
    for direction, cols in (_directions(names) if directions else ()):
        D = np.empty((X.shape[0], 3))
        for a, c in enumerate(cols):
            if c is not None:
                D[:, a] = X[:, c]
            else:
                D[:, a] = float((base or {}).get(f"{direction}.{AXES[a]}", 0.0))
        zero = zero_directions(D)
        if zero.any():
            i = int(np.argmax(zero))
            prefix = f"{rows} {offset + i}: " if rows else ""
            raise PlanError(f"{prefix}the load direction {direction} = "
                            f"({', '.join(f'{v:g}' for v in D[i])}) has zero length; give a "
                            f"non-zero vector{where}")

