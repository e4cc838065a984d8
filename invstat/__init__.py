"""invstat: optimisation-based inverse statics of the human masticatory system.

The verbs::

    model = invstat.load_model("default")            # bundled, or a TOML file
    res = invstat.solve(model, "spring", plan={"dtr": 5})
    res.muscle_forces, res.support_reactions, res.residual

Data flows one way: model file -> :class:`Model` -> (plan) -> symbolic statics
(:class:`~invstat.statics.Equilibrium`) -> criterion -> compiled problem
(:func:`~invstat.problem.compile_problem`) -> backend -> :class:`Result`.
"""

from __future__ import annotations

from invstat import aliases, status, tolerances, validation
from invstat.api import capacity, solve
from invstat.batch.batch import jacobian_batch, solve_batch
from invstat.condylar import CondylarLoad, CondylarLoadJacobian, CondylarLoads
from invstat.derivatives.sensitivity import Sensitivity, sensitivity, superposition_table
from invstat.errors import (
    InfeasibleError,
    InputError,
    InvstatError,
    InvstatWarning,
    MechanismError,
    ModelFileError,
    OptionError,
    PlanError,
    PoseError,
    SolverError,
    UnknownCriterionError,
)
from invstat.model.model import Model, load_model, model_from_dict, model_from_toml
from invstat.problem.compile import compile_problem
from invstat.problem.compiled import CompiledProblem
from invstat.problem.criterion import (
    Criterion,
    Option,
    is_bool,
    is_nonneg_number,
    is_positive_int,
    is_positive_number,
)
from invstat.problem.formulation import COMMON_OPTIONS, Builder, Formulation
from invstat.problem.optimisation import OptimisationCriterion
from invstat.problem.registry import (
    available_criteria,
    get_criterion,
    make_criterion,
    register_criterion,
)
from invstat.problem.results import result_from_forces
from invstat.problem.separable import SeparableCost
from invstat.result import STATUSES, Result, TieBreak, force_limit_warnings
from invstat.statics.equilibrium import Equilibrium, equilibrium
from invstat.statics.plan import PLAN_KEYS, PLAN_UNITS, supported_plan_keys, validate_plan
from invstat.studies.calibrate import calibrate
from invstat.studies.compare import Comparison, compare
from invstat.studies.uncertainty import Uncertainty, uncertainty
from invstat.validation import (
    AnyOf,
    Boolean,
    Constraint,
    FrozenMapping,
    Interval,
    MappingOf,
    Options,
    Predicate,
    StrOptions,
)

aliases.install()

__version__ = "0.1.0"

__all__ = [
    "COMMON_OPTIONS",
    "PLAN_KEYS",
    "PLAN_UNITS",
    "STATUSES",
    "AnyOf",
    "Boolean",
    "Builder",
    "Comparison",
    "CompiledProblem",
    "CondylarLoad",
    "CondylarLoadJacobian",
    "CondylarLoads",
    "Constraint",
    "Criterion",
    "Equilibrium",
    "Formulation",
    "FrozenMapping",
    "InfeasibleError",
    "InputError",
    "Interval",
    "InvstatError",
    "InvstatWarning",
    "MappingOf",
    "MechanismError",
    "Model",
    "ModelFileError",
    "OptimisationCriterion",
    "Option",
    "OptionError",
    "Options",
    "PlanError",
    "PoseError",
    "Predicate",
    "Result",
    "Sensitivity",
    "SeparableCost",
    "SolverError",
    "StrOptions",
    "TieBreak",
    "Uncertainty",
    "UnknownCriterionError",
    "available_criteria",
    "calibrate",
    "capacity",
    "compare",
    "compile_problem",
    "equilibrium",
    "force_limit_warnings",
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
    "status",
    "superposition_table",
    "supported_plan_keys",
    "tolerances",
    "uncertainty",
    "validate_plan",
    "validation",
]
