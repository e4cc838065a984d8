"""``min_energy``: minimise the elastic energy ``sum_i F_i^2 / (2 c_i)``, tension only.

``c_i`` is the muscle's secant stiffness (N/mm), so the objective is in N mm. Without the
``F >= 0`` bound this is exactly the ``spring`` model (the spring forces are the minimum-energy
forces that balance the load); the two agree wherever no spring is compressed.

A muscle without a ``stiffness`` is no spring of the model (zero stiffness): it carries no force,
as under ``spring`` (option ``without_stiffness = "slack"``, the default; ``"error"`` refuses
the model instead, naming those muscles).
"""

from __future__ import annotations

import casadi as ca

from invstat import OptimisationCriterion, Option, SeparableCost, StrOptions


class MinEnergy(OptimisationCriterion):
    """sum_i F_i^2 / (2 c_i)."""

    name = "min_energy"
    description = "elastic energy sum F^2/(2c), tension only (= spring without compression)"
    options = (
        Option("without_stiffness", "slack", StrOptions("slack", "error"),
               doc="muscles without a stiffness: carry no force (slack) or refuse the model"),
    )

    def separable(self, b):
        _, slack = b.springs(slack_allowed=self.params["without_stiffness"] == "slack")
        if slack:  # muscles without a stiffness are held at zero by a constraint: objective()
            return None
        return SeparableCost.power(1 / (2 * b.stiffness), 2)

    def objective(self, b):
        stiff, slack = b.springs(slack_allowed=self.params["without_stiffness"] == "slack")
        if not slack:
            return super().objective(b)
        names = list(b.eq.model.muscles)
        b.add("zero", ca.vertcat(*[b.F[i] for i in slack]), "slack",
              tuple(names[i] for i in slack))
        c = b.eq.stiffness
        return ca.sum1(ca.vertcat(*[b.F[i] ** 2 / (2 * c[i]) for i in stiff]))
