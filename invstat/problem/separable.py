"""Separable muscle costs: what a criterion declares to get the compiled dual Newton solver.

A criterion whose objective is a sum of per-muscle costs, each a sum of power terms of that
muscle's force only,

    f(F) = sum_i phi_i(F_i),     phi_i(F) = sum_j c_ij F^e_j     (F >= 0),

returns a :class:`SeparableCost` from its :meth:`invstat.Criterion.separable` hook. The
coefficients ``c_ij`` are CasADi expressions of the parameter vector (e.g. ``1 / pcsa^3``), the
exponents ``e_j >= 1`` are numbers, and at least one term of every muscle has ``e_j > 1`` with a
positive coefficient, so each ``phi_i`` is strictly convex on ``F >= 0``: the optimum is unique
and its multipliers give the forces explicitly (:mod:`invstat.problem.backends.dual_newton`).
:class:`invstat.OptimisationCriterion` then builds its objective from the same terms, so the
reference backends (Clarabel, Ipopt) and the compiled solver solve one problem.

Examples
--------
>>> import casadi as ca
>>> cost = SeparableCost.power(ca.SX([1.0, 2.0]), 3)  # phi_i(F) = c_i F^3
>>> F = ca.SX.sym("F", 2)
>>> ca.Function("phi", [F], [cost.costs(F)])([1.0, 2.0]).full().ravel().tolist()
[1.0, 16.0]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

__all__ = ["SeparableCost"]


def _column(coefficient, n: int | None = None):
    c = coefficient if isinstance(coefficient, ca.SX) else ca.SX(ca.DM(coefficient))
    c = ca.vec(c)
    if n is not None and c.numel() == 1 and n != 1:
        c = ca.repmat(c, n, 1)
    return c


@dataclass(frozen=True)
class SeparableCost:
    """``phi_i(F_i) = sum_j coefficient_j[i] * F_i ** exponent_j`` for every muscle ``i``.

    Attributes
    ----------
    terms : tuple of (coefficient, exponent)
        ``coefficient``: (n,) SX of the parameter vector ``eq.p`` (or a number, the same for
        every muscle), in objective units per N^exponent; ``exponent``: a float >= 1.
    """

    terms: tuple[tuple[Any, float], ...]

    def __post_init__(self):
        if not self.terms:
            raise ValueError("a SeparableCost needs at least one (coefficient, exponent) term")
        terms = []
        for coef, e in self.terms:
            e = float(e)
            if not e >= 1.0:
                raise ValueError(f"SeparableCost exponents must be >= 1, got {e}")
            terms.append((_column(coef), e))
        if not any(e > 1.0 for _, e in terms):
            raise ValueError("a SeparableCost needs a term with an exponent > 1 (strict "
                             "convexity); a purely linear cost is a linear programme")
        object.__setattr__(self, "terms", tuple(terms))

    @classmethod
    def power(cls, coefficient, exponent: float) -> SeparableCost:
        """One power term: ``phi_i(F) = coefficient[i] * F ** exponent``."""
        return cls(((coefficient, exponent),))

    def scaled(self, weight: float) -> SeparableCost:
        """The cost times ``weight`` (a number > 0)."""
        return SeparableCost(tuple((weight * c, e) for c, e in self.terms))

    def __add__(self, other: SeparableCost) -> SeparableCost:
        return SeparableCost(self.terms + other.terms)

    @property
    def exponents(self) -> tuple[float, ...]:
        return tuple(e for _, e in self.terms)

    def coefficients(self, n: int) -> list:
        """The (n,) SX coefficient of every term (a number broadcast to every muscle)."""
        return [_column(c, n) for c, _ in self.terms]

    def costs(self, F):
        """(n,) SX: ``phi_i(F_i)`` of the (n,) forces ``F`` (N), for ``F >= 0``.

        Integer exponents are exact polynomials; other exponents use ``|F| ** e``.
        """
        n = int(F.numel())
        out = ca.SX.zeros(n)
        for c, e in zip(self.coefficients(n), self.exponents, strict=True):
            out = out + c * power(F, e)
        return out


def power(x, e: float):
    """``x ** e`` written as CasADi evaluates it best: ``x``, ``sq(x)``, an integer power, or
    ``|x| ** e``."""
    if e == 1.0:
        return x
    if e == 2.0:
        return x ** 2
    if e.is_integer():
        return x ** int(e)
    return ca.fabs(x) ** e
