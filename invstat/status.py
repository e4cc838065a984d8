"""The one status vocabulary of invstat: statuses, their groups, exit codes, native maps, messages.

Every answer carries one status word. :class:`invstat.Result` (one solve) uses
:data:`STATUSES`; a batch row may also be :data:`PLAN_ERROR` or :data:`MECHANISM`, the two cases
for which :func:`invstat.solve` raises instead of returning (:data:`CASE_STATUSES`).

==========================  ====  ==================================================================
status                      exit  meaning
==========================  ====  ==================================================================
``optimal``                 0     solved; equilibrium residual within the tolerance
``optimal_inaccurate``      6     an answer, but the solver or the residual says: not exact
``infeasible``              4     the criterion's constraints cannot all hold (no forces)
``iteration_limit``         5     the solver stopped at a limit (no forces)
``solver_error``            5     the solver failed or returned an unusable answer (no forces)
``plan_error``              2     batch only: the plan or parameter values make the statics
                                  undefined (``invstat.solve`` raises :class:`~invstat.PlanError`)
``mechanism``               3     batch only: the supports and muscles cannot hold the load
                                  (``invstat.solve`` raises :class:`~invstat.MechanismError`)
==========================  ====  ==================================================================

Groups: :data:`SOLVED` (a solution, i.e. forces, is present) and :data:`FAILED` (none). Each
backend maps its native status words into this vocabulary with :data:`CLARABEL_STATUS` and
:data:`IPOPT_STATUS` (:func:`from_native`). Messages shared by several modules are templates
here (:data:`MESSAGES`, :func:`message`).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from invstat.errors import InfeasibleError, InvstatError, MechanismError, PlanError

__all__ = [
    "CASE_STATUSES",
    "CLARABEL_STATUS",
    "EXIT_CODES",
    "FAILED",
    "IPOPT_STATUS",
    "MECHANISM",
    "MESSAGES",
    "PLAN_ERROR",
    "SOLVED",
    "STATUSES",
    "codes",
    "error_message",
    "from_native",
    "has_solution",
    "message",
    "status_of_error",
    "words",
]

OPTIMAL = "optimal"
OPTIMAL_INACCURATE = "optimal_inaccurate"
INFEASIBLE = "infeasible"
ITERATION_LIMIT = "iteration_limit"
SOLVER_ERROR = "solver_error"
#: Batch only: a case whose plan or parameter values the geometry check rejects.
PLAN_ERROR = "plan_error"
#: Batch only: a case whose supports and muscles cannot hold the load (a mechanism).
MECHANISM = "mechanism"

#: The statuses of a :class:`invstat.Result`.
STATUSES: tuple[str, ...] = (OPTIMAL, OPTIMAL_INACCURATE, INFEASIBLE, ITERATION_LIMIT,
                             SOLVER_ERROR)
#: The statuses of a batch row: :data:`STATUSES` plus the two that ``invstat.solve`` raises.
CASE_STATUSES: tuple[str, ...] = (*STATUSES, PLAN_ERROR, MECHANISM)
#: Statuses that come with a solution (forces).
SOLVED: frozenset[str] = frozenset({OPTIMAL, OPTIMAL_INACCURATE})
#: Statuses without one (NaN forces, ``null`` in JSON).
FAILED: frozenset[str] = frozenset(CASE_STATUSES) - SOLVED

#: Status -> exit code of the command-line interface (``docs/errors.md``).
EXIT_CODES: dict[str, int] = {
    OPTIMAL: 0,
    OPTIMAL_INACCURATE: 6,
    INFEASIBLE: InfeasibleError.exit_code,
    ITERATION_LIMIT: 5,
    SOLVER_ERROR: 5,
    PLAN_ERROR: PlanError.exit_code,
    MECHANISM: MechanismError.exit_code,
}

#: Clarabel's status words (``str(solution.status)`` without the enum prefix) -> status.
CLARABEL_STATUS: dict[str, str] = {
    "Solved": OPTIMAL,
    "AlmostSolved": OPTIMAL_INACCURATE,
    "PrimalInfeasible": INFEASIBLE,
    "AlmostPrimalInfeasible": INFEASIBLE,
    "DualInfeasible": SOLVER_ERROR,
    "AlmostDualInfeasible": SOLVER_ERROR,
    "MaxIterations": ITERATION_LIMIT,
    "MaxTime": ITERATION_LIMIT,
    "NumericalError": SOLVER_ERROR,
    "InsufficientProgress": SOLVER_ERROR,
    "CallbackTerminated": SOLVER_ERROR,
    "Unsolved": SOLVER_ERROR,
}

#: Ipopt's return statuses (``nlpsol.stats()["return_status"]``) -> status.
IPOPT_STATUS: dict[str, str] = {
    "Solve_Succeeded": OPTIMAL,
    "Solved_To_Acceptable_Level": OPTIMAL_INACCURATE,
    "Feasible_Point_Found": OPTIMAL_INACCURATE,
    "Infeasible_Problem_Detected": INFEASIBLE,
    "Maximum_Iterations_Exceeded": ITERATION_LIMIT,
    "Maximum_CpuTime_Exceeded": ITERATION_LIMIT,
    "Maximum_WallTime_Exceeded": ITERATION_LIMIT,
    "Diverging_Iterates": SOLVER_ERROR,
    "Restoration_Failed": SOLVER_ERROR,
    "Error_In_Step_Computation": SOLVER_ERROR,
    "Search_Direction_Becomes_Too_Small": OPTIMAL_INACCURATE,
    "Not_Enough_Degrees_Of_Freedom": SOLVER_ERROR,
    "Invalid_Number_Detected": SOLVER_ERROR,
    "Invalid_Problem_Definition": SOLVER_ERROR,
}

_NATIVE = {"clarabel": CLARABEL_STATUS, "ipopt": IPOPT_STATUS}

#: Message templates shared by several modules (``str.format`` fields in braces).
MESSAGES: dict[str, str] = {
    # an answer whose equilibrium residual is above tolerance (Result, batch)
    "residual": ("The equilibrium residual {residual:.2e} (relative to the load) exceeds the "
                 "tolerance {tolerance:.0e}; do not report these forces as exact."),
    # an answer with non-finite forces (Result, batch)
    "non_finite": ("The solver returned non-finite forces for {muscles}; there is no answer "
                   "to report."),
    # a backend that stopped without a usable answer
    "stopped": "the {solver} backend stopped with {native} ({status}); {why}. ",
    # an answer the backend itself flags inaccurate
    "inaccurate": "the {solver} backend reports {native}",
    # the one-line account of a plain optimum of an optimisation criterion
    "optimal": "optimal ({objective_class} objective, {solver})",
    # a non-unique optimum resolved by the minimum-norm tie-break
    "nonunique": ("; the optimum is not unique in the muscle forces (free: {free}): the "
                  "minimum-norm forces among the optimal ones are reported "
                  "(tie_break=\"min_norm\"; see Result.tie_break.force_ranges)"),
    # the batch's account of the same (no force ranges computed there)
    "nonunique_batch": ("; the optimum is not unique in the muscle forces: the minimum-norm "
                        "forces among the optimal ones are reported (tie_break=\"min_norm\"; "
                        "invstat.solve gives the force ranges)"),
}


def message(kind: str, **fields) -> str:
    """The message template ``kind`` of :data:`MESSAGES` filled with ``fields``."""
    return MESSAGES[kind].format(**fields)


def has_solution(status: str) -> bool:
    """True for the statuses that come with forces (:data:`SOLVED`)."""
    return status in SOLVED


def from_native(solver: str, native: str) -> str:
    """The status of a backend's native status word (unknown words are ``solver_error``)."""
    return _NATIVE[solver].get(native, SOLVER_ERROR)


def status_of_error(exc: BaseException) -> str:
    """The batch status of an error ``invstat.solve`` would raise for one case."""
    if isinstance(exc, PlanError):
        return PLAN_ERROR
    if isinstance(exc, MechanismError):
        return MECHANISM
    if isinstance(exc, InfeasibleError):
        return INFEASIBLE
    return SOLVER_ERROR


def error_message(exc: InvstatError) -> str:
    """``"PlanError: <message on one line>"``: how a batch row reports an error."""
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


_INDEX = {s: i for i, s in enumerate(CASE_STATUSES)}
_WORDS = np.array(CASE_STATUSES, dtype=object)


def codes(statuses: Iterable[str]) -> np.ndarray:
    """(c,) int8 codes of status words (their positions in :data:`CASE_STATUSES`)."""
    return np.fromiter((_INDEX[s] for s in statuses), np.int8)


def words(codes_: np.ndarray) -> np.ndarray:
    """(c,) object array of the status words of int8 :func:`codes`."""
    return _WORDS[np.asarray(codes_, np.intp)]
