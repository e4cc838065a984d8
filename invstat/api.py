"""The verbs of invstat: load a model, solve it under a criterion."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import invstat.statics.checks as checks
from invstat.model.model import Model, load_model
from invstat.problem.compile import compile_problem
from invstat.problem.criterion import Criterion
from invstat.problem.registry import criterion_with_options
from invstat.result import Result
from invstat.statics.equilibrium import equilibrium

__all__ = ["solve"]


def solve(model: str | Path | Model, criterion: str | Criterion = "spring", *,
          plan: Mapping[str, float] | None = None, params: Mapping[str, float] | None = None,
          options: Mapping[str, Any] | None = None) -> Result:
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

    Returns
    -------
    Result

    Raises
    ------
    ModelFileError, PlanError, OptionError, UnknownCriterionError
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
    p = eq.parameter_vector(plan, params)
    checks.check(eq, p)
    return compile_problem(crit, eq).solve(p)
