"""What every backend provides: capabilities, :meth:`Backend.check`, :meth:`Backend.compile`,
and the :class:`Solution` of one parameter vector.

A backend's compiled problem (e.g. :class:`~invstat.problem.backends.clarabel.ClarabelProblem`)
has ``solve(p) -> Solution`` and ``solve_many(P) -> list of Solution`` (one per column of
``P``, reusing the solver's structure). A future backend (a compiled, certified solver) plugs in
the same way: its ``Solution.status`` is ``"optimal"`` only for a certified case, and the
compiled problem re-solves the others with the reference backend.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from invstat.errors import OptionError

__all__ = ["REGISTRY", "Backend", "Solution"]

#: Every backend class by name (filled as the classes are defined).
REGISTRY: dict[str, type[Backend]] = {}


@dataclass(frozen=True)
class Solution:
    """What a backend returns for one parameter vector.

    Attributes
    ----------
    x : (nx,) float
        Decision variables (NaN where the solve gave no usable point).
    status : str
        One of :data:`invstat.status.STATUSES`.
    native_status : str
        The solver's own status word.
    fun : float
        Objective value at ``x`` (the formulation's objective, constants included).
    nit : int
    solve_time : float, s
        Time spent inside the solver.
    kkt_residual : float
        max of the stationarity, primal and complementarity residuals (scaled, see backend).
    solver : str
    message : str
    multipliers : (n_multipliers,) float
        Lagrange multipliers of every constraint block, stacked in the formulation's block
        order (:meth:`~invstat.problem.formulation.Formulation.split_multipliers`), with
        ``grad f = sum_b J_b^T y_b``: nonnegative on ``nonneg`` rows, in the cone on ``soc``
        blocks; NaN where the solve gave no usable point.
    duals : mapping
        The native multipliers (Clarabel ``z``, ``s``; Ipopt ``lam_g``, ``lam_x``).
    """

    x: np.ndarray
    status: str
    native_status: str
    fun: float
    nit: int
    solve_time: float
    kkt_residual: float
    solver: str
    message: str = ""
    multipliers: np.ndarray = field(default_factory=lambda: np.zeros(0))
    duals: dict = field(default_factory=dict)


class Backend:
    """Base class: ``name``, ``capabilities``, :meth:`check`, :meth:`compile`.

    Subclasses register themselves in :data:`REGISTRY` under their ``name``.
    """

    name: ClassVar[str] = ""
    #: objective classes ("linear", "quadratic", "smooth") and block kinds it takes
    capabilities: ClassVar[frozenset[str]] = frozenset()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.name:
            REGISTRY[cls.name] = cls

    def check(self, form) -> None:
        """Raise :class:`OptionError` if this backend cannot take ``form``."""
        need = {form.objective_class} | set(form.cone_kinds)
        missing = sorted(need - self.capabilities)
        if missing:
            alternatives = [b for b, cls in REGISTRY.items()
                            if need <= cls.capabilities and b != self.name]
            fix = (f"use backend={alternatives[0]!r} (option backend, or backend=\"auto\")"
                   if alternatives else "no installed backend takes it")
            what = {"smooth": "a smooth non-quadratic objective", "soc": "second-order cones",
                    "linear": "a linear objective", "quadratic": "a quadratic objective",
                    "zero": "equality constraints", "nonneg": "inequality constraints"}
            raise OptionError(
                f"criterion {form.criterion!r} has "
                f"{' and '.join(what.get(m, m) for m in missing)}, which the {self.name} backend "
                f"cannot take (it takes {', '.join(sorted(self.capabilities))}); {fix}")

    def compile(self, form, **options):
        """The compiled problem of ``form`` for this backend."""
        raise NotImplementedError


def ordered_blocks(form) -> list:
    """The blocks of ``form`` in the row order of a conic solver: zero, nonneg, soc."""
    zero = [b for b in form.blocks if b.kind == "zero"]
    nonneg = [b for b in form.blocks if b.kind == "nonneg"]
    soc = [b for b in form.blocks if b.kind == "soc"]
    return zero + nonneg + soc


__all__ += ["ordered_blocks"]
