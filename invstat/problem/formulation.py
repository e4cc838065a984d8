"""Optimisation problems as frozen, symbolic statements: :class:`Formulation` and its
:class:`Builder`, and the common options that shape every formulation.

An optimisation criterion (:class:`invstat.OptimisationCriterion`) writes only its objective,
in CasADi, on a :class:`Builder` that already holds the muscle forces ``F``, the equilibrium
and every constraint the common options ask for. The result is a :class:`Formulation`
(decision variables ``x``, the parameter vector ``p = eq.p``, objective, affine equalities,
nonnegative affine inequalities and second-order cones, all CasADi ``SX`` expressions of ``(x,
p)``; no number of the model is baked in), which :func:`invstat.problem.compile_problem`
compiles for a backend (:mod:`invstat.problem.backends`).

Common options (every optimisation criterion takes them)
--------------------------------------------------------
upper_bounds : bool, default False
    Add ``F_i <= Fmax_i = max_stress_i * pcsa_i``.
force_length : bool, default False
    Scale ``Fmax`` (upper bounds and activations) by the active force-length curve at each
    muscle's posed length, for the muscles with an ``optimal_length``
    (:mod:`invstat.statics.pose`).
unilateral : "model", bool, default "model"
    Supports that may only push along each of their directions (``r_kj >= 0``): as the model
    file says (``unilateral = true`` in ``[supports.*]``; the joint normal of a
    ``kind = "eminence"`` support), every support direction (true; the mediolateral guide of an
    eminence support stays two-sided) or none (false).
friction : float or {support: mu}, default {}
    A Coulomb friction cone ``|R_t| <= mu R_n`` at a support (second-order cone). The normal
    ``n`` is the model's *inferior* direction (``-superior`` of ``[frame]``, turned with the
    support's segment): the fossa and eminence push the condyle down, so ``R_n = n . R >= 0``
    and ``R_t`` is the rest of ``R``. A number applies to every support.
backend : "auto", "clarabel", "ipopt", default "auto"
    "auto": the compiled dual Newton solver for separable smooth criteria with the reactions
    eliminated (:mod:`invstat.problem.backends.dual_newton`), the compiled LP solver for a
    linear objective without cones (with ``tie_break="min_norm"``;
    :mod:`invstat.problem.backends.active_set`), else Clarabel when the problem is conic
    (linear or quadratic objective), else Ipopt; a case a compiled solver cannot certify is
    re-solved by the reference backend. "clarabel" or "ipopt" force that reference backend
    for every case.
tie_break : "min_norm", "none", default "min_norm"
    Where the optimum is not unique in ``F``, return the minimum-norm ``F`` among the optimal
    ones (a second-stage solve) and flag the result ``nonunique``.
newton_steps : int or "auto", default "auto"
    Dual Newton steps of the compiled solver (separable criteria, backend "auto"); "auto":
    6 where every cost is quadratic (power terms of exponents 1 and 2: the dual is piecewise
    quadratic and Newton's method ends in a few steps), else 12.

Reactions are eliminated (``G F = h``, see :mod:`invstat.statics`) unless a constraint or the
objective needs them (unilateral supports, friction, ``needs_reactions = True``); then ``x``
holds the reaction scalars too and the full equilibrium ``A_F F + A_R r + w = 0`` is imposed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from invstat.errors import ModelFileError
from invstat.problem.criterion import Option
from invstat.validation import AnyOf, Boolean, Interval, MappingOf, StrOptions

__all__ = ["BLOCK_KINDS", "COMMON_OPTIONS", "RELAXABLE", "Block", "Builder", "Formulation",
           "classify_objective"]

#: Kinds of constraint block: ``zero`` (expr == 0), ``nonneg`` (expr >= 0), ``soc``
#: (``expr = [t; v]`` with ``|v| <= t``).
BLOCK_KINDS = ("zero", "nonneg", "soc")

#: Constraint groups the infeasibility diagnosis can relax, with what they mean.
RELAXABLE = {
    "upper_bounds": "the muscle upper bounds F <= Fmax (max_stress * pcsa)",
    "unilateral": "the unilateral supports (a reaction may only push)",
    "friction": "the friction cone(s) at the supports",
    "tension": "tension only (a muscle cannot push, F >= 0)",
}


#: A friction coefficient: a finite number >= 0.
_FRICTION = Interval(float, 0, None)

#: The option table every optimisation criterion starts from.
COMMON_OPTIONS: tuple[Option, ...] = (
    Option("upper_bounds", False, Boolean(),
           doc="add the upper bounds F <= Fmax = max_stress * pcsa"),
    Option("force_length", False, Boolean(),
           doc="scale Fmax by the active force-length curve at the posed muscle length "
               "(muscles with optimal_length)"),
    Option("unilateral", "model", AnyOf(StrOptions("model"), Boolean(),
                                         description='"model", true or false'),
           doc="supports push only (r >= 0): as in the model file, all, or none"),
    Option("friction", {}, AnyOf(_FRICTION, MappingOf(_FRICTION, key="support"),
                                 description="a number >= 0 or a table {support = mu >= 0}"),
           doc="friction cone |R_t| <= mu R_n at the supports (normal: the model's inferior)"),
    Option("backend", "auto", StrOptions("auto", "clarabel", "ipopt"),
           doc="solver backend (auto: the compiled LP solver for linear objectives, Clarabel "
               "if conic, else Ipopt)"),
    Option("tie_break", "min_norm", StrOptions("min_norm", "none"),
           doc="choice among non-unique optima: minimum |F| (second stage)"),
    # -- the compiled dual Newton solver of separable smooth criteria ---------------------
    Option("newton_steps", "auto", AnyOf(StrOptions("auto"), Interval(int, 1, 200)),
           doc="dual Newton steps of the compiled solver of separable criteria (backend auto; "
               "an uncertified case falls back to the reference backend); auto: 6 for "
               "quadratic costs, else 12"),
)


@dataclass(frozen=True)
class Block:
    """A block of constraints, affine in ``x``.

    Attributes
    ----------
    kind : {"zero", "nonneg", "soc"}
        ``expr == 0``, ``expr >= 0`` elementwise, or ``expr = [t; v]`` in the second-order cone
        ``|v| <= t``.
    expr : (d,) SX
        Expression of ``(x, p)``, affine in ``x``.
    group : str
        What the block is: "equilibrium", "tension", "upper_bounds", "unilateral",
        "friction", "epigraph", "face" or a plug-in's own word; infeasibility diagnosis relaxes
        the groups of :data:`RELAXABLE`.
    labels : tuple of str
        One per row (``zero``/``nonneg``) or one for the cone, e.g. a muscle or support name.
    """

    kind: str
    expr: Any
    group: str
    labels: tuple[str, ...] = ()

    def __post_init__(self):
        if self.kind not in BLOCK_KINDS:
            raise ValueError(f"block kind must be one of {BLOCK_KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class Formulation:
    """One optimisation problem, symbolic in the parameters::

        minimise f(x, p)  subject to every block (affine in x)

    Attributes
    ----------
    criterion : str
    x : (nx,) SX
        Decision variables: muscle forces first, then reaction scalars and any auxiliary
        variables (epigraph ``t``).
    p : (n_p,) SX
        The parameter vector ``eq.p`` (a second stage appends its own parameters after it).
    objective : SX scalar
    blocks : tuple of Block
    force_index : (n,) int
        Where the muscle forces are in ``x`` (model muscle order), N.
    reaction_index : (m,) int or None
        Where the reaction scalars are in ``x`` (``eq.support_columns`` order), N; None when
        they are eliminated (recover them with ``eq.reactions``).
    x0 : (nx,) SX
        Starting point for iterative backends, an expression of ``p``.
    variable_names : tuple of str
    objective_class : {"linear", "quadratic", "smooth"}
        Found from the Hessian: zero, constant in ``x``, or neither.
    separable : SeparableCost or None
        The criterion's separable muscle costs (:meth:`invstat.Criterion.separable`), whose
        sum is ``objective``; None for other objectives.
    """

    criterion: str
    x: Any
    p: Any
    objective: Any
    blocks: tuple[Block, ...]
    force_index: np.ndarray
    reaction_index: np.ndarray | None
    x0: Any
    variable_names: tuple[str, ...]
    objective_class: str = field(default="")
    separable: Any = None

    def __post_init__(self):
        if not self.objective_class:
            object.__setattr__(self, "objective_class", classify_objective(self.objective,
                                                                           self.x))

    @property
    def nx(self) -> int:
        return int(self.x.numel())

    @property
    def eliminated(self) -> bool:
        """True when the reactions are eliminated (``G F = h``)."""
        return self.reaction_index is None

    @property
    def cone_kinds(self) -> frozenset[str]:
        return frozenset(b.kind for b in self.blocks)

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(b.group for b in self.blocks))

    @property
    def conic(self) -> bool:
        """Linear or quadratic objective (cones are always conic): Clarabel can take it."""
        return self.objective_class in ("linear", "quadratic")

    @property
    def equalities(self):
        """(n_eq,) SX: every ``zero`` block stacked (``== 0``), affine in ``x``."""
        z = [b.expr for b in self.blocks if b.kind == "zero"]
        return ca.vertcat(*z) if z else ca.SX(0, 1)

    @property
    def inequalities(self):
        """(n_in,) SX: every ``nonneg`` block stacked (``>= 0``), affine in ``x``."""
        z = [b.expr for b in self.blocks if b.kind == "nonneg"]
        return ca.vertcat(*z) if z else ca.SX(0, 1)

    @property
    def cones(self) -> tuple:
        """Each second-order cone ``[t; v]`` (``|v| <= t``) as an SX, affine in ``x``."""
        return tuple(b.expr for b in self.blocks if b.kind == "soc")

    def forces(self, x) -> np.ndarray:
        """Muscle forces (n,) N from a numeric ``x``."""
        return np.asarray(x, float)[self.force_index]

    def reactions(self, x) -> np.ndarray | None:
        """Reaction scalars (m,) N from a numeric ``x`` (None when eliminated)."""
        if self.reaction_index is None:
            return None
        return np.asarray(x, float)[self.reaction_index]

    def without(self, *groups: str) -> Formulation:
        """The same problem with the blocks of ``groups`` dropped (for diagnosis)."""
        return replace(self, blocks=tuple(b for b in self.blocks if b.group not in groups))

    def with_blocks(self, *blocks: Block, objective=None, p=None) -> Formulation:
        """The same problem with extra blocks (and optionally another objective / ``p``)."""
        obj = self.objective if objective is None else objective
        return replace(self, blocks=self.blocks + tuple(blocks), objective=obj,
                       p=self.p if p is None else p, objective_class="",
                       separable=self.separable if objective is None else None)

    # -- constraint blocks by name ---------------------------------------------------------
    @property
    def block_keys(self) -> tuple[str, ...]:
        """A unique name per block, in block order: its group (``"tension"``), or
        ``"group:label"`` for a group of several one-label blocks (``"friction:condyle_left"``),
        or ``"group#i"``; the keys of :attr:`invstat.Result.multipliers`."""
        groups = [b.group for b in self.blocks]
        keys = []
        for i, b in enumerate(self.blocks):
            key = b.group
            if groups.count(b.group) > 1:
                key = f"{b.group}:{b.labels[0]}" if len(b.labels) == 1 else f"{b.group}#{i}"
            keys.append(key)
        return tuple(k if keys.count(k) == 1 else f"{k}#{i}" for i, k in enumerate(keys))

    @property
    def block_sizes(self) -> tuple[int, ...]:
        """Rows of each block (a cone ``[t; v]`` counts ``1 + len(v)``)."""
        return tuple(int(b.expr.numel()) for b in self.blocks)

    @property
    def n_multipliers(self) -> int:
        """Length of the stacked multiplier vector (every block, block order)."""
        return int(sum(self.block_sizes))

    @property
    def inequality_labels(self) -> tuple[str, ...]:
        """``"group:label"`` of every row of :attr:`inequalities` (``nonneg`` blocks, in order)."""
        return tuple(f"{b.group}:{lab}" for b in self.blocks if b.kind == "nonneg"
                     for lab in (b.labels if len(b.labels) == int(b.expr.numel())
                                 else range(int(b.expr.numel()))))

    def stack_multipliers(self, by_block) -> np.ndarray:
        """(n_multipliers,) float: multipliers given per block (a sequence in block order or a
        mapping by :attr:`block_keys`) stacked in block order."""
        if isinstance(by_block, Mapping):
            by_block = [by_block[k] for k in self.block_keys]
        parts = [np.asarray(v, float).ravel() for v in by_block]
        return np.concatenate(parts) if parts else np.zeros(0)

    def split_multipliers(self, y) -> dict[str, np.ndarray]:
        """``{block key: (d,) float}`` from the stacked vector ``y`` (:meth:`stack_multipliers`)."""
        y = np.asarray(y, float).ravel()
        out, r0 = {}, 0
        for key, d in zip(self.block_keys, self.block_sizes, strict=True):
            out[key] = y[r0:r0 + d]
            r0 += d
        return out

    def kind_multipliers(self, y) -> tuple[np.ndarray, np.ndarray]:
        """``(y_eq, z_in)``: the stacked multipliers ``y`` of the ``zero`` rows
        (:attr:`equalities` order) and of the ``nonneg`` rows (:attr:`inequalities` order)."""
        y = np.asarray(y, float).ravel()
        eq_, in_, r0 = [], [], 0
        for b, d in zip(self.blocks, self.block_sizes, strict=True):
            if b.kind == "zero":
                eq_.append(y[r0:r0 + d])
            elif b.kind == "nonneg":
                in_.append(y[r0:r0 + d])
            r0 += d
        return (np.concatenate(eq_) if eq_ else np.zeros(0),
                np.concatenate(in_) if in_ else np.zeros(0))

    def multipliers_from_kinds(self, y_eq, z_in, cones=None) -> np.ndarray:
        """The stacked vector from ``zero``-row and ``nonneg``-row multipliers (cones from
        ``cones``, a sequence in cone order, else zero): the inverse of
        :meth:`kind_multipliers`."""
        y_eq = np.asarray(y_eq, float).ravel()
        z_in = np.asarray(z_in, float).ravel()
        parts, ie, ii, ic = [], 0, 0, 0
        for b, d in zip(self.blocks, self.block_sizes, strict=True):
            if b.kind == "zero":
                parts.append(y_eq[ie:ie + d])
                ie += d
            elif b.kind == "nonneg":
                parts.append(z_in[ii:ii + d])
                ii += d
            else:
                parts.append(np.asarray(cones[ic], float).ravel() if cones is not None
                             else np.zeros(d))
                ic += 1
        return np.concatenate(parts) if parts else np.zeros(0)


def classify_objective(f, x) -> str:
    """"linear", "quadratic" or "smooth" from the structure of the Hessian of ``f`` in ``x``."""
    H = ca.hessian(f, x)[0]
    if H.nnz() == 0 or (H.is_constant() and float(ca.norm_inf(ca.DM(H))) == 0.0):
        return "linear"
    if not ca.depends_on(H, x):
        return "quadratic"
    return "smooth"


class Builder:
    """What a criterion's :meth:`OptimisationCriterion.objective` works on.

    Attributes
    ----------
    eq : invstat.statics.Equilibrium
    p : SX
        ``eq.p``.
    F : (n,) SX
        Muscle tensions, N.
    r : (m,) SX or None
        Reaction scalars (``eq.support_columns`` order), N, when the formulation keeps them.
    """

    def __init__(self, eq, *, reactions: bool, criterion: str = "this criterion",
                 force_length: bool = False):
        self.eq = eq
        self.force_length = bool(force_length)
        self.criterion = criterion
        self.p = eq.p
        n, m = eq.n_muscles, eq.n_reactions
        self.F = ca.SX.sym("F", n)
        self.r = ca.SX.sym("r", m) if reactions else None
        self._extra: list = []
        self._extra_names: list[str] = []
        self._extra_x0: list = []
        self.blocks: list[Block] = []

    # -- quantities criteria use --------------------------------------------------------
    @property
    def pcsa(self):
        """(n,) SX, cm^2."""
        return self.eq.pcsa

    @property
    def fmax(self):
        """(n,) SX, N: ``max_stress * pcsa`` (times the active force-length factor at the posed
        length when the criterion's ``force_length`` option is on)."""
        return self.eq.fmax_active if self.force_length else self.eq.fmax

    @property
    def stiffness(self):
        """(n,) SX, N/mm (raises :class:`ModelFileError` if a muscle has none)."""
        missing = [n for n, m in self.eq.model.muscles.items() if m.stiffness is None]
        if missing:
            raise ModelFileError(
                f"{self.criterion} needs a stiffness for every muscle; missing for "
                f"{', '.join(missing)}. Add `stiffness = ...` (N/mm) to those [muscles.*] "
                "tables or calibrate them with `invstat calibrate`",
                file=self.eq.model.path or self.eq.model.name or "<model>", table="muscles",
                key="stiffness")
        return self.eq.stiffness

    def springs(self, *, slack_allowed: bool = True) -> tuple[list[int], list[int]]:
        """``(stiff, slack)``: indices of the muscles with and without a ``stiffness``.

        Raises :class:`ModelFileError` when no muscle has one, or (``slack_allowed=False``)
        when any lacks one."""
        slack = [i for i, m in enumerate(self.eq.model.muscles.values()) if m.stiffness is None]
        if len(slack) == self.eq.n_muscles or (slack and not slack_allowed):
            self.stiffness  # noqa: B018 - raises, naming the muscles
        stiff = [i for i in range(self.eq.n_muscles) if i not in slack]
        return stiff, slack

    def reaction_vectors(self) -> dict[str, Any]:
        """``{support: (3,) SX}``: the reaction force each support exerts, N, model frame.

        Only when the builder keeps the reactions (``needs_reactions = True``).
        """
        if self.r is None:
            raise RuntimeError("reaction_vectors() needs needs_reactions = True on the criterion")
        _, comps = self.eq.support_vector_expression(self.r)
        return {name: comps[3 * i:3 * i + 3] for i, name in enumerate(self.eq.model.supports)}

    # -- adding things --------------------------------------------------------------------
    def add_variable(self, name: str, x0=1.0):
        """A new scalar decision variable (e.g. an epigraph ``t``); returns its SX."""
        v = ca.SX.sym(name)
        self._extra.append(v)
        self._extra_names.append(name)
        self._extra_x0.append(ca.SX(x0) if not isinstance(x0, ca.SX) else x0)
        return v

    def add(self, kind: str, expr, group: str, labels=()) -> None:
        """Add a constraint block (see :class:`Block`)."""
        self.blocks.append(Block(kind, ca.vec(ca.SX(expr) if not isinstance(expr, ca.SX)
                                              else expr), group, tuple(labels)))

    # -- freeze ------------------------------------------------------------------------------
    def formulation(self, criterion: str, objective, separable=None) -> Formulation:
        n = self.eq.n_muscles
        parts = [self.F] + ([self.r] if self.r is not None else []) + self._extra
        x = ca.vertcat(*parts)
        names = [f"F[{m}]" for m in self.eq.model.muscles]
        if self.r is not None:
            names += [f"r[{s}][{d}]" for s, d in self.eq.support_columns]
        names += self._extra_names
        m = self.eq.n_reactions if self.r is not None else 0
        x0 = ca.vertcat(ca.SX.ones(n), ca.SX.zeros(m), *self._extra_x0)
        objective = _check_objective(criterion, objective, x, self.p)
        return Formulation(criterion=criterion, x=x, p=self.p, objective=objective,
                           blocks=tuple(self.blocks), force_index=np.arange(n),
                           reaction_index=np.arange(n, n + m) if self.r is not None else None,
                           x0=x0, variable_names=tuple(names), separable=separable)


def _check_objective(criterion: str, f, x, p):
    """The objective as an SX scalar of (x, p) only, or a clear error for plug-in authors."""
    if isinstance(f, (int, float, np.floating, np.integer)):
        f = ca.SX(float(f))
    if not isinstance(f, ca.SX):
        raise TypeError(f"criterion {criterion!r}: objective() must return a casadi SX "
                        f"expression (built from b.F, b.r, b.p, ...), got {type(f).__name__}")
    if f.numel() != 1:
        raise TypeError(f"criterion {criterion!r}: objective() must return a scalar, got shape "
                        f"{f.shape}; sum the terms (casadi.sum1)")
    known = {v.name() for v in ca.symvar(ca.vertcat(x, p))}
    free = sorted({v.name() for v in ca.symvar(f)} - known)
    if free:
        raise TypeError(f"criterion {criterion!r}: the objective uses symbols that are not "
                        f"decision variables or parameters: {', '.join(free)}; create extra "
                        "variables with b.add_variable(name)")
    return f


def unilateral_columns(eq, option="model") -> list[int]:
    """Columns of ``eq.A_R`` whose reaction may only push (``r >= 0``).

    ``option`` is the ``unilateral`` option: ``"model"`` as the file says
    (:attr:`invstat.model.Support.pushes_only`), true for every direction (the mediolateral
    guide of an eminence support stays two-sided), false for none.
    """
    out = []
    for j, (name, d) in enumerate(eq.support_columns):
        s = eq.model.supports[name]
        if option == "model":
            if s.pushes_only[d]:
                out.append(j)
        elif option and (s.kind == "ball" or d == 0):
            out.append(j)
    return out


__all__ += ["unilateral_columns"]
