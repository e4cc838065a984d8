"""``polynomial``: minimise ``sum_i (F_i / Fmax_i)^p`` (OpenSim's static optimisation).

``Fmax_i = max_stress_i * pcsa_i`` and ``F_i / Fmax_i`` is the activation. ``p = 1`` is a
linear programme (Clarabel); any ``p > 1`` is a separable smooth cost, solved by the compiled
dual Newton solver (reference backends: Clarabel for ``p = 2``, Ipopt otherwise). On a hinge
with free reactions ``F_i`` is proportional to ``Fmax_i^(p/(p-1)) m_i^(1/(p-1))``.
"""

from __future__ import annotations

import casadi as ca

from invstat import Interval, OptimisationCriterion, Option, SeparableCost


class Polynomial(OptimisationCriterion):
    """sum_i (F_i / Fmax_i)^p."""

    name = "polynomial"
    description = "sum of activations (F/Fmax)^p, option p (default 2; OpenSim)"
    options = (Option("p", 2, Interval(float, 1, None), doc="the power of the activations"),)

    def separable(self, b):
        p = float(self.params["p"])
        if p == 1:
            return None  # a linear programme
        return SeparableCost.power(1 / b.fmax ** p, p)

    def objective(self, b):
        if float(self.params["p"]) == 1:
            return ca.sum1(b.F / b.fmax)
        return super().objective(b)
