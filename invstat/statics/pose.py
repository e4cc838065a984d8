"""Jaw poses: the rigid motion of the whole (post-operative) mandible relative to the skull.

A pose is a mapping of the keys below to numbers (missing keys are 0). The plan moves the
segments first (:mod:`invstat.statics.plan`); the pose then moves the whole mandible::

    x -> x + (R - I) (x - c_right) + s g

``R`` is the rotation by the opening angle about the intercondylar axis (the line through the
two condyle centres after the plan, oriented to the patient's left so that a positive angle
opens the mouth, chin down), ``c_right`` the right condyle centre, ``g`` the eminence path
(unit, forward and down) and ``s`` the glide: the rotation first, then the glide. Every
mandibular point (insertions, supports, loads, landmarks, the mesh) moves; load directions turn
with ``R``; muscle origins (skull, and the hyoid held at its rest position) and the joint
directions of ``kind = "eminence"`` supports (skull surfaces) stay.

=========  ====  ================================================================================
key        unit  motion
=========  ====  ================================================================================
``open``   deg   rotation about the intercondylar axis, positive = opening (chin down)
``glide``  mm    translation along the eminence path ``g`` (forward and down)
``gape``   mm    incisal opening: the distance the ``infradentale`` landmark moves; mapped to
                 ``open = theta`` and ``glide = k theta`` (the coupling below)
=========  ====  ================================================================================

``open`` and ``glide`` given together with ``gape`` are added to the angle and glide of the
coupling (the incisal opening is then no longer ``gape``); derivatives with respect to ``open``
and ``glide`` at a gape pose are those of such extra motions.

The condyle centres are the two support points when the model has exactly two supports, else
the ``condyle_centre_right`` / ``condyle_centre_left`` landmarks. The eminence path is the mean
of the supports' eminence paths (``eminence_angle`` in ``[supports.*]``); with
different angles on the two sides a rigid mandible cannot translate along both, so it takes
their mean (normalised).

Gape coupling
    ``glide = k * open`` with ``k = GLIDE_PER_DEGREE`` = 20.5 mm / 39.1 deg = 0.524 mm/deg: the
    mean condylar translation and ramus rotation at maximum mouth opening of 29 healthy men
    (Muto & Kanazawa 1996, J Oral Maxillofac Surg 54:970-974, doi:10.1016/s0278-2391(96)90394-8;
    women: 18.1 mm / 36.3 deg =
    0.499 mm/deg). A linear coupling spreads the translation evenly over the opening; real
    condyles translate little in the first millimetres and more later (Travers et al. 2000,
    Arch Oral Biol 45:267-275). ``gape`` is solved for ``open`` by Newton's method on
    ``|d(open)| = gape`` (``d`` the displacement of infradentale), unrolled in the symbolic
    statics, so derivatives with respect to ``gape`` are exact. ``gape`` is at most
    ``MAX_GAPE_MM`` = 50 mm (a typical maximum mouth opening; mean 46.6 mm straight-line
    incisor excursion in Travers et al. 2000). A model file may set both numbers in a
    ``[pose]`` table (``glide_per_degree``, ``max_gape``).

Force-length scaling
    With a criterion's ``force_length = true`` the maximum force of every muscle that has an
    ``optimal_length`` is ``Fmax * f(l)`` at its posed length ``l``, with the Gaussian active
    force-length curve of Thelen (2003, J Biomech Eng 125:70-77)
    ``f = exp(-(lf - 1)^2 / gamma)``, ``gamma = FORCE_LENGTH_GAMMA = 0.45``, on the normalised
    fibre length ``lf = (l - r L0) / ((1 - r) L0)`` (``L0 = optimal_length``, ``r =
    tendon_ratio``, rigid tendon, as ArtiSynth's Peck muscle does).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from invstat.errors import PoseError
from invstat.model.model import model_from_dict
from invstat.model.parameters import ValueRule
from invstat.statics.plan import keyed_values

__all__ = ["FORCE_LENGTH_GAMMA", "GAPE_NEWTON_STEPS", "GLIDE_PER_DEGREE", "MAX_GAPE_MM",
           "POSE_KEYS", "POSE_RULES", "POSE_UNITS", "PoseGeometry", "active_force_length",
           "nearest_segment", "on_eminence", "pose_coupling", "pose_geometry", "pose_motion",
           "validate_pose"]

#: Every pose key, in the order of the pose part of the parameter vector.
POSE_KEYS: tuple[str, ...] = ("open", "glide", "gape")
#: Unit of each pose key.
POSE_UNITS: dict[str, str] = {"open": "deg", "glide": "mm", "gape": "mm"}
#: What each pose value must be (a gape is an opening: >= 0).
POSE_RULES: dict[str, ValueRule] = {"open": ValueRule("deg"), "glide": ValueRule("mm"),
                                    "gape": ValueRule("mm", 0.0)}
#: mm of glide per degree of opening in the gape coupling (Muto & Kanazawa 1996, men).
GLIDE_PER_DEGREE = 20.5 / 39.1
#: Largest gape (mm) accepted unless the model's ``[pose] max_gape`` says otherwise.
MAX_GAPE_MM = 50.0
#: Width of the Gaussian active force-length curve (Thelen 2003).
FORCE_LENGTH_GAMMA = 0.45
#: Newton steps of the gape -> open solve (quadratic convergence: 1e-15 mm from a linear guess).
GAPE_NEWTON_STEPS = 8



@dataclass(frozen=True)
class PoseGeometry:
    """What a model offers the pose keys (numbers at the model's nominal values).

    Attributes
    ----------
    condyles : (str, str) or None
        How the intercondylar axis is found: ``("supports", right, left)`` names or
        ``("landmarks", ...)``; None when the model has neither.
    path : (3,) float or None, unit
        The eminence path (mean of the supports' eminence paths), None without eminence data.
    infradentale : (3,) float or None, mm
    infradentale_segment : str or None
        The segment whose plan motion the landmark follows (that of the nearest model point).
    glide_per_degree : float, mm/deg
    max_gape : float, mm
    """

    condyles: tuple[str, str, str] | None
    path: np.ndarray | None
    infradentale: np.ndarray | None
    infradentale_segment: str | None
    glide_per_degree: float
    max_gape: float

    def missing(self, key: str) -> str | None:
        """Why ``key`` cannot be applied to the model (a sentence), or None."""
        need = []
        if self.condyles is None:
            need.append("two condyles (exactly two supports, or the landmarks "
                        "condyle_centre_right and condyle_centre_left) for the "
                        "intercondylar axis")
        if key in ("glide", "gape") and self.path is None:
            need.append("eminence data (eminence_angle = deg in [supports.*]) for the glide "
                        "path")
        if key == "gape" and self.infradentale is None:
            need.append("the landmark infradentale ([landmarks] infradentale = [x, y, z], mm) "
                        "where the incisal opening is measured")
        if key == "open":
            need = need[:1]
        if not need:
            return None
        return f"pose key {key!r} needs " + " and ".join(need)


def pose_coupling(model) -> tuple[float, float]:
    """``(glide_per_degree mm/deg, max_gape mm)``: the model's ``[pose]`` table (checked when
    the model file is read) or the module defaults."""
    table = model.extensions.get("pose", {})
    return (float(table.get("glide_per_degree", GLIDE_PER_DEGREE)),
            float(table.get("max_gape", MAX_GAPE_MM)))


def pose_geometry(model) -> PoseGeometry:
    """The :class:`PoseGeometry` of a model (condyles, eminence path, infradentale)."""
    sup = list(model.supports.values())
    left = np.asarray(model.frame.left, float)
    condyles: tuple[str, str, str] | None = None
    if len(sup) == 2:
        a, b = sup
        right, lft = (a, b) if (np.subtract(b.point, a.point) @ left) >= 0 else (b, a)
        condyles = ("supports", right.name, lft.name)
    elif {"condyle_centre_right", "condyle_centre_left"} <= set(model.landmarks):
        condyles = ("landmarks", "condyle_centre_right", "condyle_centre_left")
    paths = [g for s in sup if (g := s.eminence_path(model.frame)) is not None]
    path = None
    if paths:
        mean = np.mean(paths, axis=0)
        path = mean / np.linalg.norm(mean)
    inf = model.landmarks.get("infradentale")
    inf_seg = None
    if inf is not None:
        inf_seg = nearest_segment(model, inf)
    k, gmax = pose_coupling(model)
    return PoseGeometry(condyles=condyles, path=path,
                        infradentale=None if inf is None else np.asarray(inf, float),
                        infradentale_segment=inf_seg, glide_per_degree=k, max_gape=gmax)


def nearest_segment(model, point) -> str:
    """The segment of the model point (insertion, support or load point) nearest ``point``:
    the segment a landmark moves with under a plan."""
    pts = [(m.insertion, m.segment) for m in model.muscles.values()]
    pts += [(s.point, s.segment) for s in model.supports.values()]
    pts += [(ld.point, ld.segment) for ld in model.loads.values()]
    d = [float(np.linalg.norm(np.subtract(x, point))) for x, _ in pts]
    return pts[int(np.argmin(d))][1]


def validate_pose(pose: Mapping[str, float] | None, model=None) -> dict[str, float]:
    """Check a pose and return it as ``{key: float}`` with every key of :data:`POSE_KEYS`.

    Parameters
    ----------
    pose : mapping of str to float, or None
        Pose keys and values (deg, mm); None is the closed (intercuspal) position.
    model : Model, optional
        If given, a non-zero key must be one the model can apply (see
        :meth:`PoseGeometry.missing`) and ``gape`` at most the model's maximum.

    Raises
    ------
    PoseError
        Unknown key (listing the valid ones), a value that is not a finite number, a negative
        gape or one past the maximum, or a key the model cannot apply (saying what it needs).
    """
    out = keyed_values(pose, POSE_RULES, "pose", PoseError,
                       " (open deg, glide mm, gape mm)")
    if model is not None:
        geo = pose_geometry(model)
        for key, x in out.items():
            if x != 0.0 and (why := geo.missing(key)) is not None:
                raise PoseError(f"{why}, which the model does not have")
        if out["gape"] > geo.max_gape:
            raise PoseError(f"pose key 'gape' = {out['gape']:g} mm is past the maximum "
                            f"{geo.max_gape:g} mm (set [pose] max_gape in the model file to "
                            "allow more)")
    return out


def active_force_length(length, optimal_length, tendon_ratio):
    """The Gaussian active force-length factor (Thelen 2003), on SX or floats.

    Parameters
    ----------
    length, optimal_length : mm
        Posed muscle-tendon length and the length of maximum active force.
    tendon_ratio : float, 0 <= r < 1

    Returns
    -------
    factor in (0, 1], 1 at ``length == optimal_length``
    """
    lf = (length - tendon_ratio * optimal_length) / ((1.0 - tendon_ratio) * optimal_length)
    return np.exp(-((lf - 1.0) ** 2) / FORCE_LENGTH_GAMMA) if isinstance(lf, float) else \
        ca.exp(-((lf - 1.0) ** 2) / FORCE_LENGTH_GAMMA)


def _rotation(e, angle):
    """Rodrigues matrix about a unit SX axis ``e`` (exactly I for a zero angle)."""
    K = ca.SX.zeros(3, 3)
    K[0, 1], K[0, 2], K[1, 0] = -e[2], e[1], e[2]
    K[1, 2], K[2, 0], K[2, 1] = -e[0], -e[1], e[0]
    return ca.SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K), K


def pose_motion(values, geo: PoseGeometry, c_right, c_left, infradentale=None) -> dict[str, Any]:
    """The symbolic rigid motion of the mandible for a pose.

    Parameters
    ----------
    values : sequence of 3 SX scalars
        ``open`` (deg), ``glide`` (mm), ``gape`` (mm), in :data:`POSE_KEYS` order.
    geo : PoseGeometry
    c_right, c_left : (3,) SX, mm
        The condyle centres after the plan.
    infradentale : (3,) SX or None, mm
        The infradentale landmark after the plan (needed for ``gape``).

    Returns
    -------
    dict
        ``R`` (3, 3) SX, ``centre`` (3,) SX, ``t`` (3,) SX: ``x -> x + (R - I)(x - centre) + t``;
        ``open_deg`` and ``glide_mm``: the total angle and glide (gape included), SX.
    """
    open_deg, glide, gape = values[0], values[1], values[2]
    d = c_left - c_right
    e = d / ca.norm_2(d)
    k = geo.glide_per_degree
    path = ca.DM(geo.path) if geo.path is not None else ca.DM.zeros(3)
    deg = math.pi / 180.0
    theta_g = ca.SX(0.0)
    if infradentale is not None and geo.path is not None:
        theta_g = _gape_angle(gape, e, c_right, infradentale, path, k / deg)
    theta = open_deg * deg + theta_g
    R, _ = _rotation(e, theta)
    s = glide + (k / deg) * theta_g
    return {"R": R, "centre": c_right, "t": s * path, "open_deg": theta / deg, "glide_mm": s}


def _gape_angle(gape, e, c, x, path, k_rad):
    """The opening angle (rad) at which infradentale ``x`` has moved ``gape`` mm, with the glide
    ``k_rad * angle`` (mm): Newton's method on ``|d(theta)| - gape``, unrolled."""
    r = x - c

    def disp(th):
        R, K = _rotation(e, th)
        D = (R - ca.SX.eye(3)) @ r + k_rad * th * path
        dD = (ca.cos(th) * K + ca.sin(th) * (K @ K)) @ r + k_rad * path
        return D, dD

    _, v0 = disp(ca.SX(0.0))
    th0 = gape / ca.norm_2(v0)
    th = th0
    for _ in range(GAPE_NEWTON_STEPS):
        D, dD = disp(th)
        size = ca.norm_2(D)
        th = th - (size - gape) * size / ca.dot(D, dD)
    # at gape = 0 the Newton steps divide 0 by 0: there the linear guess is exact in value
    # (0) and in its (right) derivative 1 / |d'(0)|
    return ca.if_else(gape > 0, th, th0)


def on_eminence(model):
    """The model with every support that has an ``eminence_angle`` (or ``normal``) turned into
    a ``kind = "eminence"`` support: the condyles may then glide, held only by the eminence
    (pushing along its normal) and the mediolateral guide.

    Raises
    ------
    PoseError
        If no support has eminence data.
    """
    d = model.to_dict()
    changed = 0
    for name, s in model.supports.items():
        if s.kind == "eminence" or (s.eminence_angle is None and s.normal is None):
            continue
        new = {"segment": s.segment, "point": list(s.point), "kind": "eminence"}
        if s.eminence_angle is not None:
            new["eminence_angle"] = s.eminence_angle
        else:
            new["normal"] = list(s.normal)
        d["supports"][name] = new
        changed += 1
    if not changed and not any(s.kind == "eminence" for s in model.supports.values()):
        raise PoseError("no support has eminence data (eminence_angle = deg or normal = [x, y, "
                        "z] in [supports.*]) to put the condyles on the eminence")
    out = model_from_dict(d, file=model.path or f"<{model.name or 'model'}>")
    return out
