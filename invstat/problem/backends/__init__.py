"""Backends: turn a symbolic :class:`~invstat.problem.formulation.Formulation` into numbers.

``clarabel`` (:mod:`.clarabel`)
    Linear and quadratic objectives with zero, nonnegative and second-order-cone constraints
    (LP, QP, SOCP), through Clarabel's own Python API.
``ipopt`` (:mod:`.ipopt`)
    Any smooth objective, through ``casadi.nlpsol``.
``active_set`` (:mod:`.active_set`)
    The compiled LP solver: linear objectives (and quadratic ones whose Hessian is zero in
    the muscle forces, ``min_joint_reaction``) with zero and nonnegative rows, solved exactly
    on certified active sets (minimum-norm tie-break included); the compiled problem uses it
    under ``backend="auto"`` and re-solves its uncertified cases with Clarabel.

Both are the reference backends. The compiled, certified dual Newton solver of separable
smooth criteria (:mod:`.dual_newton`) is not a registered backend: the compiled problem runs it
first (``backend="auto"``) and re-solves the cases it does not certify with the reference one.

Each backend declares its capabilities (objective classes and constraint kinds) and
:meth:`Backend.check` raises :class:`~invstat.errors.OptionError` naming the fix before any
solve. Native statuses map to the one vocabulary of :mod:`invstat.status`; multipliers come
back by constraint block in one convention (:class:`Solution`). Native libraries (clarabel)
are imported lazily.
"""

from __future__ import annotations

from invstat.errors import OptionError
from invstat.problem.backends.active_set import ActiveSetBackend, ActiveSetProblem
from invstat.problem.backends.base import REGISTRY, Backend, Solution, ordered_blocks
from invstat.problem.backends.clarabel import CLARABEL_SETTINGS, ClarabelBackend, ClarabelProblem
from invstat.problem.backends.dual_newton import JIT_MIN_CASES as DUAL_NEWTON_JIT_MIN_CASES
from invstat.problem.backends.dual_newton import DualNewton, DualNewtonKernel
from invstat.problem.backends.dual_newton import auto_steps as dual_newton_steps
from invstat.problem.backends.dual_newton import not_applicable as dual_newton_not_applicable
from invstat.problem.backends.ipopt import (
    IPOPT_OPTIONS,
    IPOPT_WARM_START,
    IpoptBackend,
    IpoptProblem,
    nlp_constraint_rows,
)
from invstat.status import CLARABEL_STATUS, IPOPT_STATUS

__all__ = [
    "BACKENDS",
    "CLARABEL_SETTINGS",
    "CLARABEL_STATUS",
    "DUAL_NEWTON_JIT_MIN_CASES",
    "IPOPT_OPTIONS",
    "IPOPT_STATUS",
    "IPOPT_WARM_START",
    "ActiveSetBackend",
    "ActiveSetProblem",
    "Backend",
    "ClarabelBackend",
    "ClarabelProblem",
    "DualNewton",
    "DualNewtonKernel",
    "IpoptBackend",
    "IpoptProblem",
    "Solution",
    "dual_newton_not_applicable",
    "dual_newton_steps",
    "get_backend",
    "nlp_constraint_rows",
    "ordered_blocks",
    "select_backend",
]

#: Registered backends by name.
BACKENDS: dict[str, type[Backend]] = REGISTRY


def get_backend(name: str) -> Backend:
    """A backend instance by name.

    Raises
    ------
    OptionError
        For an unknown name, listing the available ones.
    """
    try:
        return BACKENDS[name]()
    except KeyError:
        raise OptionError(f"unknown backend {name!r}; available backends are: "
                          f"{', '.join(BACKENDS)}") from None


def select_backend(name: str, form) -> Backend:
    """The backend the ``backend`` option ``name`` selects for ``form``, checked.

    ``"auto"``: Clarabel when the problem is conic (linear or quadratic objective), else
    Ipopt.

    Raises
    ------
    OptionError
        For an unknown name, or a backend that cannot take ``form`` (naming the fix).
    """
    if name == "auto":  # the reference backend (the compiled problem adds active_set on top)
        name = "clarabel" if form.conic else "ipopt"
    backend = get_backend(name)
    backend.check(form)
    return backend
