"""``min_force_squared``: minimise the sum of squared muscle forces (a quadratic programme).

On a hinge with free reactions ``F_i`` is proportional to the moment arm ``m_i`` (muscles with
``m_i <= 0`` carry nothing).
"""

from __future__ import annotations

from invstat import OptimisationCriterion, SeparableCost


class MinForceSquared(OptimisationCriterion):
    """sum_i F_i^2."""

    name = "min_force_squared"
    description = "sum of squared muscle forces (quadratic programme)"

    def separable(self, b):
        return SeparableCost.power(1.0, 2)
