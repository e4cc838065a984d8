"""The one immutable result of a solve.

Like ``scipy.optimize.OptimizeResult`` but frozen: a solve returns a new :class:`Result` and never
stores it on the model or criterion.
"""

from __future__ import annotations

import importlib
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from invstat import tolerances as tol
from invstat.condylar import CondylarLoads
from invstat.status import STATUSES, has_solution

__all__ = ["STATUSES", "Result", "TieBreak", "force_limit_warnings"]


@dataclass(frozen=True)
class TieBreak:
    """Outcome of the tie-break stage of a possibly non-unique optimum.

    Attributes
    ----------
    rule : str
        ``"min_norm"``: the minimum-norm forces among the optimal ones.
    solver : str
        The backend of the second stage (``"clarabel"``).
    applied : bool
        True when the second stage's point is the one reported (always where the optimum is
        non-unique; where it is unique the first stage may be kept, being more accurate).
    force_ranges : mapping of muscle to (low, high), N
        The range of each muscle force over the optimal set (empty where not computed, e.g. in
        a batch).
    """

    rule: str
    solver: str
    applied: bool
    force_ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "force_ranges", MappingProxyType(
            {k: (float(a), float(b)) for k, (a, b) in dict(self.force_ranges).items()}))

    def describe(self) -> str:
        """One line, e.g. ``"min_norm (second stage and range LPs: clarabel)"``."""
        what = "second stage and range LPs" if self.force_ranges else "second stage"
        return f"{self.rule} ({what}: {self.solver})"


def _frozen(a) -> np.ndarray:
    arr = np.array(a, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Result:
    """Muscle forces, reactions and diagnostics of one solve.

    Attributes
    ----------
    criterion : str
        Registered name of the criterion.
    status : str
        One of :data:`STATUSES`.
    message : str
        Human-readable account of the status (which limit binds, what failed).
    x : (n,) float, N
        Muscle tensions in the model's muscle order (read-only array).
    muscle_names : tuple of str
    reactions : (n_supports, 3) float, N, model frame
        Force each support exerts on the mandible (minimum-norm split where indeterminate).
    support_names : tuple of str
    load_vectors : (n_loads, 3) float, N, model frame
        Each load after the plan (the bite turns with the distal segment).
    load_names : tuple of str
    fun : float
        Objective value (NaN for closed-form criteria without one).
    nit : int
        Solver iterations (0 for closed forms).
    solver : str
        ``"closed_form"``, ``"clarabel"``, ``"ipopt"``, ...
    solve_time : float, s
    residual : float
        ``|A_F F + A_R r + w|`` relative to the total load (max(load, 1 N)).
    kkt_residual : float
        Optimality residual reported by or recomputed for the solver (NaN if not applicable).
    nonunique : bool
        True where the optimum in F is not unique and a documented tie-break chose this one.
    indeterminate : str or None
        Which reaction components are statically indeterminate (rigid model), if any.
    warnings : tuple of str
    plan : mapping of str to float
        The plan solved (every key, zeros included).
    variables : mapping of str to float
        The decision variables of an optimisation criterion by name (``F[muscle]``,
        ``r[support][i]``, auxiliary variables such as an epigraph ``t``), in the order of its
        formulation; empty for closed forms.
    multipliers : mapping of str to (d,) float
        Lagrange multipliers of an optimisation criterion by constraint block (block keys of
        the formulation, e.g. ``"equilibrium"``, ``"tension"``, ``"upper_bounds"``,
        ``"friction:condyle_right"``), with ``grad f = sum_b J_b^T y_b``: nonnegative for
        inequality rows, in the dual cone for second-order cones; empty for closed forms.
    tie_break : TieBreak or None
        The tie-break stage's outcome where it ran (the optimum may not be unique in F).
    pose : mapping of str to float
        The jaw pose solved (every pose key, zeros included; empty for results built without
        one).
    info : mapping
        Criterion-specific extras (e.g. the spring's rigid displacement, an optimisation
        criterion's objective class and the backend's native status).
    condylar_loads : CondylarLoads or None
        The load on every joint (:mod:`invstat.condylar`: the reaction, its compressive
        component along the joint normal, magnitude, angle to the normal, determinacy); None
        when the solve gave no reactions.
    """

    criterion: str
    status: str
    message: str
    x: np.ndarray
    muscle_names: tuple[str, ...]
    reactions: np.ndarray
    support_names: tuple[str, ...]
    load_vectors: np.ndarray
    load_names: tuple[str, ...]
    fun: float = math.nan
    nit: int = 0
    solver: str = ""
    solve_time: float = 0.0
    residual: float = math.nan
    kkt_residual: float = math.nan
    nonunique: bool = False
    indeterminate: str | None = None
    warnings: tuple[str, ...] = ()
    plan: Mapping[str, float] = field(default_factory=dict)
    variables: Mapping[str, float] = field(default_factory=dict)
    multipliers: Mapping[str, np.ndarray] = field(default_factory=dict)
    tie_break: TieBreak | None = None
    info: Mapping[str, Any] = field(default_factory=dict)
    pose: Mapping[str, float] = field(default_factory=dict)
    condylar_loads: CondylarLoads | None = None

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        object.__setattr__(self, "x", _frozen(self.x))
        object.__setattr__(self, "reactions", _frozen(self.reactions).reshape(-1, 3))
        object.__setattr__(self, "load_vectors", _frozen(self.load_vectors).reshape(-1, 3))
        object.__setattr__(self, "plan", MappingProxyType(dict(self.plan)))
        object.__setattr__(self, "pose", MappingProxyType(dict(self.pose)))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))
        object.__setattr__(self, "variables", MappingProxyType(
            {str(k): float(v) for k, v in dict(self.variables).items()}))
        object.__setattr__(self, "multipliers", MappingProxyType(
            {str(k): _frozen(v).ravel() for k, v in dict(self.multipliers).items()}))
        object.__setattr__(self, "warnings", tuple(self.warnings))

    @property
    def decision_vector(self) -> np.ndarray:
        """(nx,) float: :attr:`variables` as a vector (formulation order; empty for closed
        forms)."""
        return np.fromiter(self.variables.values(), float, len(self.variables))

    @property
    def has_solution(self) -> bool:
        """True when the status comes with forces (``optimal`` or ``optimal_inaccurate``)."""
        return has_solution(self.status)

    @property
    def success(self) -> bool:
        """True when ``status == "optimal"``."""
        return self.status == "optimal"

    @property
    def forces(self) -> np.ndarray:
        """Alias of :attr:`x`: (n,) muscle tensions, N."""
        return self.x

    @property
    def muscle_forces(self) -> dict[str, float]:
        """``{muscle: tension N}``."""
        return {n: float(f) for n, f in zip(self.muscle_names, self.x, strict=True)}

    @property
    def support_reactions(self) -> dict[str, list[float]]:
        """``{support: [Rx, Ry, Rz] N}``."""
        return {n: [float(v) for v in r] for n, r in zip(self.support_names, self.reactions,
                                                         strict=True)}

    @property
    def loads(self) -> dict[str, list[float]]:
        """``{load: [fx, fy, fz] N}``."""
        return {n: [float(v) for v in f] for n, f in zip(self.load_names, self.load_vectors,
                                                         strict=True)}

    def to_dict(self) -> dict[str, Any]:
        """The JSON output contract (``invstat solve --json``) plus diagnostics."""
        solved = bool(np.all(np.isfinite(self.x)))  # no forces for infeasible/failed solves
        return {
            "criterion": self.criterion,
            "status": self.status,
            "muscle_forces": self.muscle_forces if solved else None,
            "support_reactions": self.support_reactions if solved else None,
            "loads": self.loads,
            "message": self.message,
            "objective": _json_float(self.fun),
            "solver": self.solver,
            "nit": int(self.nit),
            "solve_time": float(self.solve_time),
            "residual": _json_float(self.residual),
            "kkt_residual": _json_float(self.kkt_residual),
            "nonunique": bool(self.nonunique),
            "indeterminate": self.indeterminate,
            "warnings": list(self.warnings),
            "plan": dict(self.plan),
            "pose": dict(self.pose),
            "info": _jsonable(self._info_view()),
            "condylar_loads": (self.condylar_loads.to_dict()
                               if solved and self.condylar_loads is not None else None),
        }

    def _info_view(self) -> dict[str, Any]:
        """``info`` as the JSON contract has it: the extras, plus the decision variables,
        multipliers and tie-break outcome under their keys of invstat 0.1."""
        out = dict(self.info)
        if self.variables:
            out["variables"] = dict(self.variables)
        if self.multipliers:
            out["multipliers"] = {k: v.tolist() for k, v in self.multipliers.items()}
        if self.tie_break is not None:
            out["tie_break"] = self.tie_break.describe()
            if self.tie_break.force_ranges:
                out["force_ranges"] = {k: list(v) for k, v in
                                       self.tie_break.force_ranges.items()}
        return out

    def __repr__(self) -> str:
        forces = ", ".join(f"{n}={f:.4g}" for n, f in self.muscle_forces.items())
        return (f"Result(criterion={self.criterion!r}, status={self.status!r}, "
                f"residual={self.residual:.2e}, forces N: {forces})")


def _json_float(v: float) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _jsonable(v):
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        return _json_float(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def force_limit_warnings(muscle_names, forces, fmax) -> list[str]:
    """The warning of a result whose forces exceed their maxima (``max_stress * pcsa``).

    Parameters
    ----------
    muscle_names : sequence of str
    forces : (n,) float, N
    fmax : (n,) float, N
        ``max_stress * pcsa`` of each muscle (at the solved parameters).

    Returns
    -------
    list of str
        Empty, or one warning naming every muscle above ``(1 + FORCE_LIMIT_RTOL) * Fmax`` with
        its force as a percentage of Fmax, and how to bound the forces.
    """
    F = np.asarray(forces, float).ravel()
    fm = np.asarray(fmax, float).ravel()
    with np.errstate(invalid="ignore", divide="ignore"):
        over = np.flatnonzero(np.isfinite(F) & (F > (1.0 + tol.FORCE_LIMIT_RTOL) * fm))
    if not over.size:
        return []
    parts = [f"{muscle_names[i]} {100.0 * F[i] / fm[i]:.0f} % ({F[i]:.1f} N > {fm[i]:.1f} N)"
             if fm[i] > 0 else f"{muscle_names[i]} ({F[i]:.1f} N > {fm[i]:.1f} N)" for i in over]
    return [f"force above its maximum max_stress * pcsa: {', '.join(parts)}; a muscle cannot "
            "exceed its maximum: bound the forces with `-o upper_bounds=true` (Python: "
            "options={'upper_bounds': True}) where the criterion has that option, or check "
            "the muscles' pcsa and max_stress"]


def __getattr__(name: str):
    """Deprecated names of this module: ``result_from_forces`` moved to
    :mod:`invstat.problem.results` (it needs the statics; import it from ``invstat``)."""
    if name == "result_from_forces":
        warnings.warn("invstat.result.result_from_forces is deprecated; use "
                      "invstat.result_from_forces", DeprecationWarning, stacklevel=2)
        return importlib.import_module("invstat.problem.results").result_from_forces
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
