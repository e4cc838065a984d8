"""The one geometry-and-mechanism check of a parameter vector, exact and as a compiled screen.

:func:`check` is what :func:`invstat.solve`, :func:`invstat.sensitivity` and every batch path
apply to a case before solving it:

* geometry (:func:`check_geometry`): a muscle whose insertion is moved onto its origin has no
  line of action, one moved past it (its line turned by more than 90 degrees from the nominal
  one) would pull the other way, and non-finite statics have no answer: :class:`PlanError`
  naming the plan and the muscle (batch status ``"plan_error"``);
* mechanism (:func:`check_mechanism`): the muscles cannot resist every motion the supports
  allow (``G`` rank-deficient: e.g. the only muscle's line passes through the hinge axis):
  :class:`MechanismError` naming the free motion (batch status ``"mechanism"``).

Batches evaluate :func:`screen_expression` for every case, a CasADi scalar of ``eq.p`` that is
0 unless the case is near or past one of the limits; only cases with a non-zero screen are
checked exactly (:func:`reject`), so a batch rejects exactly the cases ``invstat.solve``
refuses, with the same status and message, and never returns the huge finite forces of a
singular closed form.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from invstat import status as st
from invstat import tolerances as tol
from invstat.errors import InvstatError, MechanismError, PlanError
from invstat.statics.plan import PLAN_KEYS
from invstat.statics.pose import POSE_KEYS

if TYPE_CHECKING:  # pragma: no cover
    from invstat.statics.equilibrium import Equilibrium

__all__ = ["check", "check_geometry", "check_mechanism", "describe_change", "reject",
           "screen_expression"]


def describe_change(eq: Equilibrium, p) -> str:
    """``"the plan dtr=5, drot=-2"`` / ``"the pose open=10"`` / ``"the parameter values ..."``
    for error messages."""
    p = np.asarray(p, float)
    changed = [(n, float(v)) for n, v, v0 in zip(eq.p_names, p, eq.p0, strict=True) if v != v0]
    if not changed:
        return "the model's nominal geometry"
    plan = [f"{n}={v:g}" for n, v in changed if n in PLAN_KEYS]
    pose = [f"{n}={v:g}" for n, v in changed if n in POSE_KEYS]
    other = [f"{n}={v:g}" for n, v in changed if n not in PLAN_KEYS and n not in POSE_KEYS]
    parts = []
    if plan:
        parts.append("the plan " + ", ".join(plan))
    if pose:
        parts.append("the pose " + ", ".join(pose))
    if other:
        parts.append("the parameter values " + ", ".join(other[:4])
                     + (", ..." if len(other) > 4 else ""))
    return " with ".join(parts)


def check_geometry(eq: Equilibrium, p) -> None:
    """Raise :class:`PlanError` if a plan (or parameter override) makes the statics undefined.

    Parameters
    ----------
    eq : Equilibrium
    p : (n_p,) float
        Parameter vector.
    """
    nominal = eq.nominal_lines
    s = eq.numeric(p)
    what = describe_change(eq, p)
    for i, name in enumerate(eq.model.muscles):
        ell = float(s.line_length[i])
        if not ell >= tol.COINCIDENT_MM:
            raise PlanError(
                f"{what} would move the insertion of muscle {name!r} onto its origin "
                f"(line length {ell:.3g} mm); a muscle needs a line of action: use a smaller "
                "displacement or check the muscle's origin and insertion")
        u = (s.origin[i] - s.insertion[i]) / ell
        cosang = float(np.clip(u @ nominal[i], -1.0, 1.0))
        if cosang < 0.0:
            raise PlanError(
                f"{what} would move the insertion of muscle {name!r} past its origin: its "
                f"line of action turns by {np.degrees(np.arccos(cosang)):.1f} deg (more than "
                "90) and the muscle would pull the other way; use a smaller displacement")
    for label, arr in (("muscle wrenches", s.A_F), ("support wrenches", s.A_R),
                       ("load wrench", s.w), ("reduced equilibrium", s.G), ("", s.h)):
        if not np.all(np.isfinite(arr)):
            raise PlanError(f"{what} would make the {label or 'reduced equilibrium'} "
                            "non-finite; check the plan and parameter values")


def check_mechanism(eq: Equilibrium, p, *, rtol: float = tol.RANK_RTOL) -> None:
    """Raise :class:`MechanismError` if the muscles cannot hold every motion the supports allow.

    A singular value of ``G`` (``k x n``) at or below ``max(rtol * max|A_F|, 1e-12)``, or fewer
    muscles than free motions, is a mechanism. The message names the free motion (as a rotation
    axis or a translation) and, for a hinge, the moment arms. Assumes :func:`check_geometry`
    passed.
    """
    s = eq.numeric(p)
    if eq.k == 0:
        return
    U, sv, _ = np.linalg.svd(s.G, full_matrices=True)
    scale = max(float(np.abs(s.A_F).max(initial=0.0)), 1e-300)
    ok = sv > max(rtol * scale, 1e-12)
    if ok.size == eq.k and ok.all():
        return
    bad = U[:, -1] if ok.size < eq.k else U[:, int(np.argmin(sv))]
    twist = s.N @ bad
    rot = twist[3:] / np.linalg.norm(twist[3:]) if np.linalg.norm(twist[3:]) > 1e-12 else None
    what = (f"a rotation about axis {np.round(rot, 3).tolist()}" if rot is not None
            else f"a translation along {np.round(twist[:3] / np.linalg.norm(twist[:3]), 3)}")
    arms = ""
    if eq.k == 1:
        arms = ("; moment arms about that axis (mm): "
                + ", ".join(f"{n} {g * eq.L:.3g}" for n, g in zip(eq.model.muscles, s.G[0],
                                                                 strict=True)))
    raise MechanismError(
        f"the model is a mechanism: the supports ({', '.join(eq.model.supports)}) leave "
        f"{what} that no muscle can resist{arms}. Add a support or a muscle with a moment "
        "about that axis, or check the muscle and support coordinates")


def check(eq: Equilibrium, p) -> None:
    """Geometry, then mechanism: what every solve applies to a case (see the module docstring).

    Raises
    ------
    PlanError
        The plan or parameter values make the statics undefined.
    MechanismError
        The supports and muscles cannot hold the load.
    """
    check_geometry(eq, p)
    check_mechanism(eq, p)


def _sum(terms):
    """The sum of SX scalars with the constant ones added first (so they fold to one number
    when fixed parameters are substituted as constants)."""
    const, var = 0.0, []
    for t in terms:
        if t.is_constant():
            const += float(t)
        else:
            var.append(t)
    out = ca.SX(const) if (const or not var) else var.pop(0)
    for t in var:
        out = out + t
    return out


def screen_expression(eq: Equilibrium, forces=None, p=None):
    """SX scalar: 0 unless the case may fail :func:`check` (then a positive count).

    The count is the number of muscles whose line length is below ``tolerances.COINCIDENT_MM``
    (plus ``tolerances.GEOMETRY_SCREEN_MARGIN``), plus the number whose ``(origin - insertion)
    . u0`` (``u0`` the nominal unit line of action; negative exactly when the line turns by more
    than 90 degrees) is below the margin, plus 1 if the sum of ``forces`` (else of the line
    lengths) is not finite, plus 1 if ``G`` may be rank-deficient: for ``k = 1``, ``|G|^2 <=
    rtol^2 B`` with ``B = n + sum_j |x_j - c0|^2 / L^2 >= |A_F|_F^2 >= max|A_F|^2`` (``x_j``
    the insertions), so no mechanism :func:`check_mechanism` finds escapes; for ``k > 1`` the
    same bound on ``det(G G^T) / trace(G G^T)^(k-1)``, a lower bound of the smallest
    eigenvalue of ``G G^T``. Comparisons, sums and products only; cases it flags are checked
    exactly (:func:`reject`).

    Parameters
    ----------
    eq : Equilibrium
    forces : (n,) SX, optional
        The forces of a closed form (already in terms of ``p`` when ``p`` is given).
    p : (n_p,) SX, optional
        What to put for ``eq.p`` (e.g. the varied entries with the fixed ones as constants):
        the screen is then an expression of ``p``'s symbols, its constant parts folded.
    """
    ins, d, ell, G = eq.insertion, eq.origin - eq.insertion, eq.line_length, eq.G
    if p is not None:
        ins, d, ell, G = ca.substitute([ins, d, ell, G], [eq.p], [p])
    u0 = eq.nominal_lines
    margin = tol.GEOMETRY_SCREEN_MARGIN
    short = tol.COINCIDENT_MM * (1.0 + margin) + margin
    n = eq.n_muscles
    terms = []
    for i in range(n):
        terms += [ell[i] < short, ca.dot(d[i, :].T, ca.DM(u0[i])) < margin]
    total = _sum([(forces if forces is not None else ell)[i] for i in range(n)])
    terms.append(ca.logic_not(ca.fabs(total) <= 1e300))  # NaN and +-inf fail "<="
    if eq.k:
        # |A_F|_F^2 = sum_j (1 + |(x_j - c0) x u_j|^2 / L^2) <= n + sum_j |x_j - c0|^2 / L^2,
        # cheaper than the moment rows themselves (the forces need G, not A_F)
        c0 = ca.DM(eq.c0).T
        arm2 = _sum([ca.sumsqr(ins[i, :] - c0) for i in range(n)])
        thr2 = ca.fmax(tol.RANK_RTOL ** 2 * (n + arm2 / eq.L ** 2), 1e-24) * (1.0 + 1e-6)
        if eq.k == 1:
            low = _sum([G[0, j] ** 2 for j in range(n)])
            bound = thr2
        else:
            M = G @ G.T
            tr = ca.trace(M)
            low = ca.det(M)
            # det <= lambda_min * trace^(k-1); 1e-12 trace^k covers the rounding of det
            bound = thr2 * tr ** (eq.k - 1) + 1e-12 * tr ** eq.k
        terms.append(ca.logic_not(low > bound))  # NaN is flagged too
    return _sum(terms)


def reject(eq: Equilibrium, P: np.ndarray, suspect: np.ndarray) -> dict[int, tuple[str, str]]:
    """Apply :func:`check` to the ``suspect`` columns of ``P``.

    Parameters
    ----------
    eq : Equilibrium
    P : (n_p, c) float
        Parameter vectors of the cases (columns).
    suspect : (c,) bool
        The cases to check (e.g. a non-zero :func:`screen_expression`).

    Returns
    -------
    dict of int to (status, message)
        For each rejected case: ``"plan_error"`` or ``"mechanism"`` and the message of the
        error ``invstat.solve`` raises for it (``"PlanError: ..."``).
    """
    out: dict[int, tuple[str, str]] = {}
    for i in np.flatnonzero(suspect):
        try:
            check(eq, P[:, i])
        except InvstatError as exc:
            out[int(i)] = (st.status_of_error(exc), st.error_message(exc))
    return out
