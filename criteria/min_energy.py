"""``min_energy``: minimise the elastic energy ``sum_i F_i^2 / (2 c_i)``, tension only.

``c_i`` is the muscle's secant stiffness (N/mm), so the objective is in N mm. Without the
``F >= 0`` bound this is exactly the ``spring`` model (the spring forces are the minimum-energy
forces that balance the load); the two agree wherever no spring is compressed.
"""

from __future__ import annotations

from invstat import OptimisationCriterion, SeparableCost


class MinEnergy(OptimisationCriterion):
    """sum_i F_i^2 / (2 c_i)."""

    name = "min_energy"
    description = "elastic energy sum F^2/(2c), tension only (= spring without compression)"

    def separable(self, b):
        return SeparableCost.power(1 / (2 * b.stiffness), 2)
