"""Exact derivatives of muscle forces and support reactions with respect to plan and model
parameters.

``invstat.sensitivity(model, criterion, plan=..., params=[...])`` returns a frozen
:class:`Sensitivity`: the Jacobian ``dF/dp`` of every muscle force (and of every support reaction
component) with respect to the chosen parameters, in N per unit of each parameter (N/mm for a
translation or coordinate, N/deg for a rotation), optionally the Hessian, and flags where a
derivative is only one-sided.

Parameters are addressed by name: any osteotomy plan key (``dtr``, ``drot``, ``yaw_right``, ...)
and any model parameter listed by :meth:`invstat.Model.parameters` (``muscles.NAME.insertion.y``,
``muscles.NAME.stiffness``, ``muscles.NAME.pcsa``, ``loads.NAME.magnitude``,
``loads.NAME.point.z``, ...). Internally each is an entry of the one symbolic parameter vector
``eq.p`` of :class:`invstat.statics.Equilibrium`.

How the derivatives are obtained depends on the criterion:

* a criterion with a closed form (``Criterion.forces_expression(eq)`` returns an SX of ``eq.p``,
  e.g. ``spring``: ``F = C G^T (G C G^T)^-1 h``) is differentiated symbolically with
  ``casadi.jacobian`` / ``casadi.hessian``; no singular KKT system is ever formed;
* a criterion that overrides ``Criterion.jacobian`` by that hook;
* optimisation criteria by implicit differentiation of their KKT conditions on the active set
  of the compiled problem's solution (:mod:`invstat.derivatives.optimisation`), with one-sided
  derivatives at degenerate points (see :data:`METHODS`);

the same decision as :func:`invstat.jacobian_batch` (:mod:`invstat.derivatives.dispatch`); a
criterion that offers none raises :class:`~invstat.errors.OptionError`.

The result is a linearisation at one point; :meth:`Sensitivity.predict` turns it into the linear
(Jacobian) or quadratic (Hessian) estimate of the forces after a parameter change, and
:func:`superposition_table` compares those estimates with the paper's summed single differences
and with full re-solves.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

import invstat.statics.checks as checks
from invstat.api import solve
from invstat.condylar import CondylarLoadJacobian, condylar_load_jacobian
from invstat.derivatives.dispatch import differentiate
from invstat.errors import OptionError, PlanError
from invstat.io import write_with
from invstat.model.model import Model, load_model
from invstat.model.parameters import parameter_unit as model_parameter_unit
from invstat.problem.compile import compile_problem
from invstat.problem.criterion import Criterion
from invstat.problem.registry import criterion_with_options
from invstat.statics.equilibrium import equilibrium
from invstat.statics.plan import PLAN_KEYS, PLAN_UNITS, supported_plan_keys
from invstat.statics.pose import POSE_UNITS

__all__ = ["METHODS", "Sensitivity", "parameter_unit", "sensitivity", "superposition_table"]

#: How a derivative was obtained (the ``method`` field of :class:`Sensitivity`).
METHODS = {
    "closed_form": "symbolic differentiation of the criterion's closed form F(p) (CasADi SX)",
    "kkt_active_set": "implicit differentiation of the KKT conditions on the active set at the "
                      "solution (conic criteria, or reactions kept as variables)",
    "kkt_tie_break": "implicit differentiation of the tie-break stage (minimum |F| over the "
                     "optimal set) of a non-unique optimum, on its active set",
    "criterion_jacobian": "the criterion's own jacobian() (reactions: minimum norm)",
}



def _frozen(a) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.array(a, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr


def parameter_unit(name: str) -> str:
    """Unit of a plan key or dotted model-parameter name.

    Examples
    --------
    >>> parameter_unit("dtr"), parameter_unit("drot"), parameter_unit("muscles.a.stiffness")
    ('mm', 'deg', 'N/mm')
    """
    return PLAN_UNITS.get(name) or POSE_UNITS.get(name) or model_parameter_unit(name)


@dataclass(frozen=True)
class Sensitivity:
    """Derivatives of one solution with respect to named parameters (immutable).

    Attributes
    ----------
    criterion : str
        Registered name of the criterion.
    method : str
        Key of :data:`METHODS`: how the derivatives were computed.
    params : tuple of str
        The parameters differentiated, in column order.
    units : tuple of str
        Unit of each parameter (``mm``, ``deg``, ``N``, ``N/mm``, ``cm^2``, ``1``); the
        Jacobian entries are N per that unit.
    values : (q,) float
        The parameters' values at the point of differentiation.
    plan : mapping of str to float
        The full plan at the point (every key).
    muscle_names : tuple of str
    pose : mapping of str to float
        The jaw pose at the point (every pose key; empty if built without one).
    forces : (n,) float, N
        Muscle tensions at the point.
    jacobian : (n, q) float
        ``dF_i / dp_j``, N per unit of ``p_j``.
    hessian : (n, q, q) float or None
        ``d2F_i / dp_j dp_k`` (only if asked for).
    reaction_names : tuple of str
        ``SUPPORT.x|y|z``: components of each support's reaction force on the mandible, model
        frame (minimum-norm split where statically indeterminate).
    reactions : (n_r,) float, N
    reaction_jacobian : (n_r, q) float
    reaction_hessian : (n_r, q, q) float or None
    hessian_diagonal, reaction_hessian_diagonal : (n, q), (n_r, q) float or None
        ``d2F_i / dp_j^2`` only (``hessian="diagonal"``).
    one_sided : (n,) bool
        True where the muscle sits at a degenerate point of the active set (zero force with a
        zero multiplier): its derivative differs on the two sides of the point, and the
        Jacobian row holds NaN there rather than a number that is wrong on one side.
    one_sided_params : mapping of muscle -> tuple of str
        For a one-sided muscle, the parameters whose right and left derivatives differ.
    jacobian_plus, jacobian_minus : (n, q) float or None
        At a degenerate point: the right (parameter increasing) and left (decreasing)
        derivatives of every force; None where the derivative is two-sided everywhere.
    warnings : tuple of str
    info : mapping
        Method-specific extras (e.g. the active set of a conic criterion).
    condylar_load_jacobian : CondylarLoadJacobian or None
        Derivatives of every support's compressive load, magnitude and angle to the joint
        normal (:mod:`invstat.condylar`), by the chain rule from ``reaction_jacobian`` (and
        ``reaction_hessian``), with their determinacy.
    """

    criterion: str
    method: str
    params: tuple[str, ...]
    units: tuple[str, ...]
    values: np.ndarray
    plan: Mapping[str, float]
    muscle_names: tuple[str, ...]
    forces: np.ndarray
    jacobian: np.ndarray
    reaction_names: tuple[str, ...]
    reactions: np.ndarray
    reaction_jacobian: np.ndarray
    hessian: np.ndarray | None = None
    reaction_hessian: np.ndarray | None = None
    hessian_diagonal: np.ndarray | None = None
    reaction_hessian_diagonal: np.ndarray | None = None
    one_sided: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    one_sided_params: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    jacobian_plus: np.ndarray | None = None
    jacobian_minus: np.ndarray | None = None
    warnings: tuple[str, ...] = ()
    info: Mapping[str, Any] = field(default_factory=dict)
    pose: Mapping[str, float] = field(default_factory=dict)
    condylar_load_jacobian: CondylarLoadJacobian | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "pose", MappingProxyType(dict(self.pose)))
        for name in ("values", "forces", "jacobian", "reactions", "reaction_jacobian",
                     "hessian", "reaction_hessian", "hessian_diagonal",
                     "reaction_hessian_diagonal", "jacobian_plus", "jacobian_minus"):
            set_(self, name, _frozen(getattr(self, name)))
        one = np.array(self.one_sided if len(self.one_sided) else
                       np.zeros(len(self.muscle_names), bool), dtype=bool)
        one.setflags(write=False)
        set_(self, "one_sided", one)
        set_(self, "plan", MappingProxyType(dict(self.plan)))
        set_(self, "one_sided_params", MappingProxyType(
            {k: tuple(v) for k, v in dict(self.one_sided_params).items()}))
        set_(self, "info", MappingProxyType(dict(self.info)))
        set_(self, "params", tuple(self.params))
        set_(self, "units", tuple(self.units))
        set_(self, "warnings", tuple(self.warnings))

    # -- views -----------------------------------------------------------------------------
    @property
    def any_one_sided(self) -> bool:
        """True if any muscle's derivative is one-sided."""
        return bool(self.one_sided.any())

    @property
    def jacobian_units(self) -> tuple[str, ...]:
        """Unit of each Jacobian column, unambiguous: ``N/mm``, ``N/deg``, ``N`` (per a
        dimensionless parameter) and ``N per (N/mm)`` for a compound unit (a stiffness), never
        ``N/N/mm``."""
        return tuple("N" if u == "1" else f"N per ({u})" if "/" in u else f"N/{u}"
                     for u in self.units)

    def table(self, *, reactions: bool = False):
        """The Jacobian as a labelled ``pandas.DataFrame`` (rows muscles, columns parameters;
        with ``reactions=True`` the reaction components are appended as rows). Units:
        :attr:`jacobian_units`, N per unit of each column's parameter."""
        import pandas as pd

        df = pd.DataFrame(self.jacobian, index=list(self.muscle_names), columns=list(self.params))
        if reactions:
            df = pd.concat([df, pd.DataFrame(self.reaction_jacobian,
                                             index=list(self.reaction_names),
                                             columns=list(self.params))])
        df.index.name = "force"
        df.columns.name = "parameter"
        return df

    def elasticity(self, *, reactions: bool = False):
        """Elasticities ``d ln F / d ln p = (dF/dp) p / F`` as a labelled ``pandas.DataFrame``.

        The percentage change of each force per percent change of each parameter
        (dimensionless), at the point of differentiation. Undefined (NaN) where the parameter
        is 0 (every plan key at the preoperative plan: use the Jacobian there) or the force is
        (numerically) zero, and where the derivative is one-sided.

        Parameters
        ----------
        reactions : bool
            Append the reaction components as rows.

        Returns
        -------
        DataFrame
            Rows forces (muscles, then reaction components), columns parameters.
        """
        import pandas as pd

        J = self.table(reactions=reactions)
        F = np.concatenate([self.forces, self.reactions]) if reactions else self.forces
        scale = np.max(np.abs(F)) if F.size and np.isfinite(F).any() else 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            ok_f = np.abs(F) > 1e-12 * max(scale, 1e-300)
            ok_p = self.values != 0.0
            out = J.to_numpy() * self.values[None, :] / np.where(ok_f, F, np.nan)[:, None]
        out[:, ~ok_p] = np.nan
        return pd.DataFrame(out, index=J.index, columns=J.columns)

    def _delta(self, delta: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        """Parameter changes as a (q,) vector or a (k, q) matrix (one row per case)."""
        if isinstance(delta, Mapping):
            unknown = sorted(set(delta) - set(self.params))
            if unknown:
                raise PlanError(f"cannot predict a change of {', '.join(unknown)}: the "
                                f"sensitivity was computed for {', '.join(self.params)} only")
            return np.array([float(delta.get(k, 0.0)) for k in self.params])
        if hasattr(delta, "columns"):  # a DataFrame: one case per row, parameters as columns
            frame: Any = delta
            unknown = sorted(set(map(str, frame.columns)) - set(self.params))
            if unknown:
                raise PlanError(f"cannot predict a change of {', '.join(unknown)}: the "
                                f"sensitivity was computed for {', '.join(self.params)} only")
            return np.column_stack([frame[k].to_numpy(float) if k in frame.columns
                                    else np.zeros(len(frame)) for k in self.params])
        d = np.asarray(delta, float)
        if d.ndim == 2 and d.shape[1] == len(self.params):
            return d
        d = d.ravel()
        if d.size != len(self.params):
            raise PlanError(f"expected {len(self.params)} parameter changes "
                            f"({', '.join(self.params)}), got {d.size}")
        return d

    def predict(self, delta, *, order: int = 1, reactions: bool = False):
        """Taylor estimate of the forces after changing the parameters by ``delta``.

        Parameters
        ----------
        delta : mapping of parameter name to change, (q,) float, (k, q) float or DataFrame
            Change from :attr:`values` (parameters not named are unchanged), in their units.
            A (k, q) array or a DataFrame (one case per row, parameters as columns) predicts
            k cases at once.
        order : {1, 2}
            1: ``F + J d`` (Jacobian); 2: ``F + J d + d^T H d / 2`` (needs the Hessian).
        reactions : bool
            Estimate the reaction components instead of the muscle forces.

        Returns
        -------
        pandas.Series or pandas.DataFrame, N
            One change: a Series indexed by muscle (or ``SUPPORT.x|y|z`` reaction component).
            Several: a DataFrame, one row per case (the DataFrame's index, else 0..k-1) and
            one column per force. ``.to_numpy()`` gives the array ((n,) or (k, n)).
        """
        import pandas as pd

        d = self._delta(delta)
        F, J, H = ((self.reactions, self.reaction_jacobian, self.reaction_hessian) if reactions
                   else (self.forces, self.jacobian, self.hessian))
        names = list(self.reaction_names if reactions else self.muscle_names)
        if order not in (1, 2):
            raise OptionError(f"order must be 1 or 2, got {order!r}")
        D = np.atleast_2d(d)
        out = F[None, :] + D @ J.T
        if order == 2:
            if H is None:
                raise OptionError("a quadratic prediction needs the Hessian: call "
                                  "invstat.sensitivity(..., hessian=True)")
            out = out + 0.5 * np.einsum("ijk,cj,ck->ci", H, D, D)
        if d.ndim == 1:
            return pd.Series(out[0], index=pd.Index(names, name="force"), name="force_N")
        index = delta.index if hasattr(delta, "columns") else pd.RangeIndex(len(D), name="case")
        return pd.DataFrame(out, index=index, columns=pd.Index(names, name="force"))

    def to_dict(self, *, elasticity: bool = False) -> dict:
        """JSON-ready dict: ``{"criterion": ..., "jacobian": {muscle: {param: dF_dp}}}`` plus
        ``units`` (:attr:`jacobian_units`), ``method``, ``params``, ``values``, ``plan``,
        ``forces``, ``reaction_jacobian``, ``one_sided`` (muscle -> parameters), ``warnings``,
        ``condylar_load_jacobian`` (``{support: {quantity: {param: d}}}``, see
        :meth:`invstat.CondylarLoadJacobian.to_dict`), when computed ``hessian``
        (``{muscle: {param: {param: d2F}}}``) or ``hessian_diagonal`` and, with
        ``elasticity=True``, ``elasticity`` (``{muscle: {param: d ln F / d ln p}}``,
        :meth:`elasticity`). One-sided and undefined entries are ``null``."""

        def num(x):
            x = float(x)
            return None if not np.isfinite(x) else x

        def nested(names, J):
            return {n: {p: num(J[i, j]) for j, p in enumerate(self.params)}
                    for i, n in enumerate(names)}

        out: dict[str, Any] = {
            "criterion": self.criterion,
            "jacobian": nested(self.muscle_names, self.jacobian),
            "units": dict(zip(self.params, self.jacobian_units, strict=True)),
            "method": self.method,
            "params": list(self.params),
            "values": dict(zip(self.params, map(num, self.values), strict=True)),
            "plan": dict(self.plan),
            "pose": dict(self.pose),
            "forces": dict(zip(self.muscle_names, map(num, self.forces), strict=True)),
            "reaction_jacobian": nested(self.reaction_names, self.reaction_jacobian),
            "one_sided": {m: list(self.one_sided_params.get(m, ()))
                          for m, flag in zip(self.muscle_names, self.one_sided, strict=True)
                          if flag},
            "warnings": list(self.warnings),
        }
        if self.condylar_load_jacobian is not None:
            out["condylar_load_jacobian"] = self.condylar_load_jacobian.to_dict()
        if self.jacobian_plus is not None and self.jacobian_minus is not None:
            Jp, Jm = self.jacobian_plus, self.jacobian_minus
            out["one_sided_jacobian"] = {
                m: {p: {"plus": num(Jp[i, j]), "minus": num(Jm[i, j])}
                    for j, p in enumerate(self.params)}
                for i, m in enumerate(self.muscle_names) if self.one_sided[i]}
        if self.hessian_diagonal is not None:
            out["hessian_diagonal"] = nested(self.muscle_names, self.hessian_diagonal)
        if elasticity:
            out["elasticity"] = nested(self.muscle_names, self.elasticity().to_numpy())
        if self.hessian is not None:
            out["hessian"] = {
                n: {p: {r: num(self.hessian[i, j, k]) for k, r in enumerate(self.params)}
                    for j, p in enumerate(self.params)}
                for i, n in enumerate(self.muscle_names)}
        return out

    def heatmap(self, path: str | Path, *, relative: bool = False, title: str | None = None
                ) -> Path:
        """Write a heatmap PNG of the Jacobian (muscles x parameters), atomically.

        Parameters
        ----------
        path : str or Path
            Output PNG file.
        relative : bool
            Plot ``100 dF_i/dp_j / F_i`` (% per unit) instead of N per unit.
        title : str, optional

        Returns
        -------
        Path
        """
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        J = np.array(self.jacobian, float)
        if relative:
            with np.errstate(divide="ignore", invalid="ignore"):
                J = 100.0 * J / self.forces[:, None]
        vmax = float(np.nanmax(np.abs(J))) if np.isfinite(J).any() else 1.0
        vmax = vmax if vmax > 0 else 1.0
        q, n = len(self.params), len(self.muscle_names)
        fig, ax = plt.subplots(figsize=(2.0 + 1.1 * q, 1.2 + 0.38 * n))
        im = ax.imshow(np.ma.masked_invalid(J), cmap="RdBu_r", vmin=-vmax, vmax=vmax,
                       aspect="auto")
        ax.set_xticks(range(q), [f"{p}\n[{u}]" for p, u in zip(self.params, self.units,
                                                                strict=True)],
                      rotation=30, ha="right", fontsize=8)
        ax.set_yticks(range(n), list(self.muscle_names), fontsize=8)
        for i in range(n):
            for j in range(q):
                txt = "one-sided" if self.one_sided[i] and not np.isfinite(J[i, j]) \
                    else f"{J[i, j]:.3g}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=7)
        fig.colorbar(im, ax=ax, label="% per unit" if relative else "N per unit")
        ax.set_title(title or f"d(force)/d(parameter), criterion {self.criterion}", fontsize=9)
        fig.tight_layout()
        try:
            return write_with(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
        finally:
            plt.close(fig)


def sensitivity(model: str | Path | Model, criterion: str | Criterion = "spring", *,
                plan: Mapping[str, float] | None = None,
                params: Sequence[str] | None = None,
                values: Mapping[str, float] | None = None,
                hessian: bool | str = False,
                options: Mapping[str, Any] | None = None,
                pose: Mapping[str, float] | None = None) -> Sensitivity:
    """Jacobian (and optionally Hessian) of muscle forces and support reactions.

    Parameters
    ----------
    model : str, path or Model
        A model file, a bundled name or a loaded :class:`Model`.
    criterion : str or Criterion, default "spring"
    plan : mapping, optional
        The osteotomy plan at which to differentiate (mm, deg).
    params : sequence of str, optional
        Parameters to differentiate with respect to: plan keys, pose keys (``open``, ``glide``,
        ``gape``) and dotted model-parameter names (see :meth:`Model.parameters`). Default:
        every plan key the model supports.
    values : mapping, optional
        Model-parameter overrides at the point (as ``params`` of :func:`invstat.solve`).
    hessian : bool or "diagonal"
        Also compute the second derivatives; ``"diagonal"``: only ``d2F/dp_j^2``
        (:attr:`Sensitivity.hessian_diagonal`, what the delta method of independent inputs
        needs; about ten times cheaper for a closed form with many parameters).
    options : mapping, optional
        Criterion options.
    pose : mapping, optional
        The jaw pose at which to differentiate (``open`` deg, ``glide`` mm, ``gape`` mm).

    Returns
    -------
    Sensitivity

    Raises
    ------
    PlanError
        An unknown parameter name, a repeated name or a plan key the model cannot apply.
    OptionError
        The criterion offers no exact derivative.
    MechanismError
        The model cannot hold the load at the point.

    Examples
    --------
    >>> import invstat
    >>> s = invstat.sensitivity("default", "spring", params=["dtr"])
    >>> round(float(s.jacobian[0, 0]), 3)  # superficial_masseter_right, N/mm
    2.335
    """
    m = load_model(model)
    crit = criterion_with_options(criterion, options)
    eq = equilibrium(m)
    if params is None:
        params = list(supported_plan_keys(m))
    params = list(params)
    if isinstance(params, str) or not params:
        raise PlanError("params must be a non-empty list of parameter names, e.g. "
                        "['dtr', 'drot', 'muscles.NAME.insertion.y'] (the default, every "
                        "plan key, is empty for a model without osteotomy segments)")
    dup = sorted({p for p in params if params.count(p) > 1})
    if dup:
        raise PlanError(f"parameter(s) named more than once: {', '.join(dup)}")
    idx = eq.validate_params(params)
    p = eq.parameter_vector(plan, values, pose)
    checks.check(eq, p)
    if hessian not in (True, False, "diagonal"):
        raise OptionError(f"hessian must be true, false or 'diagonal', got {hessian!r}")
    d = differentiate(compile_problem(crit, eq), p, idx, hessian)
    if hessian == "diagonal" and "hessian" in d:  # a path without a diagonal-only version
        for full, diag in (("hessian", "hessian_diagonal"),
                           ("reaction_hessian", "reaction_hessian_diagonal")):
            d[diag] = np.einsum("ijj->ij", d.pop(full))
    warnings = list(d.pop("warnings", ()))
    split = d.pop("reaction_split", "minimum_norm")
    compressed = [n for n, f in zip(m.muscles, d["forces"], strict=True) if f < 0]
    if compressed:
        warnings.append("negative (compressed) force at the point for "
                        + ", ".join(compressed))
    s = Sensitivity(
        criterion=crit.name, params=tuple(params),
        units=tuple(parameter_unit(k) for k in params), values=p[idx],
        plan=eq.plan_of(p), pose=eq.pose_of(p),
        muscle_names=tuple(m.muscles), warnings=tuple(warnings), **d)
    loads = eq.condylar_loads(p, np.asarray(s.reactions, float).reshape(-1, 3), split=split)
    return dataclasses.replace(s, condylar_load_jacobian=condylar_load_jacobian(s, loads))


# -- what the derivatives predict ----------------------------------------------------------
def superposition_table(model: str | Path | Model, criterion: str | Criterion = "spring",
                        plans: Sequence[Mapping[str, float]] = (), *,
                        labels: Sequence[str] | None = None,
                        options: Mapping[str, Any] | None = None):
    """Linear and quadratic Taylor estimates of combined plans against the paper's summed
    single differences and the full solve.

    For each plan ``d`` (a combination of several plan keys) and each muscle::

        full       = F(d) - F(0)                                  (re-solve)
        summed     = sum_k [F(d_k e_k) - F(0)]                    (the paper's superposition)
        linear     = J d                                          (Jacobian at the nominal plan)
        quadratic  = J d + d^T H d / 2                            (Hessian at the nominal plan)
        summed_cross = summed + sum_{j != k} d_j d_k H_jk / 2     (the paper's sum, corrected)

    and the errors of the three estimates against ``full``. The summed estimate keeps every
    single-key curve exactly and drops only the mixed terms ``d_j d_k H_jk`` (j != k).

    Parameters
    ----------
    model, criterion, options
        As for :func:`sensitivity`.
    plans : sequence of mappings, or pandas.DataFrame
        The combined plans (plan key -> value); a DataFrame has one row per plan and plan keys
        as columns (other columns are ignored; a string index gives the labels).
    labels : sequence of str, optional
        A name per plan (default ``"dtr=5,drot=-2"`` style).

    Returns
    -------
    pandas.DataFrame
        One row per (plan, muscle): ``plan``, ``muscle``, the plan values, ``F0``, ``full``,
        ``summed``, ``linear``, ``quadratic``, ``summed_cross`` (changes, N), ``err_summed``,
        ``err_summed_cross``, ``err_linear``, ``err_quadratic`` (estimate - full, N),
        ``cross_terms`` (the mixed second-order terms, N), ``full_pct`` (100 full / F0) and
        the errors in percent of ``F0`` (``err_summed_pct``, ``err_summed_cross_pct``,
        ``err_linear_pct``, ``err_quadratic_pct``).
    """
    import pandas as pd

    m = load_model(model)
    crit = criterion_with_options(criterion, options)
    if hasattr(plans, "iterrows"):  # a DataFrame of plans (one row per case)
        frame: Any = plans
        import pandas.api.types as ptypes

        if labels is None and not ptypes.is_numeric_dtype(frame.index):
            labels = [str(i) for i in list(frame.index)]
        plans = [{k: float(v) for k, v in row.items() if k in PLAN_KEYS}
                 for _, row in frame.iterrows()]
    plans = [dict(pl) for pl in plans]
    keys = [k for k in PLAN_KEYS if any(abs(pl.get(k, 0.0)) > 0 for pl in plans)]
    if not keys:
        raise PlanError("superposition_table needs at least one plan with a non-zero key")
    if labels is None:
        labels = [",".join(f"{k}={pl[k]:g}" for k in PLAN_KEYS if pl.get(k)) for pl in plans]
    sens = sensitivity(m, crit, params=keys, hessian=True)
    F0 = np.asarray(solve(m, crit).x)
    single_cache: dict[tuple[str, float], np.ndarray] = {}

    def single(k, v):
        if (k, v) not in single_cache:
            single_cache[(k, v)] = np.asarray(solve(m, crit, plan={k: v}).x) - F0
        return single_cache[(k, v)]

    rows = []
    for label, pl in zip(labels, plans, strict=True):
        d = np.array([float(pl.get(k, 0.0)) for k in keys])
        full = np.asarray(solve(m, crit, plan=pl).x) - F0
        summed = sum((single(k, float(pl[k])) for k in keys if pl.get(k)), np.zeros_like(F0))
        lin = sens.predict(d, order=1).to_numpy() - sens.forces
        quad = sens.predict(d, order=2).to_numpy() - sens.forces
        H = sens.hessian
        assert H is not None  # asked for above
        off = np.einsum("ijk,j,k->i", H, d, d) - np.einsum("ijj,j,j->i", H, d, d)
        for i, name in enumerate(m.muscles):
            rows.append({"plan": label, "muscle": name, **{k: float(pl.get(k, 0.0))
                                                           for k in keys},
                         "F0": F0[i], "full": full[i], "summed": summed[i], "linear": lin[i],
                         "quadratic": quad[i], "summed_cross": summed[i] + 0.5 * off[i],
                         "err_summed": summed[i] - full[i],
                         "err_summed_cross": summed[i] + 0.5 * off[i] - full[i],
                         "err_linear": lin[i] - full[i], "err_quadratic": quad[i] - full[i],
                         "cross_terms": 0.5 * off[i], "full_pct": 100.0 * full[i] / F0[i],
                         "err_summed_pct": 100.0 * (summed[i] - full[i]) / F0[i],
                         "err_linear_pct": 100.0 * (lin[i] - full[i]) / F0[i],
                         "err_quadratic_pct": 100.0 * (quad[i] - full[i]) / F0[i],
                         "err_summed_cross_pct": 100.0 * (summed[i] + 0.5 * off[i] - full[i])
                         / F0[i]})
    return pd.DataFrame(rows)
