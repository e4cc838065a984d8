"""Symbolic equilibrium of a model in CasADi, with the support reactions eliminated.

Everything is an ``casadi.SX`` expression of one parameter vector ``p``::

    p = [plan values (PLAN_KEYS order, mm / deg) ; pose values (POSE_KEYS order, deg / mm) ;
         model parameters (Model.parameters() order)]

so osteotomy plans, jaw poses and model parameters can be displaced and differentiated alike.
The plan moves the segments (:mod:`invstat.statics.plan`), then the pose moves the whole
mandible (:mod:`invstat.statics.pose`); with a zero pose every expression is the unposed one
bit for bit.

Wrenches are 6-vectors ``[force ; moment / L]`` about the reference point ``c0`` (the centroid of
the support points) with the moment rows divided by ``L = REFERENCE_LENGTH_MM`` (100 mm) so that
both halves are in N. Equilibrium of the mandible is ``A_F F + A_R r + w = 0``.

The reactions are eliminated by projecting onto ``N``, an orthonormal basis of the null space of
``A_R^T`` (the rigid motions the supports allow)::

    G F = h,   G = N^T A_F,   h = -N^T w

For two ball-jointed condyles ``N`` is the rotation about the intercondylar axis and ``G F = h`` is
the moment balance about that axis. ``N`` is made smooth in ``p`` by projecting a basis found at the
nominal parameters, ``N0``, with the projector onto the complement of ``range(A_R)`` (computed from
a maximal independent subset of the support columns) and orthonormalising. Reactions are
recovered with the minimum norm; the part of them in ``null(A_R)`` (e.g. equal and opposite axial
forces at two ball joints) is statically indeterminate in a rigid model.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

import invstat.statics.checks as checks
from invstat import tolerances as tol
from invstat.condylar import CondylarLoads
from invstat.errors import ModelFileError, PlanError, PoseError
from invstat.model.model import Model
from invstat.model.parameters import check_parameters
from invstat.statics import determinacy
from invstat.statics.plan import (
    PLAN_KEYS,
    apply_motion,
    check_plan_keys,
    segment_motions,
    transform_points,
    validate_plan,
)
from invstat.statics.pose import (
    POSE_KEYS,
    active_force_length,
    nearest_segment,
    pose_geometry,
    pose_motion,
    validate_pose,
)

__all__ = ["Equilibrium", "NumericStatics", "equilibrium"]


def _cross(a, b):
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                      a[0] * b[1] - a[1] * b[0])


@dataclass(frozen=True)
class NumericStatics:
    """The statics evaluated at one parameter vector (numpy arrays).

    Attributes
    ----------
    A_F : (6, n) float
        Unit-tension wrenches of the muscles (columns).
    A_R : (6, m) float
        Wrenches of the support directions (columns).
    w : (6,) float
        Total load wrench.
    N : (6, k) float
        Orthonormal basis of null(A_R^T).
    G : (k, n) float
    h : (k,) float
    stiffness, pcsa, fmax, line_length : (n,) float
    fmax_active : (n,) float, N
        ``fmax`` scaled by the active force-length curve at the posed length (muscles with an
        ``optimal_length``; the others keep ``fmax``).
    insertion, origin : (n, 3) float, mm
        Displaced insertions and (fixed) origins.
    load_forces : (n_loads, 3) float, N
    load_points : (n_loads, 3) float, mm
    support_points : (n_supports, 3) float, mm
    """

    A_F: np.ndarray
    A_R: np.ndarray
    w: np.ndarray
    N: np.ndarray
    G: np.ndarray
    h: np.ndarray
    stiffness: np.ndarray
    pcsa: np.ndarray
    fmax: np.ndarray
    line_length: np.ndarray
    insertion: np.ndarray
    origin: np.ndarray
    load_forces: np.ndarray
    load_points: np.ndarray
    support_points: np.ndarray
    fmax_active: np.ndarray


class Equilibrium:
    """Symbolic statics of one model (see the module docstring).

    Build it with :func:`equilibrium` (cached per model). Attributes are CasADi ``SX``
    expressions of :attr:`p`.

    Attributes
    ----------
    model : Model
    p : (n_p,) SX
        Parameter vector ``[plan ; pose ; model parameters]``.
    p_names : list of str
        Name of each entry of ``p``: plan keys, pose keys, then ``Model.parameters()`` names.
    p0 : (n_p,) float
        Nominal values: zero plan, zero pose and the model's own numbers.
    n_fixed : int
        Number of plan and pose entries; the model parameters start at ``p[n_fixed]``.
    pose : dict of SX
        The mandible's pose motion (:func:`invstat.statics.pose.pose_motion`).
    A_F, A_R, w, N, G, h : SX
        As in the module docstring; shapes (6, n), (6, m), (6,), (6, k), (k, n), (k,).
    stiffness, pcsa, fmax, line_length : (n,) SX
    support_columns : list of (support name, direction index)
        The meaning of each column of ``A_R`` (and each reaction scalar).
    k : int
        Number of rigid-motion degrees of freedom the supports leave (1 for two ball condyles).
    c0 : (3,) float, mm
        Reference point of the moments.
    L : float, mm
        Reference length dividing the moment rows.
    """

    def __init__(self, model: Model, *, reference_length: float = tol.REFERENCE_LENGTH_MM):
        self.model = model
        self.L = float(reference_length)
        params = model.parameters()
        self.n_fixed = len(PLAN_KEYS) + len(POSE_KEYS)
        self.p_names = list(PLAN_KEYS) + list(POSE_KEYS) + list(params)
        self.p0 = np.concatenate([np.zeros(self.n_fixed), np.fromiter(params.values(), float)])
        self.p = ca.SX.sym("p", len(self.p_names))
        self._index = {name: i for i, name in enumerate(self.p_names)}
        self.c0 = model.midline_point()
        self._build()

    # -- helpers ---------------------------------------------------------------------------
    def index(self, name: str) -> int:
        """Position of a plan key or model parameter in :attr:`p`.

        Raises
        ------
        PlanError
            For an unknown name, listing the plan keys and the form of model parameter names.
        """
        try:
            return self._index[name]
        except KeyError:
            raise PlanError(
                f"unknown parameter {name!r}; valid names are the plan keys "
                f"({', '.join(PLAN_KEYS)}), the pose keys ({', '.join(POSE_KEYS)}) and model "
                f"parameters such as {', '.join(self.p_names[self.n_fixed:self.n_fixed + 3])}"
                ", ... (`invstat params MODEL` lists them all)") from None

    def _vec(self, prefix: str):
        return ca.vertcat(*[self.p[self._index[f"{prefix}.{a}"]] for a in "xyz"])

    def _scalar(self, name: str, default=np.nan):
        i = self._index.get(name)
        return self.p[i] if i is not None else ca.SX(default)

    def wrench(self, point, force):
        """6-vector ``[f ; (x - c0) x f / L]`` of a force at a point (SX)."""
        return ca.vertcat(force, _cross(point - ca.DM(self.c0), force) / self.L)

    # -- build -----------------------------------------------------------------------------
    def _build(self) -> None:
        m = self.model
        pivots = {n: self._vec(f"segments.{n}.pivot") for n, s in m.segments.items()
                  if s.pivot is not None}
        self.motions = segment_motions(m, [self.p[i] for i in range(len(PLAN_KEYS))], pivots)
        self._build_pose()
        posed = self.posed

        cols, ins, org, ell = [], [], [], []
        for mu in m.muscles.values():
            o = self._vec(f"muscles.{mu.name}.origin")
            x = posed(apply_motion(self.motions[mu.segment],
                                   self._vec(f"muscles.{mu.name}.insertion")))
            d = o - x
            length = ca.norm_2(d)
            cols.append(self.wrench(x, d / length))
            ins.append(x)
            org.append(o)
            ell.append(length)
        self.A_F = ca.horzcat(*cols)
        self.insertion = ca.horzcat(*ins).T
        self.origin = ca.horzcat(*org).T
        self.line_length = ca.vertcat(*ell)
        self.pcsa = ca.vertcat(*[self._scalar(f"muscles.{n}.pcsa") for n in m.muscles])
        self.fmax = ca.vertcat(*[self._scalar(f"muscles.{n}.max_stress")
                                 * self._scalar(f"muscles.{n}.pcsa") for n in m.muscles])
        self.stiffness = ca.vertcat(*[self._scalar(f"muscles.{n}.stiffness")
                                      for n in m.muscles])
        self.has_stiffness = all(mu.stiffness is not None for mu in m.muscles.values())
        scale = []
        for i, mu in enumerate(m.muscles.values()):
            if mu.optimal_length is None:
                scale.append(ca.SX(1.0))
            else:
                scale.append(active_force_length(
                    self.line_length[i], self._scalar(f"muscles.{mu.name}.optimal_length"),
                    self._scalar(f"muscles.{mu.name}.tendon_ratio")))
        self.fmax_active = self.fmax * ca.vertcat(*scale)

        rcols, self.support_columns, spts = [], [], []
        #: the rotation turning each support's directions: the plan's for a ball; none for an
        #: eminence support (skull surfaces); the pose never turns them
        self.support_rotation = {s.name: (self.motions[s.segment][0] if s.kind == "ball"
                                          else ca.DM.eye(3)) for s in m.supports.values()}
        #: a column shared by several supports: ``{(support, j): [supports sharing it]}``
        #: (the mediolateral guides of eminence supports on one mediolateral line, whose split
        #: is statically indeterminate: one reaction, reported split equally)
        self.column_shares: dict[tuple[str, int], list[str]] = {}
        for s in m.supports.values():
            R = self.support_rotation[s.name]
            x = posed(apply_motion(self.motions[s.segment],
                                   self._vec(f"supports.{s.name}.point")))
            spts.append(x)
            for j, dvec in enumerate(s.directions):
                owner = _shared_guide(m, s, j, self.column_shares)
                if owner is not None:
                    self.column_shares[(owner, j)].append(s.name)
                    continue
                rcols.append(self.wrench(x, R @ ca.DM(dvec)))
                self.support_columns.append((s.name, j))
                if s.kind == "eminence" and j == 1:
                    self.column_shares[(s.name, j)] = [s.name]
        self.column_shares = {c: v for c, v in self.column_shares.items() if len(v) > 1}
        self.A_R = ca.horzcat(*rcols)
        self.support_points = ca.horzcat(*spts).T

        w = ca.SX.zeros(6)
        lf, lp = [], []
        for ld in m.loads.values():
            R = self.pose["R"] @ self.motions[ld.segment][0]
            x = posed(apply_motion(self.motions[ld.segment], self._vec(f"loads.{ld.name}.point")))
            d = self._vec(f"loads.{ld.name}.direction")
            f = self._scalar(f"loads.{ld.name}.magnitude") * (R @ (d / ca.norm_2(d)))
            w += self.wrench(x, f)
            lf.append(f)
            lp.append(x)
        self.w = w
        self.load_forces = ca.horzcat(*lf).T if lf else ca.SX.zeros(0, 3)
        self.load_points = ca.horzcat(*lp).T if lp else ca.SX.zeros(0, 3)

        # reaction elimination, with structure fixed at the nominal parameters
        f_AR = ca.Function("A_R", [self.p], [self.A_R])
        AR0 = np.asarray(f_AR(self.p0), float)
        _, rr, piv = scipy.linalg.qr(AR0, pivoting=True, mode="economic")
        diag = np.abs(np.diag(rr)) if rr.size else np.zeros(0)
        rank = int(np.sum(diag > tol.RANK_RTOL * max(diag.max(initial=0.0), 1.0)))
        self.rank = rank
        self.independent_columns = sorted(piv[:rank].tolist())
        self._check_support_conditioning(AR0)
        self.k = 6 - rank
        U, _, _ = np.linalg.svd(AR0)
        N0 = U[:, rank:]
        if self.k == 1:
            # reproducible sign: a hinge axis points to the patient's RIGHT (-left), so that
            # elevator (closing) moment arms are positive; otherwise largest entry positive
            rot = N0[3:, 0]
            lft = np.asarray(m.frame.left)
            if np.linalg.norm(rot) > 1e-9 and abs(rot @ lft) > 1e-9:
                N0 = N0 * -np.sign(rot @ lft)
            else:
                N0 = N0 * np.sign(N0[np.argmax(np.abs(N0[:, 0])), 0])
        B = self.A_R[:, self.independent_columns]
        if rank:
            P = ca.SX.eye(6) - B @ ca.solve(B.T @ B, B.T)
        else:
            P = ca.SX.eye(6)
        Ns: list = []
        for j in range(self.k):  # Gram-Schmidt on the projected nominal basis
            v = P @ ca.DM(N0[:, j])
            for u in Ns:
                v = v - (u.T @ v) * u
            Ns.append(v / ca.norm_2(v))
        self.N = ca.horzcat(*Ns) if Ns else ca.SX.zeros(6, 0)
        self.G = self.N.T @ self.A_F
        self.h = -self.N.T @ self.w
        # minimum-norm reaction recovery: r = A_R^T (A_R A_R^T + N N^T)^-1 (projected residual)
        self._M = self.A_R @ self.A_R.T + self.N @ self.N.T

        self._last: tuple[bytes, NumericStatics] | None = None
        self._residual_fns: dict[bool, ca.Function] = {}
        self._nominal_lines: np.ndarray | None = None
        self._support_R = ca.Function(
            "support_R", [self.p], [ca.vertcat(*[self.support_rotation[s.name]
                                                 for s in m.supports.values()])])
        self._numeric = ca.Function(
            "statics", [self.p],
            [self.A_F, self.A_R, self.w, self.N, self.G, self.h, self.stiffness, self.pcsa,
             self.fmax, self.line_length, self.insertion, self.origin, self.load_forces,
             self.load_points, self.support_points, self.fmax_active])
        self._pose_fn = ca.Function("pose", [self.p], [self.pose["R"], self.pose["centre"],
                                                       self.pose["t"], self.pose["open_deg"],
                                                       self.pose["glide_mm"]])

    def _build_pose(self) -> None:
        """The pose motion of the whole mandible (identity where the model has no condyles)."""
        m = self.model
        geo = self.pose_geometry = pose_geometry(m)
        n = len(PLAN_KEYS)
        values = [self.p[n + i] for i in range(len(POSE_KEYS))]
        if geo.condyles is None:
            self.pose = {"R": ca.SX.eye(3), "centre": ca.SX.zeros(3), "t": ca.SX.zeros(3),
                         "open_deg": ca.SX(0.0), "glide_mm": ca.SX(0.0)}
            return
        how, right, left = geo.condyles
        if how == "supports":
            cr, cl = (apply_motion(self.motions[m.supports[nm].segment],
                                   self._vec(f"supports.{nm}.point")) for nm in (right, left))
        else:
            cr, cl = (apply_motion(self.motions[nearest_segment(m, m.landmarks[nm])],
                                   ca.DM(m.landmarks[nm])) for nm in (right, left))
        inf = None
        if geo.infradentale is not None and geo.infradentale_segment is not None:
            inf = apply_motion(self.motions[geo.infradentale_segment], ca.DM(geo.infradentale))
        self.pose = pose_motion(values, geo, cr, cl, inf)

    def posed(self, x):
        """``x + (R - I)(x - centre) + t``: a (plan-moved) mandibular point after the pose
        (exactly ``x`` for a zero pose)."""
        P = self.pose
        return x + (P["R"] - ca.DM.eye(3)) @ (x - P["centre"]) + P["t"]

    def _check_support_conditioning(self, AR0: np.ndarray) -> None:
        """Refuse supports whose independent directions are nearly dependent (smallest singular
        value below ``SUPPORT_RCOND`` of the largest): the reactions would be ill-conditioned
        and the solves singular in floating point."""
        B = AR0[:, self.independent_columns]
        if B.shape[1] < 2:
            return
        _, sv, vt = np.linalg.svd(B, full_matrices=False)
        if sv[-1] >= tol.SUPPORT_RCOND * sv[0]:
            return
        v = vt[-1]
        cols = [self.support_columns[self.independent_columns[i]] for i in
                np.flatnonzero(np.abs(v) > 0.1 * np.abs(v).max())]
        names = ", ".join(f"{n} direction {self.model.supports[n].directions[d]}"
                          for n, d in cols)
        raise ModelFileError(
            f"the support directions {names} are nearly dependent (relative singular value "
            f"{sv[-1] / sv[0]:.2g}, below {tol.SUPPORT_RCOND:g}): together they hold almost "
            "the same motion twice. Remove one of them or make them clearly independent",
            file=self.model.path or f"<model {self.model.name}>", table="supports",
            key="directions")

    # -- public API ------------------------------------------------------------------------
    @property
    def n_muscles(self) -> int:
        return len(self.model.muscles)

    @property
    def n_reactions(self) -> int:
        return len(self.support_columns)

    def parameter_vector(self, plan: Mapping[str, float] | None = None,
                         params: Mapping[str, float] | None = None,
                         pose: Mapping[str, float] | None = None) -> np.ndarray:
        """Numeric ``p`` for a plan, optional model-parameter overrides and a jaw pose.

        Parameters
        ----------
        plan : mapping of plan key to float, optional
        params : mapping of model parameter name to float, optional
            Checked by the model file's rules (:func:`invstat.model.parameters.check_parameters`:
            finite, at most 1e9 in magnitude, > 0 for pcsa/length/stiffness/max_stress, >= 0
            for magnitudes, load directions not zero).
        pose : mapping of pose key to float, optional
            ``open`` (deg), ``glide`` (mm) or ``gape`` (mm); see :mod:`invstat.statics.pose`.

        Returns
        -------
        (n_p,) float
        """
        values = validate_plan(plan, self.model)
        posed = validate_pose(pose, self.model)
        p = self.p0.copy()
        for i, key in enumerate(PLAN_KEYS):
            p[i] = values[key]
        for i, key in enumerate(POSE_KEYS):
            p[len(PLAN_KEYS) + i] = posed[key]
        if not params:
            return p
        if not isinstance(params, Mapping):
            raise PlanError(f"params must be a mapping of parameter names to numbers, got "
                            f"{type(params).__name__} (`invstat params MODEL` lists the names)")
        for name in params:
            if name in PLAN_KEYS:
                raise PlanError(f"{name!r} is a plan key; pass it in the plan, not in params")
            if name in POSE_KEYS:
                raise PlanError(f"{name!r} is a pose key; pass it in the pose, not in params")
            self.index(name)
        checked = check_parameters(params, dict(zip(self.p_names, p, strict=True)))
        for name, value in checked.items():
            p[self._index[name]] = value
        return p

    def plan_of(self, p) -> dict[str, float]:
        """``{plan key: value}`` of a parameter vector (every key)."""
        return {k: float(p[i]) for i, k in enumerate(PLAN_KEYS)}

    def pose_of(self, p) -> dict[str, float]:
        """``{pose key: value}`` of a parameter vector (every key)."""
        n = len(PLAN_KEYS)
        return {k: float(p[n + i]) for i, k in enumerate(POSE_KEYS)}

    def split(self, p) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
        """``(plan, pose, params)`` of a parameter vector: the non-zero plan and pose keys and
        the model parameters that differ from the model's own values (the arguments that
        rebuild ``p`` with :meth:`parameter_vector`)."""
        p = np.asarray(p, float)
        plan = {k: v for k, v in self.plan_of(p).items() if v != 0.0}
        pose = {k: v for k, v in self.pose_of(p).items() if v != 0.0}
        params = {self.p_names[j]: float(p[j]) for j in range(self.n_fixed, p.size)
                  if p[j] != self.p0[j]}
        return plan, pose, params

    def move_points(self, p, segment: str, points) -> np.ndarray:
        """Points of a segment moved by the plan and then the pose of ``p`` (numeric; e.g. a
        mesh), exactly as the statics move the model's points.

        Parameters
        ----------
        p : (n_p,) float
        segment : str
        points : (k, 3) float, mm, model frame

        Returns
        -------
        (k, 3) float, mm, model frame
        """
        x = transform_points(self.model, self.plan_of(p), segment, points)
        T = self.pose_transform(p)
        R, c, t = (np.asarray(T[k], float) for k in ("R", "centre", "t"))
        if not t.any() and np.array_equal(R, np.eye(3)):
            return x
        return x + (x - c) @ (R - np.eye(3)).T + t

    def pose_transform(self, p) -> dict[str, np.ndarray | float]:
        """The numeric pose motion at ``p``: ``R`` (3, 3), ``centre`` (3,) mm, ``t`` (3,) mm
        (``x -> x + (R - I)(x - centre) + t``), and the total ``open_deg`` and ``glide_mm``
        (those of a gape included)."""
        R, c, t, a, g = self._pose_fn(np.asarray(p, float))
        return {"R": np.asarray(R, float), "centre": np.asarray(c, float).ravel(),
                "t": np.asarray(t, float).ravel(), "open_deg": float(a), "glide_mm": float(g)}

    def numeric(self, p: ArrayLike) -> NumericStatics:
        """Evaluate the statics at ``p`` (numpy arrays, see :class:`NumericStatics`).

        The last evaluation is cached (a solve asks for the same ``p`` several times).
        """
        pa = np.asarray(p, float)
        key = pa.tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        out = [np.asarray(v, float) for v in self._numeric(pa)]
        A_F, A_R, w, N, G, h, c, pcsa, fmax, ell, ins, org, lf, lp, sp, fa = out
        for a in out:
            a.setflags(write=False)
        ns = NumericStatics(A_F=A_F, A_R=A_R, w=w.ravel(), N=N.reshape(6, self.k),
                            G=G.reshape(self.k, self.n_muscles), h=h.reshape(self.k),
                            stiffness=c.ravel(),
                            pcsa=pcsa.ravel(), fmax=fmax.ravel(), line_length=ell.ravel(),
                            insertion=ins.reshape(-1, 3), origin=org.reshape(-1, 3),
                            load_forces=lf.reshape(-1, 3), load_points=lp.reshape(-1, 3),
                            support_points=sp.reshape(-1, 3), fmax_active=fa.ravel())
        self._last = (key, ns)
        return ns

    def reactions(self, F, p=None):
        """Minimum-norm reaction scalars balancing muscle forces ``F``.

        Parameters
        ----------
        F : (n,) SX or float array
            Muscle tensions.
        p : (n_p,) float, optional
            If given, evaluate numerically and return a numpy array; else return SX in ``p``.

        Returns
        -------
        (m,) SX or float
            One scalar per column of ``A_R`` (see :attr:`support_columns`).
        """
        if p is not None:
            s = self.numeric(p)
            y = -(s.A_F @ np.asarray(F, float) + s.w)
            y = y - s.N @ (s.N.T @ y)
            M = s.A_R @ s.A_R.T + s.N @ s.N.T
            return s.A_R.T @ np.linalg.solve(M, y)
        y = -(self.A_F @ F + self.w)
        y = y - self.N @ (self.N.T @ y)
        return self.A_R.T @ ca.solve(self._M, y)

    def support_vectors(self, r: Sequence[float], p: Sequence[float]) -> dict[str, np.ndarray]:
        """Reaction force (3-vector, N, model frame) of each support from reaction scalars."""
        out = {name: np.zeros(3) for name in self.model.supports}
        allR = np.asarray(self._support_R(np.asarray(p, float)))
        Rs = {name: allR[3 * i:3 * i + 3] for i, name in enumerate(self.model.supports)}
        for (name, j), rj in zip(self.support_columns, np.asarray(r, float), strict=True):
            share = self.column_shares.get((name, j), [name])
            for nm in share:
                d = Rs[nm] @ np.asarray(self.model.supports[nm].directions[j])
                out[nm] = out[nm] + (rj / len(share)) * d
        return out

    def support_vector_expression(self, r) -> tuple[list[str], ca.SX]:
        """Reaction force components of every support from reaction scalars, symbolically.

        Parameters
        ----------
        r : (m,) SX
            One scalar per column of ``A_R`` (see :attr:`support_columns`).

        Returns
        -------
        names : list of str
            ``"SUPPORT.x"``, ``"SUPPORT.y"``, ``"SUPPORT.z"`` for each support in model order.
        components : (3 n_supports,) SX
            The matching components (N, model frame), support directions turned by the plan.
        """
        col = {c: i for i, c in enumerate(self.support_columns)}
        names, comps = [], []
        owner = {nm: c for c, share in self.column_shares.items() for nm in share}
        for name, s in self.model.supports.items():
            R = self.support_rotation[name]
            vec = ca.SX.zeros(3)
            for j, d in enumerate(s.directions):
                c = (name, j) if (name, j) in col else owner[name]
                vec += r[col[c]] / len(self.column_shares.get(c, [name])) * (R @ ca.DM(d))
            for a, axis in enumerate("xyz"):
                names.append(f"{name}.{axis}")
                comps.append(vec[a])
        return names, ca.vertcat(*comps) if comps else ca.SX.zeros(0)

    def condylar_loads(self, p, reactions, *, split: str = "minimum_norm") -> CondylarLoads:
        """The condylar load of every support (:mod:`invstat.condylar`) at ``p``.

        Parameters
        ----------
        p : (n_p,) float
        reactions : (n_supports, 3) float, N, model frame
            Force each support exerts on the mandible.
        split : {"minimum_norm", "criterion", "solver"}
            How the statically indeterminate part of the reactions was chosen.
        """
        return determinacy.condylar_loads(self, p, reactions, split=split)

    @property
    def nominal_lines(self) -> np.ndarray:
        """(n, 3) float: unit lines of action ``(origin - insertion) / length`` at :attr:`p0`."""
        if self._nominal_lines is None:
            s0 = self.numeric(self.p0)
            lines = (s0.origin - s0.insertion) / s0.line_length[:, None]
            lines.setflags(write=False)
            self._nominal_lines = lines
        return self._nominal_lines

    def load_scale_expression(self):
        """SX scalar of :attr:`p`: max(sum of load magnitudes, 1 N), the scale of relative
        residuals."""
        nl = self.load_forces.shape[0]
        total = (sum(ca.norm_2(self.load_forces[i, :].T) for i in range(nl)) if nl
                 else ca.SX(0.0))
        return ca.fmax(total, 1.0)

    def residual_expression(self, F, r=None):
        """The relative equilibrium residual ``|A_F F + A_R r + w| / load_scale``, symbolically.

        This is the one definition of the residual of invstat (``Result.residual``, batch
        diagnostics, the status downgrade to ``optimal_inaccurate``).

        Parameters
        ----------
        F : (n,) SX
            Muscle tensions, N.
        r : (m,) SX, optional
            Reaction scalars (:attr:`support_columns` order), N; default: the minimum-norm
            reactions balancing ``F`` (:meth:`reactions`).

        Returns
        -------
        SX scalar of ``F``, ``r`` and :attr:`p`
        """
        if r is None:
            r = self.reactions(F)
        res = self.A_F @ F + self.A_R @ r + self.w
        return ca.norm_2(res) / self.load_scale_expression()

    def residual_function(self, reactions: bool = True) -> ca.Function:
        """The residual as a ``casadi.Function``: ``(p, F, r) -> residual`` (``reactions``) or
        ``(p, F) -> residual`` with minimum-norm reactions (built once)."""
        key = bool(reactions)
        fn = self._residual_fns.get(key)
        if fn is None:
            F = ca.SX.sym("F", self.n_muscles)
            if reactions:
                r = ca.SX.sym("r", self.n_reactions)
                fn = ca.Function("residual", [self.p, F, r], [self.residual_expression(F, r)])
            else:
                fn = ca.Function("residual", [self.p, F], [self.residual_expression(F)])
            self._residual_fns[key] = fn
        return fn

    def residual(self, F, r, p) -> float:
        """Equilibrium residual ``|A_F F + A_R r + w|`` relative to the load (max(total, 1 N));
        ``r=None``: the minimum-norm reactions (see :meth:`residual_expression`)."""
        p = np.asarray(p, float)
        F = np.asarray(F, float)
        if r is None:
            return float(self.residual_function(False)(p, F))
        return float(self.residual_function(True)(p, F, np.asarray(r, float)))

    def load_scale(self, p) -> float:
        """max(sum of load magnitudes, 1 N): the scale of relative residuals."""
        s = self.numeric(p)
        return max(float(np.sum(np.linalg.norm(s.load_forces, axis=1))), 1.0)

    def indeterminacy(self) -> str | None:
        """A sentence on the statically indeterminate part of the reactions, or None."""
        if not hasattr(self, "_indeterminacy"):
            parts = [self._describe_indeterminacy()]
            for share in self.column_shares.values():
                parts.append(f"the mediolateral reaction of {' and '.join(share)} (one line of "
                             "action) is statically indeterminate in a rigid model: it is "
                             "reported split equally")
            self._indeterminacy = "; ".join(t for t in parts if t) or None
        return self._indeterminacy

    def _describe_indeterminacy(self) -> str | None:
        m = self.n_reactions
        if m <= self.rank:
            return None
        AR0 = np.asarray(self.numeric(self.p0).A_R)
        _, _, vt = np.linalg.svd(AR0)
        null = vt[self.rank:].T  # (m, m - rank)
        parts = []
        for j in range(null.shape[1]):
            v = null[:, j]
            big = [f"{name}[{d}]" for (name, d), x in zip(self.support_columns, v, strict=True)
                   if abs(x) > 1e-6]
            parts.append(" and ".join(big))
        axis = ""
        if len(self.model.supports) == 2:
            a, b = (np.asarray(s.point) for s in self.model.supports.values())
            e = (b - a) / max(np.linalg.norm(b - a), 1e-12)
            axis = f" (along the line through both supports, direction {np.round(e, 4).tolist()})"
        return (f"{m - self.rank} reaction component(s) are statically indeterminate in a rigid "
                f"model{axis}: equal and opposite parts of {'; '.join(parts)} balance each other; "
                "the minimum-norm split is reported")

    def check_geometry(self, p) -> None:
        """Raise :class:`PlanError` if a plan (or parameter override) makes the statics
        undefined (:func:`invstat.statics.checks.check_geometry`)."""
        checks.check_geometry(self, p)

    def check_mechanism(self, p, *, rtol: float = tol.RANK_RTOL) -> None:
        """:func:`invstat.statics.checks.check`: the geometry, then :class:`MechanismError` if
        the muscles cannot hold every motion the supports allow (a zero or rank-deficient
        ``G``)."""
        checks.check_geometry(self, p)
        checks.check_mechanism(self, p, rtol=rtol)

    def hinge(self, p) -> tuple[np.ndarray, np.ndarray] | None:
        """For a one-degree-of-freedom model: (point on the axis, unit axis direction)."""
        if self.k != 1:
            return None
        s = self.numeric(p)
        twist = s.N[:, 0]
        omega = twist[3:] / self.L
        v = twist[:3]
        if np.linalg.norm(omega) < 1e-12:
            return None
        e = omega / np.linalg.norm(omega)
        point = self.c0 + np.cross(omega, v) / np.dot(omega, omega)
        return point, e

    def validate_params(self, names: Sequence[str]) -> list[int]:
        """Indices of parameter names, checking plan keys against the model's segments
        (:func:`invstat.statics.plan.check_plan_keys`) and pose keys against its pose data."""
        check_plan_keys(self.model, names)
        for name in names:
            if name in POSE_KEYS and (why := self.pose_geometry.missing(name)) is not None:
                raise PoseError(f"{why}, which the model does not have")
        return [self.index(name) for name in names]


def _shared_guide(model: Model, s, j: int, shares: Mapping[tuple[str, int], list[str]]
                  ) -> str | None:
    """The earlier eminence support whose mediolateral guide (direction ``j == 1``) is the same
    constraint as ``s``'s: parallel guides on one mediolateral line (nominal geometry), so the
    two reactions cannot be told apart; None otherwise."""
    if s.kind != "eminence" or j != 1:
        return None
    d = np.asarray(s.directions[1], float)
    for name, _ in shares:
        other = model.supports[name]
        e = np.asarray(other.directions[1], float)
        gap = np.subtract(s.point, other.point)
        scale = max(float(np.linalg.norm(gap)), 1.0)
        if (np.linalg.norm(np.cross(d, e)) < 1e-9
                and np.linalg.norm(np.cross(gap, d)) <= 1e-9 * scale):
            return name
    return None


_CACHE: OrderedDict[int, tuple[Model, Equilibrium]] = OrderedDict()
_CACHE_SIZE = 32


def equilibrium(model: Model) -> Equilibrium:
    """The :class:`Equilibrium` of a model, built once per model object (LRU of 32 models)."""
    hit = _CACHE.get(id(model))
    if hit is not None and hit[0] is model:
        _CACHE.move_to_end(id(model))
        return hit[1]
    eq = Equilibrium(model)
    _CACHE[id(model)] = (model, eq)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return eq
