"""``min_stress_cubed``: minimise the sum of cubed muscle stresses (Crowninshield & Brand 1981).

``sum_i (F_i / A_i)^3`` with ``A_i`` the PCSA (cm^2, so stresses in N/cm^2). Smooth and convex
for ``F >= 0`` but not conic in this form, so it goes to Ipopt. On a hinge with free reactions
``F_i`` is proportional to ``A_i^(3/2) m_i^(1/2)``.
"""

from __future__ import annotations

from invstat import OptimisationCriterion, SeparableCost


class MinStressCubed(OptimisationCriterion):
    """sum_i (F_i / A_i)^3."""

    name = "min_stress_cubed"
    description = "sum of cubed muscle stresses (F/PCSA)^3, Crowninshield & Brand 1981 (Ipopt)"

    def separable(self, b):
        return SeparableCost.power(1 / b.pcsa ** 3, 3)
