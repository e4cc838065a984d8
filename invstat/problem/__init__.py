"""The problem layer: criteria, their registry, formulations, backends, the compiled problem.

``compile_problem(criterion, eq)`` is the one object every route to an answer uses
(``invstat.solve``, the batch, the sensitivities): see :mod:`invstat.problem.compiled`.
"""

from __future__ import annotations

from invstat.problem.backends import (
    BACKENDS,
    Backend,
    ClarabelBackend,
    IpoptBackend,
    Solution,
    get_backend,
)
from invstat.problem.cases import CaseChunk, CaseResults
from invstat.problem.closed_form import CompiledClosedForm
from invstat.problem.compile import clear_cache, compile_problem
from invstat.problem.compiled import CompiledCriterion, CompiledProblem
from invstat.problem.compiled_optimisation import CompiledOptimisation
from invstat.problem.criterion import (
    Criterion,
    Option,
    is_bool,
    is_nonneg_number,
    is_positive_int,
    is_positive_number,
)
from invstat.problem.formulation import (
    COMMON_OPTIONS,
    RELAXABLE,
    Block,
    Builder,
    Formulation,
    classify_objective,
)
from invstat.problem.optimisation import OptimisationCriterion
from invstat.problem.registry import (
    available_criteria,
    get_criterion,
    make_criterion,
    register_criterion,
)
from invstat.problem.results import result_from_forces
from invstat.problem.separable import SeparableCost

__all__ = [
    "BACKENDS",
    "COMMON_OPTIONS",
    "RELAXABLE",
    "Backend",
    "Block",
    "Builder",
    "CaseChunk",
    "CaseResults",
    "ClarabelBackend",
    "CompiledClosedForm",
    "CompiledCriterion",
    "CompiledOptimisation",
    "CompiledProblem",
    "Criterion",
    "Formulation",
    "IpoptBackend",
    "OptimisationCriterion",
    "Option",
    "SeparableCost",
    "Solution",
    "available_criteria",
    "classify_objective",
    "clear_cache",
    "compile_problem",
    "get_backend",
    "get_criterion",
    "is_bool",
    "is_nonneg_number",
    "is_positive_int",
    "is_positive_number",
    "make_criterion",
    "register_criterion",
    "result_from_forces",
]
