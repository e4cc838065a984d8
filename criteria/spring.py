"""``spring``: the secant-stiffness spring model of Pachnicz & Strozyk (2021).

The mandible makes a small rigid displacement ``q = N z`` that the supports allow; each muscle is
a linear spring of secant stiffness ``c_i`` along its line of action, so its tension is
``F_i = c_i e_i`` with elongation ``e_i = -a_i^T q``. Equilibrium of the reduced system gives the
closed form (``G = N^T A_F``, ``h = -N^T w``, ``C = diag(c)``)::

    F = C G^T (G C G^T)^-1 h

For two ball-jointed condyles this is ``F_i = c_i m_i theta`` with ``theta = M_bite / sum c m^2``.
A spring the geometry compresses gets a negative force and a warning. Scaling every stiffness
changes no force, only the displacement.

Option ``finite=True`` solves the same springs for a *finite* rotation about the hinge axis
(exact spring lengths ``F_i = c_i (|o_i - x_i'| - l_i0)``, dead load) with Ipopt, so the size of
the small-displacement error can be seen.

Unilateral supports (``unilateral = true``: the support can only push, ``r >= 0``) make the
small displacement a contact problem: the mandible may lift off a support instead of being
pulled by it. With ``K = A_F C A_F^T`` (the springs' stiffness in the rigid-body twist ``q``)
the equilibrium is the minimum of the potential energy ``q^T K q / 2 - w^T q`` subject to
``A_B^T q = 0`` (bilateral directions held) and ``A_U^T q >= 0`` (a unilateral support point
may only move away from its support), whose KKT conditions are equilibrium with ``r_U >= 0``
and complementarity. The QP has at most 6 unknowns; its active set is found exactly by
enumeration (every support in contact first, then releasing one direction, two, ...), so the
answer is exact to rounding. A load that pulls the mandible off its supports in a direction no
spring resists has no equilibrium: :class:`~invstat.InfeasibleError` naming the supports.

A muscle without a ``stiffness`` (e.g. the jaw openers of ``dynjaw24``) is no spring of the
model: it carries no force (zero stiffness; option ``without_stiffness = "slack"``, the default),
and the result names it (``info["slack"]``); ``without_stiffness = "error"`` refuses such a
model instead. A model where no muscle has a stiffness is refused either way.
"""

from __future__ import annotations

import math
import time
from itertools import combinations

import casadi as ca
import numpy as np

from invstat import (
    Boolean,
    Criterion,
    InfeasibleError,
    ModelFileError,
    Option,
    OptionError,
    Result,
    SolverError,
    StrOptions,
    force_limit_warnings,
    result_from_forces,
)
from invstat import tolerances as tol

#: Rotations beyond this (deg) get a note that the small-displacement assumption is stretched.
SMALL_ROTATION_DEG = 5.0
#: Unilateral support directions beyond this make the exact contact enumeration (2^n active
#: sets) too slow; such models are refused with a clear error.
MAX_UNILATERAL_DIRECTIONS = 16
#: Relative tolerance of the contact conditions (reaction sign, separation sign, KKT residual).
CONTACT_RTOL = 1e-10


class Spring(Criterion):
    """Linear springs of secant stiffness along the muscle lines (the paper's model)."""

    name = "spring"
    description = ("secant-stiffness springs, small rigid displacement (Pachnicz & Strozyk "
                   "2021); finite=true for exact finite rotation")
    options = (
        Option("finite", False, Boolean(),
               doc="solve the finite rotation about the hinge with exact spring lengths (Ipopt)"),
        Option("without_stiffness", "slack", StrOptions("slack", "error"),
               doc="muscles without a stiffness: carry no force (slack) or refuse the model"),
    )

    # -- closed form -------------------------------------------------------------------------
    def _require_stiffness(self, eq) -> None:
        missing = [n for n, m in eq.model.muscles.items() if m.stiffness is None]
        if missing and (len(missing) == eq.n_muscles
                        or self.params["without_stiffness"] == "error"):
            raise ModelFileError(
                f"the spring criterion needs a stiffness for every muscle; missing for "
                f"{', '.join(missing)}. Add `stiffness = ...` (N/mm) to those [muscles.*] tables "
                "or calibrate them with `invstat calibrate MODEL --targets CSV --out FILE`",
                file=eq.model.path or eq.model.name or "<model>", table="muscles",
                key="stiffness")

    @staticmethod
    def _unilateral_columns(eq) -> list[int]:
        """Columns of ``A_R`` whose support only pushes (``unilateral = true``, and the joint
        normal of an eminence support)."""
        return [j for j, (name, d) in enumerate(eq.support_columns)
                if eq.model.supports[name].pushes_only[d]]

    def forces_expression(self, eq):
        """``F(p) = C G^T (G C G^T)^-1 h`` as an SX expression of ``eq.p`` (None with
        ``finite`` or unilateral supports: those are solved case by case)."""
        if self.params["finite"] or self._unilateral_columns(eq):
            return None
        self._require_stiffness(eq)
        C = ca.diag(ca.vertcat(*[eq.stiffness[i] if m.stiffness is not None else ca.SX(0.0)
                                 for i, m in enumerate(eq.model.muscles.values())]))
        K = eq.G @ C @ eq.G.T
        return C @ eq.G.T @ ca.solve(K, eq.h)

    def solve(self, eq, p):
        self._require_stiffness(eq)
        t0 = time.perf_counter()
        if self._unilateral_columns(eq):
            return self._solve_contact(eq, p, t0)
        s = eq.numeric(p)
        c = np.where(np.isnan(s.stiffness), 0.0, s.stiffness)  # no stiffness: slack
        if eq.k == 0:
            F = np.zeros(eq.n_muscles)
            z = np.zeros(0)
        else:
            K = s.G @ (c[:, None] * s.G.T)
            z = -np.linalg.solve(K, s.h)  # q = N z
            F = -c * (s.G.T @ z) + 0.0  # (+0.0 clears negative zeros)
        q = s.N @ z if eq.k else np.zeros(6)
        info = self._displacement_info(eq, p, q, F, c, -(s.G.T @ z) if eq.k else
                                       np.zeros(eq.n_muscles))
        warnings = list(info.pop("_warnings"))
        if self.params["finite"]:
            return self._solve_finite(eq, p, F, info, warnings, t0)
        message = "closed-form solution of the linear spring model"
        if info["slack"]:
            message += ("; muscles without a stiffness carry no force: "
                        + ", ".join(info["slack"]))
        return result_from_forces(
            eq, p, F, criterion=self.name, solver="closed_form",
            solve_time=time.perf_counter() - t0, message=message, warnings=warnings,
            info=info)

    @staticmethod
    def _hinge(eq, p):
        """(point, axis) of the hinge with the axis oriented to the patient's left, or None.

        The one sign convention of every rotation the spring criterion reports
        (``docs/conventions.md``): angles about the hinge axis follow the right-hand rule
        about this axis, so a positive angle opens the mouth (chin down).
        """
        hinge = eq.hinge(p)
        if hinge is None:
            return None
        point, axis = hinge
        if float(axis @ np.asarray(eq.model.frame.left, float)) < 0:
            axis = -axis
        return point, axis + 0.0  # (+0.0 clears negative zeros)

    def _displacement_info(self, eq, p, q, F, c, elongation, with_hinge: bool = True) -> dict:
        theta = q[3:] / eq.L  # rad, model axes
        angle = math.degrees(float(np.linalg.norm(theta)))
        slack = [n for n, m in eq.model.muscles.items() if m.stiffness is None]
        e = np.where(c > 0, F / np.where(c > 0, c, 1.0), elongation)
        info = {
            "translation_mm": q[:3].tolist(),
            "translation_point_mm": eq.c0.tolist(),
            "rotation_deg": (np.degrees(theta) + 0.0).tolist(),
            "rotation_angle_deg": angle,
            "elongation_mm": dict(zip(eq.model.muscles, e.tolist(), strict=True)),
            "slack": slack,
        }
        hinge = self._hinge(eq, p) if with_hinge else None
        warnings = []
        if hinge is not None:
            point, axis = hinge
            # signed opening angle about the left-oriented hinge axis (+ = chin down)
            opening = math.degrees(float(theta @ axis))
            info["hinge_axis"] = axis.tolist()
            info["hinge_point_mm"] = point.tolist()
            info["hinge_opening_deg"] = opening
            info["moment_arms_mm"] = dict(zip(eq.model.muscles,
                                              (eq.numeric(p).G[0] * eq.L).tolist(), strict=True))
        compressed = [n for n, f in zip(eq.model.muscles, F, strict=True)
                      if f < -tol.COMPRESSION_N]
        if compressed:
            warnings.append("compressed spring(s), reported with negative force: "
                            + ", ".join(compressed) + " (the geometry shortens them; a muscle "
                            "cannot push, so treat these as out of the model's validity)")
        if angle > SMALL_ROTATION_DEG:
            warnings.append(f"the 'small' rigid rotation is {angle:.1f} deg; the linear spring "
                            "model assumes small rotations (run with finite=true to see the "
                            "exact-geometry forces)")
        info["compressed"] = compressed
        info["_warnings"] = warnings
        return info

    # -- unilateral supports: contact ----------------------------------------------------------
    def _solve_contact(self, eq, p, t0):
        """The small-displacement spring equilibrium with unilateral supports (module docstring)."""
        s = eq.numeric(p)
        c = np.where(np.isnan(s.stiffness), 0.0, s.stiffness)  # no stiffness: slack
        uni = self._unilateral_columns(eq)
        if len(uni) > MAX_UNILATERAL_DIRECTIONS:
            raise OptionError(
                f"criterion 'spring': at most {MAX_UNILATERAL_DIRECTIONS} unilateral support "
                f"directions are supported, the model has {len(uni)}; make some supports "
                "bilateral (unilateral = false) or use an optimisation criterion")
        q, r, released = _contact_equilibrium(s.A_F, c, s.A_R, s.w, uni)
        names = [f"{n}[{d}]" for n, d in eq.support_columns]
        if q is None:
            pulling = _pulling(eq, p, uni, names)
            raise InfeasibleError(
                "criterion 'spring': the load pulls the mandible off its unilateral supports in "
                "a direction no spring resists, so there is no equilibrium"
                + (f"; with the supports held, {pulling} would pull" if pulling else "")
                + ". Make those supports bilateral (unilateral = false) or add muscles")
        F = -c * (s.A_F.T @ q) + 0.0
        in_contact = not released
        info = self._displacement_info(eq, p, q, F, c, -(s.A_F.T @ q), with_hinge=in_contact)
        warnings = list(info.pop("_warnings"))
        info["released_supports"] = [names[j] for j in released]
        if released:
            warnings.append(
                "unilateral support(s) released: " + ", ".join(names[j] for j in released)
                + " would pull with the supports held, so the mandible lifts off them "
                "(reaction 0; the springs hold it)")
        if self.params["finite"]:
            if released:
                raise InfeasibleError(
                    "criterion 'spring': finite=true rotates the mandible about the hinge of "
                    "its supports, but unilateral support(s) "
                    + ", ".join(names[j] for j in released) + " would pull (the linear contact "
                    "solution lifts off them); use finite=false or make them bilateral")
            return self._solve_finite(eq, p, F, info, warnings, t0)
        message = ("closed-form solution of the linear spring model with unilateral supports"
                   + (f"; released (lifted off): {', '.join(names[j] for j in released)}"
                      if released else "; every support stays in contact"))
        if info["slack"]:
            message += ("; muscles without a stiffness carry no force: "
                        + ", ".join(info["slack"]))
        return result_from_forces(
            eq, p, F, criterion=self.name, solver="closed_form", reaction_scalars=r,
            solve_time=time.perf_counter() - t0, message=message, warnings=warnings,
            info=info)

    # -- finite rotation ---------------------------------------------------------------------
    def _solve_finite(self, eq, p, F_lin, info, warnings, t0):
        hinge = self._hinge(eq, p)
        if hinge is None:
            raise OptionError(
                f"finite=true needs a one-degree-of-freedom hinge (e.g. two ball-jointed "
                f"condyles); this model's supports leave {eq.k} rigid-motion degree(s) of "
                "freedom. Use the linear spring model (finite=false)")
        a, e = hinge
        s = eq.numeric(p)
        stiffness = np.where(np.isnan(s.stiffness), 0.0, s.stiffness)
        phi = ca.SX.sym("phi")
        K = ca.SX(3, 3)
        K[0, 1], K[0, 2], K[1, 0] = -e[2], e[1], e[2]
        K[1, 2], K[2, 0], K[2, 1] = -e[0], -e[1], e[0]
        R = ca.SX.eye(3) + ca.sin(phi) * K + (1 - ca.cos(phi)) * (K @ K)
        energy = ca.SX(0.0)
        lengths = []
        for i in range(eq.n_muscles):
            x = ca.DM(a) + R @ ca.DM(s.insertion[i] - a)
            ell = ca.norm_2(ca.DM(s.origin[i]) - x)
            lengths.append(ell)
            energy += 0.5 * stiffness[i] * (ell - s.line_length[i]) ** 2
        for f, xf in zip(s.load_forces, s.load_points, strict=True):
            x = ca.DM(a) + R @ ca.DM(xf - a)
            energy -= ca.dot(ca.DM(f), x - ca.DM(xf))
        phi0 = math.radians(info["hinge_opening_deg"])  # about e, + = opening
        # scale the objective by the linear model's strain energy so that Ipopt's tolerances
        # are relative (loads of a few mN and of MN converge alike)
        stiff = stiffness > 0
        e_scale = 0.5 * float(np.sum(F_lin[stiff] ** 2 / stiffness[stiff]))
        if not e_scale > 0:  # no load moment: the unloaded position is the solution
            return result_from_forces(
                eq, p, np.zeros(eq.n_muscles), criterion=self.name, solver="closed_form",
                solve_time=time.perf_counter() - t0, warnings=warnings,
                message="no load moment about the hinge: zero rotation, zero forces",
                info={**info, "finite": True, "finite_rotation_deg": 0.0,
                      "linear_rotation_deg": 0.0,
                      "max_relative_difference_from_linear": 0.0,
                      "max_muscle_relative_difference_from_linear": 0.0,
                      "max_muscle_relative_difference_muscle": None})
        # and the variable by the linear rotation: phi = phi_scale * psi, psi ~ 1
        phi_scale = max(abs(phi0), 1e-9)
        psi = ca.SX.sym("psi")
        obj = ca.substitute(energy / e_scale, phi, phi_scale * psi)
        solver = ca.nlpsol("spring_finite", "ipopt", {"x": psi, "f": obj},
                           {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                            "ipopt.tol": 1e-12, "ipopt.max_iter": 200})
        bound = (math.pi / 2) / phi_scale
        sol = solver(x0=math.copysign(1.0, phi0), lbx=-bound, ubx=bound)
        stats = solver.stats()
        ph = float(sol["x"]) * phi_scale
        if not stats["success"]:
            raise SolverError(f"finite-rotation spring: Ipopt did not converge "
                              f"({stats['return_status']}); the linear answer rotates "
                              f"{info['rotation_angle_deg']:.1f} deg")
        f_len = ca.Function("len", [phi], [ca.vertcat(*lengths)])
        F = stiffness * (np.asarray(f_len(ph)).ravel() - s.line_length)
        # equilibrium in the rotated configuration: wrenches at the displaced points
        Rn = np.asarray(ca.Function("R", [phi], [R])(ph))
        ins = a + (s.insertion - a) @ Rn.T
        u = s.origin - ins
        u = u / np.linalg.norm(u, axis=1, keepdims=True)
        A_F = np.vstack([u.T, np.cross(ins - eq.c0, u).T / eq.L])
        lp = a + (s.load_points - a) @ Rn.T
        w = np.zeros(6)
        for f, x in zip(s.load_forces, lp, strict=True):
            w += np.concatenate([f, np.cross(x - eq.c0, f) / eq.L])
        y = -(A_F @ F + w)
        r, *_ = np.linalg.lstsq(s.A_R, y, rcond=None)
        res = float(np.linalg.norm(A_F @ F + s.A_R @ r + w)) / eq.load_scale(p)
        info = dict(info)
        info.update({
            "finite": True,
            "finite_rotation_deg": math.degrees(ph),
            "linear_forces": dict(zip(eq.model.muscles, F_lin.tolist(), strict=True)),
            "linear_rotation_deg": float(np.degrees(phi0)),
            "max_relative_difference_from_linear": float(
                np.max(np.abs(F - F_lin)) / max(np.max(np.abs(F_lin)), 1e-300)),
            **_largest_muscle_change(eq.model.muscles, F, F_lin),
            "elongation_mm": dict(zip(eq.model.muscles,
                                      (np.asarray(f_len(ph)).ravel() - s.line_length).tolist(),
                                      strict=True)),
        })
        warnings = [w_ for w_ in warnings if "finite=true" not in w_]
        compressed = [n for n, f in zip(eq.model.muscles, F, strict=True)
                      if f < -tol.COMPRESSION_N]
        if compressed:
            warnings.append("compressed spring(s) at the finite rotation: " + ", ".join(compressed))
        warnings += force_limit_warnings(tuple(eq.model.muscles), F, s.fmax)
        status = "optimal" if res <= tol.EQUILIBRIUM_RTOL else "optimal_inaccurate"
        support_R = np.array(list(eq.support_vectors(r, p).values()))
        names = list(eq.model.supports)
        return Result(
            criterion=self.name, status=status,
            message=(f"finite hinge opening of {math.degrees(ph):.2f} deg (linear model: "
                     f"{np.degrees(phi0):.2f} deg); exact spring lengths, dead load, "
                     "reactions at the rotated geometry"),
            x=F, muscle_names=tuple(eq.model.muscles), reactions=support_R,
            support_names=tuple(names), load_vectors=s.load_forces,
            load_names=tuple(eq.model.loads), fun=float(sol["f"]) * e_scale,
            nit=int(stats["iter_count"]),
            solver="ipopt", solve_time=time.perf_counter() - t0, residual=res,
            indeterminate=eq.indeterminacy(), warnings=tuple(warnings),
            plan=eq.plan_of(p), pose=eq.pose_of(p), info=info,
            condylar_loads=eq.condylar_loads(p, support_R))


def _largest_muscle_change(names, F, F_lin) -> dict:
    """The largest per-muscle relative change ``|F_i - F_lin,i| / |F_lin,i|`` and its muscle
    (muscles whose linear force is below ``tolerances.COMPRESSION_N`` are left out)."""
    F, F_lin = np.asarray(F, float), np.asarray(F_lin, float)
    ok = np.abs(F_lin) > tol.COMPRESSION_N
    if not ok.any():
        return {"max_muscle_relative_difference_from_linear": 0.0,
                "max_muscle_relative_difference_muscle": None}
    rel = np.where(ok, np.abs(F - F_lin) / np.where(ok, np.abs(F_lin), 1.0), -1.0)
    i = int(np.argmax(rel))
    return {"max_muscle_relative_difference_from_linear": float(rel[i]),
            "max_muscle_relative_difference_muscle": list(names)[i]}


def _contact_equilibrium(A_F, c, A_R, w, unilateral):
    """Twist ``q`` (6,), reaction scalars ``r`` (m,) and the released unilateral columns of the
    spring equilibrium ``K q - A_R r = w`` with ``A_B^T q = 0``, ``A_U^T q >= 0``, ``r_U >= 0``
    and complementarity (``K = A_F diag(c) A_F^T``); ``(None, None, None)`` if there is none.

    Active sets are tried in order of the number of released unilateral columns (none first);
    for each, the KKT system is solved by least squares and accepted when it holds exactly (to
    :data:`CONTACT_RTOL`) with the signs right. Any accepted set is optimal (a convex QP); the
    forces ``-C A_F^T q`` are then unique.
    """
    K = A_F @ (c[:, None] * A_F.T)
    m = A_R.shape[1]
    bilateral = [j for j in range(m) if j not in unilateral]
    scale_w = max(float(np.linalg.norm(w)), 1.0)
    for n_off in range(len(unilateral) + 1):
        for off in combinations(unilateral, n_off):
            active = bilateral + [j for j in unilateral if j not in off]
            A = A_R[:, active]
            k = len(active)
            M = np.block([[K, -A], [A.T, np.zeros((k, k))]])
            rhs = np.concatenate([w, np.zeros(k)])
            sol, *_ = np.linalg.lstsq(M, rhs, rcond=None)
            q, ra = sol[:6], sol[6:]
            scale_q = max(float(np.max(np.abs(q), initial=0.0)), 1e-300)
            scale_r = max(float(np.max(np.abs(ra), initial=0.0)), scale_w)
            if float(np.linalg.norm(M @ sol - rhs)) > CONTACT_RTOL * 1e3 * max(
                    scale_w, float(np.linalg.norm(K, 2)) * scale_q):
                continue
            r = np.zeros(m)
            r[active] = ra
            pos = {j: i for i, j in enumerate(active)}
            if any(r[j] < -CONTACT_RTOL * scale_r for j in unilateral if j in pos):
                continue
            sep = A_R[:, list(off)].T @ q if off else np.zeros(0)
            norms = np.linalg.norm(A_R[:, list(off)], axis=0) if off else np.zeros(0)
            if np.any(sep < -CONTACT_RTOL * scale_q * np.maximum(norms, 1.0)):
                continue
            r[[j for j in unilateral if j in pos]] = np.maximum(
                r[[j for j in unilateral if j in pos]], 0.0)
            return q, r, list(off)
    return None, None, None


def _pulling(eq, p, unilateral, names) -> str:
    """The unilateral reaction columns that pull in the bilateral (all held) solution."""
    s = eq.numeric(p)
    c = np.where(np.isnan(s.stiffness), 0.0, s.stiffness)
    if eq.k == 0:
        F = np.zeros(eq.n_muscles)
    else:
        K = s.G @ (c[:, None] * s.G.T)
        try:
            z = -np.linalg.lstsq(K, s.h, rcond=None)[0]
        except np.linalg.LinAlgError:
            return ""
        F = -c * (s.G.T @ z)
    r = eq.reactions(F, p)
    scale = max(float(np.max(np.abs(r), initial=0.0)), 1.0)
    bad = [f"{names[j]} ({r[j]:.1f} N)" for j in unilateral if r[j] < -CONTACT_RTOL * scale]
    return ", ".join(bad)
