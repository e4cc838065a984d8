"""The criterion interface: what a muscle-recruitment criterion provides.

A criterion is a class derived from :class:`Criterion` with a ``name``, a one-line
``description``, an ``options`` table and a :meth:`Criterion.solve` method. It is registered
through the ``invstat.criteria`` entry-point group (see ``docs/criteria.md``); the built-in
criteria in ``invstat.criteria`` are registered exactly like third-party ones.

Options are keyword-only and declared as a table of :class:`Option` rows, each with a
constraint object (:mod:`invstat.validation`) that checks the value and describes what is
allowed. They are validated once, in ``__init__``, with one message template, and stored
frozen in :attr:`Criterion.params` (a read-only mapping)::

    class MyCriterion(Criterion):
        name = "mine"
        description = "what it minimises"
        options = (Option("p", 2.0, Interval(float, 1, None, closed="neither"),
                          doc="the power"),)

        def solve(self, eq, p):
            ...  # return invstat.Result; self.params["p"] is a float > 1
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from invstat.validation import (
    AnyOf,
    Boolean,
    Constraint,
    FrozenMapping,
    Interval,
    Predicate,
    thaw,
    validate_options,
)

__all__ = ["Criterion", "Option", "is_bool", "is_nonneg_number", "is_positive_int",
           "is_positive_number"]


@dataclass(frozen=True)
class Option:
    """One row of a criterion's option table.

    Parameters
    ----------
    name : str
        The keyword (``--option NAME=VALUE`` on the command line).
    default : Any
        The value when the option is not given; it must satisfy ``check`` (it is converted
        and frozen like a given value).
    check : Constraint or callable
        A constraint object (:class:`~invstat.validation.Interval`,
        :class:`~invstat.validation.StrOptions`, :class:`~invstat.validation.MappingOf`, ...),
        or a plain ``check(value) -> bool`` (then ``allowed`` should say what it accepts; a
        check that raises rejects the value).
    allowed : str, optional
        What is allowed, for messages and ``invstat criteria --options`` (default: the
        constraint's own description, e.g. ``"a number >= 1"``).
    doc : str, optional
        One line for ``invstat criteria --options`` and the docs.

    Examples
    --------
    >>> from invstat.validation import Interval
    >>> opt = Option("p", 2, Interval(float, 1, None), doc="the power of the activations")
    >>> opt.allowed, opt.check(0.5)
    ('a number >= 1', False)
    >>> Option("k", 3, lambda v: v in (1, 3), "1 or 3").constraint.is_satisfied_by(1)
    True
    """

    name: str
    default: Any
    check: Constraint | Callable[[Any], bool]
    allowed: str = ""
    doc: str = ""

    def __post_init__(self):
        if not isinstance(self.check, Constraint):
            object.__setattr__(self, "check",
                               Predicate(self.check, self.allowed or "an accepted value"))
        elif self.allowed and self.allowed != str(self.check):  # the author's own words
            object.__setattr__(self, "check", AnyOf(self.check, description=self.allowed))
        if not self.allowed:
            object.__setattr__(self, "allowed", str(self.check))

    @property
    def constraint(self) -> Constraint:
        """The constraint object that validates this option."""
        assert isinstance(self.check, Constraint)
        return self.check


#: ``true`` or ``false`` (a :class:`~invstat.validation.Boolean` constraint; also callable as
#: ``is_bool(value) -> bool``).
is_bool = Boolean()
#: A finite number > 0 (an :class:`~invstat.validation.Interval`; callable as a predicate).
is_positive_number = Interval(float, 0, None, closed="neither")
#: A finite number >= 0 (an :class:`~invstat.validation.Interval`; callable as a predicate).
is_nonneg_number = Interval(float, 0, None)
#: An integer > 0 (an :class:`~invstat.validation.Interval`; callable as a predicate).
is_positive_int = Interval(int, 1, None)


class Criterion:
    """Base class of every criterion.

    Subclasses set the class attributes and implement :meth:`solve`. Instances are cheap and
    hold only their options; a solve returns a new :class:`invstat.Result`.

    Class attributes
    ----------------
    name : str
        The registered name.
    description : str
        One line.
    options : tuple of Option
        The option table; ``__init__`` accepts exactly these keywords.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    options: ClassVar[tuple[Option, ...]] = ()

    def __init__(self, **options: Any):
        table = self.option_table()
        self._params = validate_options(
            f"criterion {self.name!r}", {o.name: o.constraint for o in table},
            {o.name: o.default for o in table}, options)

    @property
    def params(self) -> FrozenMapping:
        """The validated options, defaults filled in (read-only; numpy scalars converted to
        Python numbers, tables frozen)."""
        return self._params

    @classmethod
    def option_table(cls) -> tuple[Option, ...]:
        """The options this criterion accepts (subclasses may extend a base table)."""
        return cls.options

    def get_params(self) -> dict[str, Any]:
        """The options as plain data (a new dict; tables as dicts), defaults filled in."""
        return thaw(self.params)

    def solve(self, eq, p: np.ndarray):
        """Solve the criterion on the statics ``eq`` at parameter vector ``p``.

        Parameters
        ----------
        eq : invstat.statics.Equilibrium
            Symbolic statics of the model.
        p : (n_p,) float
            Parameter vector (``eq.parameter_vector(plan, params)``).

        Returns
        -------
        invstat.Result
        """
        raise NotImplementedError

    def forces_expression(self, eq):
        """Muscle forces as an explicit CasADi SX expression of ``eq.p``, or None.

        Closed-form criteria (``spring``) return it so that batches and sensitivities can use
        one compiled function; optimisation criteria return None. A hook: the compiled problem
        (:func:`invstat.problem.compile_problem`), ``invstat.sensitivity`` and
        ``invstat.jacobian_batch`` all honour it.
        """
        return None

    def formulate(self, eq):
        """The optimisation problem of this criterion on ``eq`` (a
        :class:`~invstat.problem.formulation.Formulation`), or None.

        A hook: :class:`invstat.OptimisationCriterion` returns its formulation, which the
        compiled problem solves and differentiates; other criteria return None and are solved
        by their own :meth:`solve`.
        """
        return None

    def separable(self, b):
        """The objective as separable muscle costs (an :class:`invstat.SeparableCost`), or None.

        A hook: a criterion whose objective is ``sum_i phi_i(F_i)``, each ``phi_i`` a sum of
        power terms ``c_ij F_i^e_j`` (``e_j >= 1``, one ``e_j > 1``; coefficients SX of
        ``b.p``) returns it, and gets the compiled, certified dual Newton solver for free
        wherever the reactions are eliminated (``docs/criteria.md``); an
        :class:`invstat.OptimisationCriterion` that returns one needs no ``objective``.

        Parameters
        ----------
        b : invstat.Builder
            The problem being built (``b.pcsa``, ``b.fmax``, ``b.stiffness``, ``b.p``).

        Returns
        -------
        invstat.SeparableCost or None
        """
        return None

    def jacobian(self, eq, p: np.ndarray, result, wrt) -> np.ndarray | None:
        """Criterion-specific derivatives ``dF/dp`` of a solution, or None (the default).

        A hook for criteria without a closed form or formulation (or with a better derivative
        than the generic one): ``invstat.sensitivity`` and ``invstat.jacobian_batch`` use it
        when :meth:`forces_expression` is None.

        Parameters
        ----------
        eq : invstat.statics.Equilibrium
        p : (n_p,) float
            The parameter vector of the solution.
        result : invstat.Result
            The solution at ``p``.
        wrt : sequence of str
            Plan keys or model-parameter names.

        Returns
        -------
        (n, len(wrt)) float, N per unit of each parameter, or None
        """
        return None

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({opts})"
