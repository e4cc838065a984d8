"""The base class of criteria solved as optimisation problems.

An optimisation criterion derives from :class:`OptimisationCriterion` and writes only its
objective, in CasADi, on a :class:`~invstat.problem.formulation.Builder`::

    class MinForce(OptimisationCriterion):
        name = "min_force"
        description = "sum of muscle forces (linear programme)"

        def objective(self, b):
            return ca.sum1(b.F)

The base class adds the equilibrium and every constraint the common options ask for
(:data:`~invstat.problem.formulation.COMMON_OPTIONS`) and returns the
:class:`~invstat.problem.formulation.Formulation` (:meth:`OptimisationCriterion.formulate`);
:func:`invstat.problem.compile_problem` turns it into the compiled problem that every route
(``invstat.solve``, batches, sensitivities) solves.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

import casadi as ca
import numpy as np

from invstat.errors import OptionError
from invstat.problem.backends import select_backend
from invstat.problem.compile import compile_problem
from invstat.problem.compiled_optimisation import CompiledOptimisation
from invstat.problem.criterion import Criterion, Option
from invstat.problem.formulation import COMMON_OPTIONS, Builder, Formulation, unilateral_columns

__all__ = ["OptimisationCriterion"]


class OptimisationCriterion(Criterion):
    """Base class of criteria solved as optimisation problems (see the module docstring).

    Subclasses set ``name``, ``description``, optionally their own ``options`` (appended to
    :data:`~invstat.problem.formulation.COMMON_OPTIONS`) and ``needs_reactions``, and implement
    :meth:`objective`.
    """

    #: True when the objective uses the reactions (they are then decision variables).
    needs_reactions: ClassVar[bool] = False

    @classmethod
    def option_table(cls) -> tuple[Option, ...]:
        own = tuple(o for o in cls.options if o.name not in {c.name for c in COMMON_OPTIONS})
        return COMMON_OPTIONS + own

    # -- what subclasses write -----------------------------------------------------------
    def objective(self, b: Builder):
        """The objective, an SX scalar in ``b.F`` (``b.r``, added variables) and ``b.p``.

        Default: the sum of the separable muscle costs of :meth:`separable`.
        """
        cost = self.separable(b)
        if cost is None:
            raise NotImplementedError(f"criterion {self.name!r} defines neither objective() "
                                      "nor separable()")
        return ca.sum1(cost.costs(b.F))

    def uses_reactions(self) -> bool:
        """Whether the objective needs the reactions as variables (default: the class flag)."""
        return bool(self.needs_reactions)

    # -- the options ---------------------------------------------------------------------
    def unilateral_columns(self, eq) -> list[int]:
        """Columns of ``eq.A_R`` whose reaction may only push under the ``unilateral`` option
        (:func:`~invstat.problem.formulation.unilateral_columns`)."""
        return unilateral_columns(eq, self.params["unilateral"])

    def friction_coefficients(self, eq) -> dict[str, float]:
        """``{support: mu}`` of the ``friction`` option on ``eq``'s model.

        Raises
        ------
        OptionError
            For a support the model does not have.
        """
        fr = self.params["friction"]
        if isinstance(fr, Mapping):
            unknown = [k for k in fr if k not in eq.model.supports]
            if unknown:
                raise OptionError(
                    f"criterion {self.name!r}: option 'friction' names unknown support(s) "
                    f"{', '.join(unknown)}; the model's supports are "
                    f"{', '.join(eq.model.supports)}")
            return {k: float(v) for k, v in fr.items()}
        return {k: float(fr) for k in eq.model.supports}

    # -- formulation ---------------------------------------------------------------------
    def formulate(self, eq) -> Formulation:
        """The :class:`~invstat.problem.formulation.Formulation` of this criterion on ``eq``
        (a new one each call; the compiled problem keeps the one it was built from)."""
        unilateral = self.unilateral_columns(eq)
        friction = self.friction_coefficients(eq)
        keep_r = bool(unilateral or friction or self.uses_reactions())
        b = Builder(eq, reactions=keep_r, criterion=f"criterion {self.name!r}",
                    force_length=self.params["force_length"])
        muscles = tuple(eq.model.muscles)
        if keep_r:
            b.add("zero", eq.A_F @ b.F + eq.A_R @ b.r + eq.w, "equilibrium",
                  ("Fx", "Fy", "Fz", "Mx", "My", "Mz"))
        else:
            b.add("zero", eq.G @ b.F - eq.h, "equilibrium",
                  tuple(f"motion {i}" for i in range(eq.k)))
        b.add("nonneg", b.F, "tension", muscles)
        if self.params["upper_bounds"]:
            b.add("nonneg", b.fmax - b.F, "upper_bounds", muscles)
        if unilateral:
            r = b.r
            assert r is not None  # kept: unilateral supports need the reactions
            idx = unilateral
            b.add("nonneg", ca.vertcat(*[r[j] for j in idx]), "unilateral",
                  tuple(f"{eq.support_columns[j][0]}[{eq.support_columns[j][1]}]" for j in idx))
        if friction:
            vecs = b.reaction_vectors()
            sup = -np.asarray(eq.model.frame.superior, float)  # inferior: the normal
            for name, mu in friction.items():
                Rm = eq.support_rotation[name]
                nrm = Rm @ ca.DM(sup)
                t1, t2 = _tangent_basis(sup)
                R = vecs[name]
                cone = ca.vertcat(mu * ca.dot(nrm, R), ca.dot(Rm @ ca.DM(t1), R),
                                  ca.dot(Rm @ ca.DM(t2), R))
                b.add("soc", cone, "friction", (name,))
        f = self.objective(b)
        return b.formulation(self.name, f, separable=self.separable(b))

    # -- solving -------------------------------------------------------------------------
    def backend_for(self, form: Formulation):
        """The backend instance this criterion's ``backend`` option selects for ``form``."""
        return select_backend(self.params["backend"], form)

    def compiled(self, eq):
        """The backend's compiled problem of this criterion on ``eq`` (see
        :func:`invstat.problem.compile_problem` for the whole compiled problem)."""
        cp = compile_problem(self, eq)
        assert isinstance(cp, CompiledOptimisation)
        return cp.backend_problem

    def solve(self, eq, p):
        """Solve on ``eq`` at ``p`` through the compiled problem (as ``invstat.solve``)."""
        return compile_problem(self, eq).solve(np.asarray(p, float))


def _tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = n / np.linalg.norm(n)
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)
