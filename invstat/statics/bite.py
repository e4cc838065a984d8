"""Bites: where and in which direction the food (or the opposing teeth) pushes on the mandible.

A :class:`Bite` is one or more points on the mandible that share one bite force equally (a
food bolus between two teeth, a bilateral molar bite) and the direction of the force ON the
mandible. :func:`make_bite` builds one from a spec:

``"incisal"``
    at the ``infradentale`` landmark;
``"molar_right"``, ``"molar_left"``, ``"bilateral_molar"``
    at the ``first_molar_right`` / ``first_molar_left`` landmarks (both for the bilateral bite);
a landmark name, or several joined by ``+`` (``"first_molar_right+infradentale"``)
    the force shared equally between them (a bolus spanning those points);
a load name of the model
    that load's point and direction;
``[x, y, z]`` or a list of them (mm, model frame)
    points given directly.

The direction defaults to the occlusal direction: the normal of the occlusal plane through the
two first molars and infradentale (landmarks), pointing down into the mandible; without those
landmarks, the direction of the model's largest load, else the frame's inferior. Points move
with the segment of the nearest model point under a plan and with the whole mandible under a
pose; the direction turns with them (the bite follows the posed occlusal surface).
:func:`with_bite` writes the bite into a model as its loads (one per point).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from invstat.errors import PlanError
from invstat.model.model import Model, model_from_dict
from invstat.statics.pose import nearest_segment

__all__ = ["BITES", "Bite", "make_bite", "occlusal_direction", "with_bite"]

#: Named bites and the landmarks they use.
BITES: dict[str, tuple[str, ...]] = {
    "incisal": ("infradentale",),
    "molar_right": ("first_molar_right",),
    "molar_left": ("first_molar_left",),
    "bilateral_molar": ("first_molar_right", "first_molar_left"),
}


@dataclass(frozen=True)
class Bite:
    """Points on the mandible sharing one bite force, and its direction.

    Attributes
    ----------
    name : str
        The spec it was made from (for tables and messages).
    points : tuple of (3,) float tuples, mm, model frame
        Before any plan or pose.
    segments : tuple of str
        The segment each point moves with.
    direction : (3,) float tuple, unit
        Direction of the force ON the mandible, before any plan or pose.
    """

    name: str
    points: tuple[tuple[float, float, float], ...]
    segments: tuple[str, ...]
    direction: tuple[float, float, float]

    @property
    def weights(self) -> np.ndarray:
        """(k,) float: the share of the force at each point (equal, summing to 1)."""
        return np.full(len(self.points), 1.0 / len(self.points))


def occlusal_direction(model: Model) -> np.ndarray:
    """(3,) float, unit: the default bite direction (force on the mandible), model frame.

    The normal of the plane through ``first_molar_right``, ``first_molar_left`` and
    ``infradentale``, pointing inferior; else the direction of the model's largest load; else
    the frame's inferior direction.
    """
    S = np.asarray(model.frame.superior, float)
    lm = model.landmarks
    names = ("first_molar_right", "first_molar_left", "infradentale")
    if all(n in lm for n in names):
        a, b, c = (np.asarray(lm[n], float) for n in names)
        n = np.cross(b - a, c - a)
        size = float(np.linalg.norm(n))
        if size > 1e-9:
            n = n / size
            return -n if n @ S > 0 else n
    if model.loads:
        big = max(model.loads.values(), key=lambda ld: ld.magnitude)
        return np.asarray(big.direction, float)
    return -S


def _point(model: Model, item, spec) -> tuple[tuple[float, float, float], str]:
    if isinstance(item, str):
        if item in model.landmarks:
            x = model.landmarks[item]
        elif item in model.loads:
            x = model.loads[item].point
        else:
            known = ", ".join(sorted(model.landmarks)) or "none"
            raise PlanError(
                f"bite {spec!r}: {item!r} is not a landmark or load of the model (its "
                f"landmarks: {known}; loads: {', '.join(model.loads) or 'none'}); named bites "
                f"are {', '.join(BITES)}")
    else:
        try:
            xs = tuple(float(v) for v in item)
        except (TypeError, ValueError):
            xs = ()
        if len(xs) != 3 or not np.all(np.isfinite(xs)):
            raise PlanError(f"bite {spec!r}: a point must be a landmark name or [x, y, z] "
                            f"(mm), got {item!r}")
        x = (xs[0], xs[1], xs[2])
    xt = (float(x[0]), float(x[1]), float(x[2]))
    if isinstance(item, str) and item in model.loads:
        return xt, model.loads[item].segment
    return xt, nearest_segment(model, xt)


def make_bite(model: Model, spec="molar_right", direction: Sequence[float] | None = None
              ) -> Bite:
    """A :class:`Bite` of a model from a spec (see the module docstring).

    Parameters
    ----------
    model : Model
    spec : str, (3,) sequence or sequence of those
        ``"incisal"``, ``"molar_right"``, ``"molar_left"``, ``"bilateral_molar"``, landmark
        or load names (``+`` joins several), or points (mm, model frame).
    direction : (3,) float, optional
        Force on the mandible (normalised); default: the load's own for a load name, else
        :func:`occlusal_direction`.

    Raises
    ------
    PlanError
        An unknown name (listing the model's landmarks and loads), a bad point or direction, or
        a named bite whose landmarks the model lacks.
    """
    if isinstance(spec, Bite):
        return spec
    if isinstance(spec, str):
        if spec in BITES:
            missing = [n for n in BITES[spec] if n not in model.landmarks]
            if missing:
                raise PlanError(f"bite {spec!r} needs the landmark(s) {', '.join(missing)} "
                                "([landmarks] in the model file, mm)")
            items: list = list(BITES[spec])
        else:
            items = [s.strip() for s in spec.split("+") if s.strip()]
        name = spec
    elif (isinstance(spec, Sequence) and len(spec) == 3
          and all(isinstance(v, (int, float, np.integer, np.floating)) for v in spec)):
        items = [spec]
        name = "point"
    elif isinstance(spec, Sequence) and spec:
        items = list(spec)
        name = "+".join(s if isinstance(s, str) else "point" for s in items)
    else:
        raise PlanError(f"a bite must be a name ({', '.join(BITES)}), landmark or load names "
                        f"or points [x, y, z], got {spec!r}")
    if not items:
        raise PlanError(f"bite {spec!r} names no point")
    pts = [_point(model, it, spec) for it in items]
    if direction is None:
        loads = [it for it in items if isinstance(it, str) and it in model.loads]
        d = (np.asarray(model.loads[loads[0]].direction, float) if loads and len(items) == 1
             else occlusal_direction(model))
    else:
        d = np.asarray(direction, float).ravel()
        if d.size != 3 or not np.all(np.isfinite(d)) or float(np.linalg.norm(d)) < 1e-12:
            raise PlanError(f"the bite direction must be 3 finite numbers, not all zero; got "
                            f"{list(direction)!r}")
        d = d / np.linalg.norm(d)
    return Bite(name=str(name), points=tuple(p for p, _ in pts),
                segments=tuple(s for _, s in pts),
                direction=(float(d[0]), float(d[1]), float(d[2])))


def with_bite(model: Model, bite: Bite, magnitude: float = 1.0) -> Model:
    """The model with its loads replaced by the bite: one load ``bite_<i>`` per point, each
    ``magnitude / k`` N along the bite direction (so ``magnitude`` is the total bite force)."""
    d = model.to_dict()
    share = float(magnitude) / len(bite.points)
    d["loads"] = {f"bite_{i}": {"segment": seg, "point": list(x),
                                "direction": list(bite.direction), "magnitude": share}
                  for i, (x, seg) in enumerate(zip(bite.points, bite.segments, strict=True))}
    return model_from_dict(d, file=model.path or f"<{model.name or 'model'}>")

