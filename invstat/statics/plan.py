"""Osteotomy plans: rigid displacements of the mandible's segments.

A plan is a mapping of the keys below to numbers; missing keys are 0. Every point of a segment
(muscle insertions, supports, loads) moves as ``x -> pivot + R (x - pivot) + t``; directions
(bite direction, support directions) get ``R`` only. Axes come from the model's ``[frame]``:
anterior ``A``, superior ``S``, left ``L = S x A``.

=============  =====  ================  ============================================================
key            unit   segment           motion (positive direction)
=============  =====  ================  ============================================================
``dtr``        mm     ``distal``        translation along ``A`` (advancement)
``drot``       deg    ``distal``        rotation about ``-L`` through the pivot (anterior part up)
``yaw_S``      deg    ``proximal_S``    about ``+S`` (left) / ``-S`` (right): anterior part outward
``pitch_S``    deg    ``proximal_S``    about ``-L``: anterior part up
``roll_S``     deg    ``proximal_S``    about ``+A`` (left) / ``-A`` (right): inferior part outward
=============  =====  ================  ============================================================

``S`` is ``right`` or ``left``. Proximal rotations compose as ``R = R_yaw R_pitch R_roll`` about
the fixed anatomical axes through the segment's pivot (for one non-zero angle the order is
irrelevant). The distal segment is first rotated, then translated.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from invstat.errors import PlanError
from invstat.model.parameters import ValueRule

__all__ = ["PLAN_KEYS", "PLAN_SEGMENTS", "PLAN_UNITS", "UnsupportedPlanKey", "check_plan_keys",
           "rotation_matrix", "segment_motions", "supported_plan_keys", "unsupported_plan_keys",
           "validate_plan"]

#: Every plan key, in the order of the plan part of the parameter vector.
PLAN_KEYS: tuple[str, ...] = ("dtr", "drot", "yaw_right", "pitch_right", "roll_right",
                              "yaw_left", "pitch_left", "roll_left")
#: Unit of each plan key.
PLAN_UNITS: dict[str, str] = {k: ("mm" if k == "dtr" else "deg") for k in PLAN_KEYS}
#: What each plan value must be: a finite number of at most ``tolerances.MAX_ABS_NUMBER``.
PLAN_RULES: dict[str, ValueRule] = {k: ValueRule(u) for k, u in PLAN_UNITS.items()}
#: The segment each plan key moves.
PLAN_SEGMENTS: dict[str, str] = {"dtr": "distal", "drot": "distal",
                                 **{f"{m}_{s}": f"proximal_{s}" for s in ("right", "left")
                                    for m in ("yaw", "pitch", "roll")}}


@dataclass(frozen=True)
class UnsupportedPlanKey:
    """Why a model cannot apply a plan key: the segment it moves, or that segment's pivot, is
    missing (the one plan-key rule of invstat: :func:`unsupported_plan_keys`).

    Attributes
    ----------
    key : str
        The plan key.
    segment : str
        The segment it moves (:data:`PLAN_SEGMENTS`).
    missing : {"segment", "pivot"}
        What the model lacks.
    segments : tuple of str
        The model's segments (for the message).
    """

    key: str
    segment: str
    missing: str
    segments: tuple[str, ...] = ()

    @property
    def reason(self) -> str:
        """Short reason, e.g. ``"segment 'proximal_left' has no pivot"``."""
        if self.missing == "segment":
            return f"the model has no segment {self.segment!r}"
        return f"segment {self.segment!r} has no pivot"

    @property
    def message(self) -> str:
        """The full error message (what is wrong and the fix)."""
        if self.missing == "segment":
            return (f"plan key {self.key!r} moves segment {self.segment!r}, which the model does "
                    f"not have; its segments are {', '.join(self.segments)}")
        return (f"plan key {self.key!r} rotates segment {self.segment!r} about its pivot, but "
                f"[segments.{self.segment}] has no 'pivot'; add pivot = [x, y, z]")


def unsupported_plan_keys(model) -> dict[str, UnsupportedPlanKey]:
    """Every plan key the model cannot apply, with the reason.

    A plan key needs the segment it moves (:data:`PLAN_SEGMENTS`) and, for a rotation (every
    key but ``dtr``), that segment's ``pivot``.

    Parameters
    ----------
    model : Model
    """
    out = {}
    for key in PLAN_KEYS:
        seg = PLAN_SEGMENTS[key]
        if seg not in model.segments:
            out[key] = UnsupportedPlanKey(key, seg, "segment", tuple(model.segments))
        elif key != "dtr" and model.segments[seg].pivot is None:
            out[key] = UnsupportedPlanKey(key, seg, "pivot", tuple(model.segments))
    return out


def supported_plan_keys(model) -> tuple[str, ...]:
    """The plan keys the model can apply (:data:`PLAN_KEYS` order); see
    :func:`unsupported_plan_keys`.

    Examples
    --------
    >>> import invstat
    >>> invstat.supported_plan_keys(invstat.load_model("default"))[:3]
    ('dtr', 'drot', 'yaw_right')
    """
    bad = unsupported_plan_keys(model)
    return tuple(k for k in PLAN_KEYS if k not in bad)


def check_plan_keys(model, names) -> None:
    """Raise :class:`PlanError` if ``names`` includes a plan key the model cannot apply.

    Names that are not plan keys (model parameters) are ignored.
    """
    bad = unsupported_plan_keys(model)
    for name in names:
        if name in bad:
            raise PlanError(bad[name].message)


def keyed_values(values: Mapping[str, float] | None, rules: Mapping[str, ValueRule], what: str,
                 error: type[Exception], hint: str = "") -> dict[str, float]:
    """``{key: float}`` for every key of ``rules`` (0 where ``values`` has none), each value
    checked by its rule; the one check of plans and poses.

    Raises
    ------
    error
        ``values`` not a mapping, an unknown key (listing the valid ones and ``hint``), or a
        value its rule refuses (``"<what> key 'k' must be ..."``).
    """
    keys = ", ".join(rules)
    out = dict.fromkeys(rules, 0.0)
    if values is None:
        return out
    if not isinstance(values, Mapping):
        raise error(f"a {what} must be a mapping of {what} keys to numbers, got "
                    f"{type(values).__name__}; valid keys are {keys}")
    for key, value in values.items():
        if key not in out:
            raise error(f"unknown {what} key {key!r}; valid keys are {keys}{hint}")
        bad = rules[key].violation(value)  # the model file's number limits
        if bad is not None:
            raise error(bad.must(f"{what} key {key!r}"))
        out[key] = float(value)
    return out


def validate_plan(plan: Mapping[str, float] | None, model=None) -> dict[str, float]:
    """Check a plan and return it as ``{key: float}`` with every key of :data:`PLAN_KEYS`.

    Parameters
    ----------
    plan : mapping of str to float, or None
        Plan keys and values (mm or degrees); None means the preoperative state.
    model : Model, optional
        If given, a non-zero key must name a segment the model has, and a non-zero rotation
        needs that segment's ``pivot``.

    Raises
    ------
    PlanError
        Unknown key (listing the valid ones), non-numeric, non-finite or implausibly large
        value, missing segment or pivot.
    """
    out = keyed_values(plan, PLAN_RULES, "plan", PlanError)
    if model is not None:
        check_plan_keys(model, [k for k, v in out.items() if v != 0.0])
    return out


def rotation_matrix(axis, angle_rad):
    """Rodrigues rotation matrix about a unit ``axis`` by ``angle_rad`` (works on SX and floats).

    Parameters
    ----------
    axis : (3,) float, unit
    angle_rad : float or casadi.SX scalar

    Returns
    -------
    (3, 3) casadi.SX or casadi.DM
        Proper rotation (det +1); exactly the identity for an angle of 0.
    """
    k = np.asarray(axis, float)
    K = ca.DM([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return ca.DM.eye(3) + ca.sin(angle_rad) * K + (1 - ca.cos(angle_rad)) * (K @ K)


def plan_axes(frame) -> dict[str, np.ndarray]:
    """Unit rotation axis of every rotational plan key, and the translation axis of ``dtr``."""
    A = np.asarray(frame.anterior, float)
    S = np.asarray(frame.superior, float)
    L = np.cross(S, A)
    return {"dtr": A, "drot": -L,
            "yaw_right": -S, "pitch_right": -L, "roll_right": -A,
            "yaw_left": S, "pitch_left": -L, "roll_left": A}


def segment_motions(model, plan_values, pivots: Mapping[str, object]):
    """Rigid motion of every segment for a (symbolic or numeric) plan.

    Parameters
    ----------
    model : Model
    plan_values : sequence of 8 scalars (SX or float)
        Values in the order of :data:`PLAN_KEYS` (mm, degrees).
    pivots : mapping of segment name to (3,) SX/DM/array
        The pivot of each segment (symbolic where the pivot is a parameter).

    Returns
    -------
    dict of str to (R, pivot, t)
        ``x -> pivot + R (x - pivot) + t`` for each segment; segments no plan key touches get
        the identity.
    """
    axes = plan_axes(model.frame)
    v = dict(zip(PLAN_KEYS, [plan_values[i] for i in range(len(PLAN_KEYS))], strict=True))
    deg = math.pi / 180.0
    out = {}
    for name in model.segments:
        piv = pivots.get(name)
        piv = ca.DM.zeros(3) if piv is None else piv
        R = ca.DM.eye(3)
        t = ca.DM.zeros(3)
        if name == "distal":
            R = rotation_matrix(axes["drot"], v["drot"] * deg)
            t = v["dtr"] * ca.DM(axes["dtr"])
        elif name in ("proximal_right", "proximal_left"):
            side = name.split("_")[1]
            R = (rotation_matrix(axes[f"yaw_{side}"], v[f"yaw_{side}"] * deg)
                 @ rotation_matrix(axes[f"pitch_{side}"], v[f"pitch_{side}"] * deg)
                 @ rotation_matrix(axes[f"roll_{side}"], v[f"roll_{side}"] * deg))
        out[name] = (R, piv, t)
    return out


def apply_motion(motion, x):
    """``pivot + R (x - pivot) + t`` for a point ``x`` (SX, DM or (3,) array).

    Evaluated as ``x + (R - I)(x - pivot) + t`` so that a zero plan (``R = I`` exactly, ``t = 0``)
    returns ``x`` bit for bit: the preoperative model is reproduced exactly.
    """
    R, piv, t = motion
    return x + (R - ca.DM.eye(3)) @ (x - piv) + t


def transform_points(model, plan: Mapping[str, float] | None, segment: str,
                     points) -> np.ndarray:
    """Move points of one segment by a plan (numeric helper, e.g. for meshes).

    Parameters
    ----------
    model : Model
    plan : mapping or None
    segment : str
        Segment name.
    points : (n, 3) float, mm, model frame

    Returns
    -------
    (n, 3) float, mm, model frame
    """
    values = validate_plan(plan, model)
    if segment not in model.segments:
        raise PlanError(f"unknown segment {segment!r}; segments are {', '.join(model.segments)}")
    pivots = {n: ca.DM(s.pivot) for n, s in model.segments.items() if s.pivot is not None}
    R, piv, t = segment_motions(model, [values[k] for k in PLAN_KEYS], pivots)[segment]
    R, piv, t = (np.asarray(ca.DM(a), float) for a in (R, piv, t))
    pts = np.atleast_2d(np.asarray(points, float))
    return pts + (pts - piv.ravel()) @ (R - np.eye(3)).T + t.ravel()


__all__ += ["PLAN_RULES", "apply_motion", "keyed_values", "plan_axes",
            "transform_points"]
