"""invstat: optimisation-based inverse statics of the human masticatory system.

The verbs::

    model = invstat.load_model("default")            # bundled, or a TOML file
    res = invstat.solve(model, "spring", plan={"dtr": 5})
    res.muscle_forces, res.support_reactions, res.residual

Data flows one way: model file -> :class:`Model` -> (plan) -> symbolic statics
(:class:`~invstat.statics.Equilibrium`) -> criterion -> backend -> :class:`Result`.
"""

from __future__ import annotations

from . import tolerances
from .api import solve
from .batch import jacobian_batch, solve_batch
from .calibrate import calibrate
from .compare import Comparison, compare
from .criterion import (
    Criterion,
    Option,
    is_bool,
    is_nonneg_number,
    is_positive_int,
    is_positive_number,
)
from .errors import (
    InfeasibleError,
    InputError,
    InvstatError,
    InvstatWarning,
    MechanismError,
    ModelFileError,
    OptionError,
    PlanError,
    SolverError,
    UnknownCriterionError,
)
from .formulation import Builder, Formulation, OptimisationCriterion
from .model import Model, load_model, model_from_dict, model_from_toml
from .plan import PLAN_KEYS, PLAN_UNITS, validate_plan
from .registry import available_criteria, get_criterion, make_criterion, register_criterion
from .result import STATUSES, Result, result_from_forces
from .sensitivity import Sensitivity, sensitivity, superposition_table
from .statics import Equilibrium, equilibrium

__version__ = "0.1.0"

__all__ = [
    "PLAN_KEYS",
    "PLAN_UNITS",
    "STATUSES",
    "Builder",
    "Comparison",
    "Criterion",
    "Equilibrium",
    "Formulation",
    "InfeasibleError",
    "InputError",
    "InvstatError",
    "InvstatWarning",
    "MechanismError",
    "Model",
    "ModelFileError",
    "OptimisationCriterion",
    "Option",
    "OptionError",
    "PlanError",
    "Result",
    "Sensitivity",
    "SolverError",
    "UnknownCriterionError",
    "available_criteria",
    "calibrate",
    "compare",
    "equilibrium",
    "get_criterion",
    "is_bool",
    "is_nonneg_number",
    "is_positive_int",
    "is_positive_number",
    "jacobian_batch",
    "load_model",
    "make_criterion",
    "model_from_dict",
    "model_from_toml",
    "register_criterion",
    "result_from_forces",
    "sensitivity",
    "solve",
    "solve_batch",
    "superposition_table",
    "tolerances",
    "validate_plan",
]
