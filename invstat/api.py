"""The verbs of invstat: load a model, solve it under a criterion."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import invstat.statics.checks as checks
from invstat.model.model import Model, load_model
from invstat.problem.capacity import Capacity, solve_capacity
from invstat.problem.compile import compile_problem
from invstat.problem.criterion import Criterion
from invstat.problem.registry import criterion_with_options
from invstat.result import Result
from invstat.statics.bite import make_bite, with_bite
from invstat.statics.equilibrium import equilibrium
from invstat.statics.pose import validate_pose

__all__ = ["capacity", "solve"]


def solve(model: str | Path | Model, criterion: str | Criterion = "spring", *,
          plan: Mapping[str, float] | None = None, params: Mapping[str, float] | None = None,
          options: Mapping[str, Any] | None = None,
          pose: Mapping[str, float] | None = None) -> Result:
    """Muscle forces and reactions that balance the model's loads under a criterion.

    Parameters
    ----------
    model : str, path or Model
        A model file, a bundled name (``"default"``, ``"dynjaw"``, ``"pachnicz2021"``) or a
        loaded :class:`Model`.
    criterion : str or Criterion, default "spring"
        A registered name (see ``invstat criteria``) or an instance.
    plan : mapping, optional
        Osteotomy plan, e.g. ``{"dtr": 5.0, "drot": -2.0}`` (mm, degrees).
    params : mapping, optional
        Model-parameter overrides by dotted name, e.g. ``{"loads.bite_right_first_molar.
        magnitude": 300.0}``.
    options : mapping, optional
        Criterion options, e.g. ``{"finite": True}`` for ``spring``.
    pose : mapping, optional
        Jaw pose of the whole (post-operative) mandible: ``open`` (deg), ``glide`` (mm) or
        ``gape`` (mm, incisal opening); see ``docs/jaw-positions.md``.

    Returns
    -------
    Result

    Raises
    ------
    ModelFileError, PlanError, PoseError, OptionError, UnknownCriterionError
        Bad input (the message says what and where).
    MechanismError
        The supports and muscles cannot hold the load at all.

    Examples
    --------
    >>> import invstat
    >>> res = invstat.solve("default", "spring")
    >>> round(res.muscle_forces["superficial_masseter_right"], 1)
    137.1
    """
    m = load_model(model)
    crit = criterion_with_options(criterion, options)
    eq = equilibrium(m)
    p = eq.parameter_vector(plan, params, pose)
    checks.check(eq, p)
    return compile_problem(crit, eq).solve(p)


def capacity(model: str | Path | Model, bite="molar_right", *,
             direction: Sequence[float] | None = None,
             pose: Mapping[str, float] | None = None, plan: Mapping[str, float] | None = None,
             params: Mapping[str, float] | None = None, force_length: bool = False,
             unilateral="model") -> Capacity:
    """The bite-force capacity: the largest bite along the bite direction that the muscles can
    hold within their maximum forces, at a pose (a linear programme).

    Parameters
    ----------
    model : str, path or Model
    bite : str, point or sequence, default "molar_right"
        Where the bite is (:func:`invstat.statics.bite.make_bite`): ``"incisal"``,
        ``"molar_right"``, ``"molar_left"``, ``"bilateral_molar"``, landmark or load names
        (``+`` shares the force between several), or points ``[x, y, z]`` (mm, model frame).
        It replaces the model's loads.
    direction : (3,) float, optional
        Force on the mandible before the pose (default: the occlusal direction); it turns with
        the pose.
    pose, plan : mapping, optional
        Jaw pose (``open`` deg, ``glide`` mm, ``gape`` mm) and osteotomy plan.
    params : mapping, optional
        Model-parameter overrides (the bite's loads are ``loads.bite_<i>``).
    force_length : bool
        Scale each ``Fmax`` by the active force-length curve at the posed muscle length
        (muscles with ``optimal_length``).
    unilateral : "model", bool
        Which reactions may only push, as the criteria's option.

    Returns
    -------
    Capacity
        ``magnitude`` (N), the muscle forces and reactions at it (``result``), the muscles at
        their limit (``limiting``).

    Examples
    --------
    >>> import invstat
    >>> round(invstat.capacity("dynjaw24", "incisal").magnitude, 1)
    448.2
    """
    m = load_model(model)
    validate_pose(pose, m)  # a bad pose is named before the bite is looked at
    b = make_bite(m, bite, direction)
    eq = equilibrium(with_bite(m, b, 1.0))
    p = eq.parameter_vector(plan, params, pose)
    checks.check(eq, p)
    return solve_capacity(eq, p, force_length=force_length, unilateral=unilateral)
