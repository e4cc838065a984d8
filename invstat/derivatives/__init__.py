"""Exact derivatives (Jacobians, Hessians) of forces and reactions.

:func:`sensitivity` (one point) and the batch's Jacobians (:func:`batch_jacobians`) decide how
to differentiate a criterion in one place (:mod:`invstat.derivatives.dispatch`).
"""

from __future__ import annotations

from invstat.derivatives.dispatch import batch_jacobians, derivative_kind, differentiate
from invstat.derivatives.optimisation import jacobians_many, optimisation_derivatives
from invstat.derivatives.sensitivity import (
    METHODS,
    Sensitivity,
    parameter_unit,
    sensitivity,
    superposition_table,
)

__all__ = [
    "METHODS",
    "Sensitivity",
    "batch_jacobians",
    "derivative_kind",
    "differentiate",
    "jacobians_many",
    "optimisation_derivatives",
    "parameter_unit",
    "sensitivity",
    "superposition_table",
]
