"""Mandible models: immutable dataclasses, TOML load/save and validation.

The file format is described in ``docs/model-format.md``.
Units: lengths in mm, forces in N, stiffness in N/mm, PCSA in cm^2, stress in N/cm^2, angles in
degrees. All points are in the file's single global frame.

Every numeric field of a model can be addressed by a dotted *parameter name*, used by
sensitivities, sweeps and fitting (their units and checks: :mod:`invstat.model.parameters`;
``invstat params MODEL`` lists them with their values)::

    muscles.<name>.origin.x | .y | .z        muscles.<name>.insertion.x | .y | .z
    muscles.<name>.pcsa | .length | .stiffness | .max_stress | .optimal_length | .tendon_ratio
    supports.<name>.point.x | .y | .z
    loads.<name>.point.x | .y | .z           loads.<name>.direction.x | .y | .z
    loads.<name>.magnitude                   segments.<name>.pivot.x | .y | .z

The optional ``[landmarks]`` table (``name = [x, y, z]``, mm; vocabulary in
:mod:`invstat.model.landmarks`) locates the bone; landmarks are not parameters.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import re
import tomllib
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, NoReturn

import numpy as np
import tomli_w

from invstat import tolerances as tol
from invstat.errors import InvstatWarning, ModelFileError
from invstat.io import refuse_compression, write_text_atomic
from invstat.model.parameters import (
    AXES,
    NUMBER,
    RULES,
    ValueRule,
    parse_parameter_name,
    zero_directions,
)
from invstat.model.plausibility import check_plausibility

__all__ = [
    "BUNDLED_MODELS",
    "DEFAULT_MAX_STRESS",
    "Frame",
    "Load",
    "Model",
    "Muscle",
    "Segment",
    "Support",
    "bundled_model_text",
    "load_model",
    "model_from_dict",
    "model_from_toml",
]

Vec3 = tuple[float, float, float]

#: N/cm^2; Fmax = max_stress * pcsa.
DEFAULT_MAX_STRESS = 40.0
#: Bundled model names and the files that hold them (``default`` is an alias).
BUNDLED_MODELS = {"dynjaw": "dynjaw.toml", "pachnicz2021": "pachnicz2021.toml",
                  "default": "pachnicz2021.toml", "dynjaw24": "dynjaw24.toml"}
#: Support kinds (``kind`` in ``[supports.*]``).
SUPPORT_KINDS = ("ball", "eminence")
#: Extra top-level tables a model file may carry; kept verbatim for the modules that read them.
EXTENSION_TABLES = ("mesh", "split", "calibration", "provenance", "pose")
#: Names of segments, supports, muscles and loads: ASCII letters, digits, ``_`` and ``-``, not
#: starting with ``-``, at most 100 characters (they become parameter names, CSV headers,
#: labels of figures and --grid/--param keys; see docs/model-format.md).
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,99}")
#: At most this many characters in the free-text fields ``name`` and ``source``.
MAX_TEXT_CHARS = 10_000
#: Tables and arrays of a model file nest at most this deep (the extension tables included).
MAX_NESTING = 32
#: At most this many entries per table (the 10,000-muscle model of a fuzzer runs the quadratic
#: criteria out of memory; a human jaw model has a few dozen).
MAX_ENTRIES = {"segments": 100, "supports": 100, "muscles": 1000, "loads": 1000,
               "landmarks": 1000}
#: Model files larger than this (bytes) are refused before they are read.
MAX_FILE_BYTES = 64 * 1024 * 1024
#: Smallest ratio of the smallest to the largest singular value of one support's directions
#: (about 0.1 degree between two of them): nearly parallel directions make the reactions
#: ill-conditioned.
MIN_DIRECTION_RCOND = 1e-3


# --------------------------------------------------------------------------------------------
# dataclasses
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Frame:
    """Anatomical directions in the model's axes.

    Attributes
    ----------
    anterior : (3,) float tuple, unit
        Toward the face.
    superior : (3,) float tuple, unit
        Toward the skull vertex; orthogonal to ``anterior``.
    """

    anterior: Vec3 = (0.0, -1.0, 0.0)
    superior: Vec3 = (0.0, 0.0, 1.0)

    @property
    def left(self) -> Vec3:
        """(3,) float: the patient's left, ``superior x anterior``."""
        x, y, z = (float(v) for v in np.cross(self.superior, self.anterior))
        return (x, y, z)


@dataclass(frozen=True)
class Segment:
    """A bony segment of the mandible; points of the model move with their segment.

    Attributes
    ----------
    name : str
    pivot : (3,) float tuple or None, mm, model frame
        Centre of the segment's osteotomy rotations.
    """

    name: str
    pivot: Vec3 | None = None


@dataclass(frozen=True)
class Support:
    """A point of the mandible held in place along some directions.

    Attributes
    ----------
    name, segment : str
    point : (3,) float tuple, mm
    directions : tuple of (3,) unit float tuples
        Constrained directions (default: the three axes, i.e. a ball joint).
    unilateral : bool
        True: the reaction may only push along each direction (r >= 0).
    normal : (3,) unit float tuple or None, model frame
        The joint normal as given in the file (``normal = [x, y, z]``): from the condyle
        towards the skull. None: not given (see :meth:`joint_normal`).
    eminence_angle : float or None, deg
        Slope of the articular eminence below the anterior direction in the sagittal plane, as
        given in the file (``eminence_angle = deg``); at most one of ``normal`` and
        ``eminence_angle`` is set.
    kind : {"ball", "eminence"}
        ``"ball"`` (default): held along ``directions``. ``"eminence"``: the condyle on the
        articular eminence: ``directions`` are ``-n`` (the eminence pushes the condyle away from
        the skull, only pushes: r >= 0, compressive load r) and the mediolateral direction (both
        ways, the walls of the fossa), so the mandible may rotate and glide along the eminence
        path; both directions are fixed to the skull.
    """

    name: str
    segment: str
    point: Vec3
    directions: tuple[Vec3, ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    unilateral: bool = False
    normal: Vec3 | None = None
    eminence_angle: float | None = None
    kind: str = "ball"

    @property
    def pushes_only(self) -> tuple[bool, ...]:
        """Per direction: True where the reaction may only push (r >= 0) as the file says."""
        if self.kind == "eminence":
            return (True,) + (False,) * (len(self.directions) - 1)
        return (self.unilateral,) * len(self.directions)

    def joint_normal(self, frame: Frame) -> np.ndarray:
        """The joint normal ``n``: unit, from the condyle towards the skull, model frame.

        ``normal`` if the file gives it; else from ``eminence_angle`` ``theta`` as
        ``n = sin(theta) * anterior + cos(theta) * superior`` (the eminence path, the direction
        the condyle glides forward, is ``cos(theta) * anterior - sin(theta) * superior``); else
        the frame's superior direction. The normal belongs to the skull (fossa and eminence):
        it does not turn with an osteotomy plan.

        Parameters
        ----------
        frame : Frame
            The model's anatomical frame.

        Returns
        -------
        (3,) float, unit, model frame
        """
        if self.normal is not None:
            return np.asarray(self.normal, float)
        A = np.asarray(frame.anterior, float)
        S = np.asarray(frame.superior, float)
        if self.eminence_angle is None:
            return S.copy()
        t = math.radians(self.eminence_angle)
        return math.sin(t) * A + math.cos(t) * S

    def eminence_path(self, frame: Frame) -> np.ndarray | None:
        """(3,) unit float, model frame: ``cos(theta) A - sin(theta) S`` for an
        ``eminence_angle`` theta, or None when the support has no eminence angle."""
        if self.eminence_angle is None:
            return None
        t = math.radians(self.eminence_angle)
        return (math.cos(t) * np.asarray(frame.anterior, float)
                - math.sin(t) * np.asarray(frame.superior, float))


@dataclass(frozen=True)
class Muscle:
    """A muscle as a straight line from its insertion (mandible) to its origin (skull).

    Attributes
    ----------
    name, segment : str
        ``segment`` is the mandibular segment the insertion moves with.
    origin, insertion : (3,) float tuple, mm
    pcsa : float, cm^2
    length : float or None, mm
        Belly length for ``c = E * PCSA / l``; None means ``|origin - insertion|``.
    stiffness : float or None, N/mm
        Secant stiffness used by the spring criterion.
    max_stress : float, N/cm^2
    optimal_length : float or None, mm
        Muscle-tendon length at which the muscle develops its maximum active force; used by
        the optional force-length scaling of ``Fmax`` (see :mod:`invstat.statics.pose`).
    tendon_ratio : float, 0 <= r < 1
        Tendon share of ``optimal_length`` (rigid tendon) for the force-length scaling.
    """

    name: str
    segment: str
    origin: Vec3
    insertion: Vec3
    pcsa: float
    length: float | None = None
    stiffness: float | None = None
    max_stress: float = DEFAULT_MAX_STRESS
    optimal_length: float | None = None
    tendon_ratio: float = 0.0

    @property
    def fmax(self) -> float:
        """float, N: ``max_stress * pcsa``."""
        return self.max_stress * self.pcsa

    @property
    def line_length(self) -> float:
        """float, mm: ``|origin - insertion|``."""
        return float(np.linalg.norm(np.subtract(self.origin, self.insertion)))

    @property
    def belly_length(self) -> float:
        """float, mm: ``length`` if given, else the line length."""
        return self.line_length if self.length is None else self.length


@dataclass(frozen=True)
class Load:
    """An external force on the mandible.

    Attributes
    ----------
    name, segment : str
    point : (3,) float tuple, mm
    direction : (3,) unit float tuple
        Direction of the force acting ON the mandible (normalised on load).
    magnitude : float, N, >= 0
    """

    name: str
    segment: str
    point: Vec3
    direction: Vec3
    magnitude: float

    @property
    def force(self) -> np.ndarray:
        """(3,) float, N: ``magnitude * direction``."""
        return self.magnitude * np.asarray(self.direction)


@dataclass(frozen=True)
class Model:
    """A rigid mandible with segments, supports, muscles and loads.

    Build one with :func:`load_model`, :func:`model_from_toml` or :func:`model_from_dict`; the
    constructor does not validate. Instances are immutable: use :meth:`replace` or
    :meth:`with_parameters` to derive a changed model.
    """

    name: str
    source: str
    frame: Frame
    segments: Mapping[str, Segment]
    supports: Mapping[str, Support]
    muscles: Mapping[str, Muscle]
    loads: Mapping[str, Load]
    extensions: Mapping[str, Any] = field(default_factory=dict)
    frame_given: bool = True
    path: str | None = field(default=None, compare=False)
    #: Named anatomical landmarks, name -> (3,) float tuple, mm, model frame (read-only).
    landmarks: Mapping[str, Vec3] = field(default_factory=dict)

    def __post_init__(self):
        for name in ("segments", "supports", "muscles", "loads", "extensions", "landmarks"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))

    # -- convenience -----------------------------------------------------------------------
    @property
    def muscle_names(self) -> list[str]:
        return list(self.muscles)

    @property
    def support_names(self) -> list[str]:
        return list(self.supports)

    @property
    def load_names(self) -> list[str]:
        return list(self.loads)

    @property
    def plausibility_checked(self) -> bool:
        """Whether the loader checks this model as a human jaw in mm (``[checks]
        plausibility``, default true; see :mod:`invstat.model.plausibility`)."""
        return bool(self.extensions.get("checks", {}).get("plausibility", True))

    @property
    def total_load(self) -> float:
        """float, N: sum of load magnitudes (the scale of equilibrium residuals)."""
        return float(sum(ld.magnitude for ld in self.loads.values()))

    def midline_point(self) -> np.ndarray:
        """(3,) float, mm: centroid of the support points (the midline passes through it)."""
        return np.mean([s.point for s in self.supports.values()], axis=0)

    def side_of(self, point: Iterable[float]) -> str:
        """``"right"``, ``"left"`` or ``"midline"`` for a point, by the frame's left axis."""
        d = float(np.dot(np.asarray(point, float) - self.midline_point(), self.frame.left))
        if abs(d) < 1e-6:
            return "midline"
        return "left" if d > 0 else "right"

    def bite_side(self) -> str:
        """Side of the largest load (the working side of a unilateral bite)."""
        if not self.loads:
            return "right"
        big = max(self.loads.values(), key=lambda ld: ld.magnitude)
        side = self.side_of(big.point)
        return "right" if side == "midline" else side

    def muscle_roles(self) -> dict[str, str]:
        """Muscle name -> ``"working"``/``"balancing"``/``"midline"`` by the bite side."""
        bite = self.bite_side()
        out = {}
        for name, m in self.muscles.items():
            s = self.side_of(m.insertion)
            out[name] = "midline" if s == "midline" else ("working" if s == bite else "balancing")
        return out

    def replace(self, **changes) -> Model:
        """A copy with some fields replaced (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    # -- parameters ------------------------------------------------------------------------
    def parameters(self) -> dict[str, float]:
        """Every numeric field as ``{dotted name: value}`` (see the module docstring).

        ``length`` and ``stiffness`` appear only where the file gives them.
        """
        p: dict[str, float] = {}
        for seg in self.segments.values():
            if seg.pivot is not None:
                _put_vec(p, f"segments.{seg.name}.pivot", seg.pivot)
        for sup in self.supports.values():
            _put_vec(p, f"supports.{sup.name}.point", sup.point)
        for m in self.muscles.values():
            _put_vec(p, f"muscles.{m.name}.origin", m.origin)
            _put_vec(p, f"muscles.{m.name}.insertion", m.insertion)
            p[f"muscles.{m.name}.pcsa"] = m.pcsa
            if m.length is not None:
                p[f"muscles.{m.name}.length"] = m.length
            if m.stiffness is not None:
                p[f"muscles.{m.name}.stiffness"] = m.stiffness
            p[f"muscles.{m.name}.max_stress"] = m.max_stress
            if m.optimal_length is not None:
                p[f"muscles.{m.name}.optimal_length"] = m.optimal_length
                p[f"muscles.{m.name}.tendon_ratio"] = m.tendon_ratio
        for ld in self.loads.values():
            _put_vec(p, f"loads.{ld.name}.point", ld.point)
            _put_vec(p, f"loads.{ld.name}.direction", ld.direction)
            p[f"loads.{ld.name}.magnitude"] = ld.magnitude
        return p

    def with_parameters(self, values: Mapping[str, float]) -> Model:
        """A validated copy with some parameters changed, e.g.
        ``model.with_parameters({"muscles.x.stiffness": 12.0})``.

        Names may also set fields the file left out (``length``, ``stiffness``). Load directions
        are re-normalised by validation.
        """
        data = self.to_dict()
        file = self.path or "<model>"
        for key, value in values.items():
            parsed = parse_parameter_name(key)
            if parsed is None:
                raise ModelFileError(f"unknown parameter name {key!r}; expected e.g. "
                                     "'muscles.NAME.stiffness' or 'loads.NAME.point.z' (see "
                                     "`invstat params MODEL`)", file=file)
            entries = data.get(parsed.table, {})
            if parsed.entity not in entries:
                raise ModelFileError(
                    f"unknown parameter name {key!r}: no {parsed.table[:-1]} named "
                    f"{parsed.entity!r}; known: {', '.join(entries)}", file=file)
            entry = entries[parsed.entity]
            if parsed.axis is None:
                entry[parsed.field] = value  # checked with the file's rules below
            elif parsed.field in entry:
                vec = list(entry[parsed.field])
                vec[AXES.index(parsed.axis)] = value
                entry[parsed.field] = vec
            else:  # e.g. the pivot of a segment that has none
                raise ModelFileError(f"unknown parameter name {key!r}: [{parsed.table}."
                                     f"{parsed.entity}] has no {parsed.field!r}", file=file)
        new = model_from_dict(data, file=file)
        return dataclasses.replace(new, path=self.path)

    # -- serialisation ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The model as plain TOML-ready data (same meaning as the file it came from)."""
        out: dict[str, Any] = {"name": self.name, "source": self.source}
        if self.frame_given:
            out["frame"] = {"anterior": list(self.frame.anterior),
                            "superior": list(self.frame.superior)}
        out["segments"] = {s.name: ({"pivot": list(s.pivot)} if s.pivot is not None else {})
                           for s in self.segments.values()}
        out["supports"] = {}
        for s in self.supports.values():
            if s.kind == "ball":
                out["supports"][s.name] = {"segment": s.segment, "point": list(s.point),
                                           "directions": [list(d) for d in s.directions],
                                           "unilateral": s.unilateral}
            else:  # directions and pushing follow from the kind
                out["supports"][s.name] = {"segment": s.segment, "point": list(s.point),
                                           "kind": s.kind}
            if s.normal is not None:
                out["supports"][s.name]["normal"] = list(s.normal)
            if s.eminence_angle is not None:
                out["supports"][s.name]["eminence_angle"] = s.eminence_angle
        out["muscles"] = {}
        for m in self.muscles.values():
            d: dict[str, Any] = {"segment": m.segment, "origin": list(m.origin),
                                 "insertion": list(m.insertion), "pcsa": m.pcsa}
            if m.length is not None:
                d["length"] = m.length
            if m.stiffness is not None:
                d["stiffness"] = m.stiffness
            d["max_stress"] = m.max_stress
            if m.optimal_length is not None:
                d["optimal_length"] = m.optimal_length
            if m.tendon_ratio:
                d["tendon_ratio"] = m.tendon_ratio
            out["muscles"][m.name] = d
        out["loads"] = {ld.name: {"segment": ld.segment, "point": list(ld.point),
                                  "direction": list(ld.direction), "magnitude": ld.magnitude}
                        for ld in self.loads.values()}
        if self.landmarks:
            out["landmarks"] = {n: list(p) for n, p in self.landmarks.items()}
        for key, value in self.extensions.items():
            out[key] = copy.deepcopy(_plain(value))
        return out

    def to_toml(self, header: str | None = None) -> str:
        """TOML text that loads back to an equal model (comments are not kept)."""
        text = tomli_w.dumps(self.to_dict())
        if header:
            text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + text
        return text

    def save(self, path: str | Path, header: str | None = None) -> Path:
        """Write :meth:`to_toml` to ``path`` atomically (temporary file, then rename).

        Raises
        ------
        InputError
            For a compression suffix (``.gz``, ...): model files are plain TOML.
        """
        refuse_compression(path, "a model file (.toml)")
        return write_text_atomic(path, self.to_toml(header))


def _plain(value):
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _put_vec(p: dict, prefix: str, vec: Iterable[float]) -> None:
    for axis, v in zip("xyz", vec, strict=True):
        p[f"{prefix}.{axis}"] = float(v)


# --------------------------------------------------------------------------------------------
# validation: one table, one message template
# --------------------------------------------------------------------------------------------
# kind -> what is allowed (used in the single message template)
_EXPECT = {
    "str": "a string",
    "vec3": "a list of 3 finite numbers",
    "vec3list": "a list of one to three lists of 3 finite numbers",
    "bool": "true or false",
    "positive": "a finite number > 0",
    "nonnegative": "a finite number >= 0",
    "eminence": "a finite number of degrees strictly between -90 and 90",
    "table": "a table",
}

# table kind -> {key: (kind, required)}
_SCHEMA: dict[str, dict[str, tuple[str, bool]]] = {
    "top": {"name": ("str", False), "source": ("str", False), "frame": ("table", False),
            "segments": ("table", True), "supports": ("table", True),
            "muscles": ("table", True), "loads": ("table", False),
            "checks": ("table", False), "landmarks": ("table", False),
            **{k: ("table", False) for k in EXTENSION_TABLES}},
    "checks": {"plausibility": ("bool", False)},
    "frame": {"anterior": ("vec3", True), "superior": ("vec3", True)},
    "segments": {"pivot": ("vec3", False)},
    "supports": {"segment": ("str", True), "point": ("vec3", True),
                 "directions": ("vec3list", False), "unilateral": ("bool", False),
                 "normal": ("vec3", False), "eminence_angle": ("eminence", False),
                 "kind": ("str", False)},
    "muscles": {"segment": ("str", True), "origin": ("vec3", True), "insertion": ("vec3", True),
                "pcsa": ("positive", True), "length": ("positive", False),
                "stiffness": ("positive", False), "max_stress": ("positive", False),
                "optimal_length": ("positive", False), "tendon_ratio": ("nonnegative", False)},
    "loads": {"segment": ("str", True), "point": ("vec3", True), "direction": ("vec3", True),
              "magnitude": ("nonnegative", True)},
    # the gape coupling of the jaw poses (invstat.statics.pose)
    "pose": {"glide_per_degree": ("nonnegative", False), "max_gape": ("positive", False)},
}


class _Checker:
    """Validates one raw table against :data:`_SCHEMA` and raises with one message template."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, table: str | None, key: str | None, problem: str) -> NoReturn:
        raise ModelFileError(problem, file=self.file, table=table, key=key)

    def table(self, raw: Any, kind: str, table: str | None) -> dict:
        if not isinstance(raw, Mapping):
            self.fail(table, None, f"expected a table, got {_typename(raw)}")
        schema = _SCHEMA[kind]
        for key in raw:
            if key not in schema:
                self.fail(table, key, f"unknown key; allowed keys are {', '.join(schema)}")
        out = {}
        for key, (vkind, required) in schema.items():
            if key not in raw:
                if required:
                    self.fail(table, key, f"missing required key; expected {_EXPECT[vkind]}")
                continue
            out[key] = self.value(raw[key], vkind, table, key)
        return out

    def value(self, v: Any, kind: str, table: str | None, key: str) -> Any:
        bad = f"expected {_EXPECT[kind]}, got "
        if kind == "str":
            if not isinstance(v, str):
                self.fail(table, key, bad + _typename(v))
            return v
        if kind == "bool":
            if not isinstance(v, bool):
                self.fail(table, key, bad + _typename(v))
            return v
        if kind == "table":
            if not isinstance(v, Mapping):
                self.fail(table, key, bad + _typename(v))
            return v
        if kind in ("positive", "nonnegative"):
            rule = RULES.get(key) or ValueRule("", 0.0, strict=kind == "positive")
            return self.number(v, table, key, rule)
        if kind == "eminence":
            x = self.number(v, table, key, NUMBER, _EXPECT[kind])
            if not -90.0 < x < 90.0:
                self.fail(table, key, bad + repr(v))
            return x
        if kind == "vec3":
            return self.vec3(v, table, key, _EXPECT[kind], RULES.get(key, NUMBER))
        if kind == "vec3list":
            if not isinstance(v, list) or not 1 <= len(v) <= 3:
                self.fail(table, key, bad + _describe(v))
            return tuple(self.vec3(d, table, f"{key}[{i}]", _EXPECT["vec3"], NUMBER)
                         for i, d in enumerate(v))
        raise AssertionError(kind)  # pragma: no cover

    def number(self, v: Any, table, key, rule: ValueRule, expect: str | None = None) -> float:
        """A number checked by its parameter rule (:mod:`invstat.model.parameters`)."""
        bad = rule.violation(v)
        if bad is not None:
            text = bad.expected(_typename(v))
            if expect is not None:  # a vector's components: say what the vector must be
                text = f"expected {expect}, got " + text.split(", got ", 1)[1]
            self.fail(table, key, text)
        return float(v)

    def names(self, raw: Mapping, table: str) -> None:
        """Names become parameter names (``muscles.NAME.pcsa``), CSV headers and labels:
        :data:`NAME_PATTERN` only; at most :data:`MAX_ENTRIES` of them."""
        if not isinstance(raw, Mapping):
            self.fail(table, None, f"expected a table, got {_typename(raw)}")
        if len(raw) > MAX_ENTRIES[table]:
            self.fail(table, None, f"{len(raw)} entries is more than the {MAX_ENTRIES[table]} "
                      f"{table} a model may have")
        for name in raw:
            if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
                shown = repr(name) if len(repr(name)) <= 60 else repr(name)[:57] + "..."
                self.fail(table, None, f"invalid name {shown}: names may use only ASCII "
                          "letters, digits, '_' and '-' (not first), at most 100 characters; "
                          "they become parameter names such as "
                          f"'{table}.NAME.x', CSV headers and --grid/--param keys")

    def text(self, top: Mapping, key: str) -> None:
        v = top.get(key)
        if isinstance(v, str) and len(v) > MAX_TEXT_CHARS:
            self.fail(None, key, f"{len(v)} characters is longer than the {MAX_TEXT_CHARS} "
                      "allowed")

    def nesting(self, data: Any) -> None:
        """Refuse data nested deeper than :data:`MAX_NESTING` (checked without recursion)."""
        stack = [(data, 0)]
        while stack:
            v, depth = stack.pop()
            if depth > MAX_NESTING:
                self.fail(None, None, f"tables and arrays are nested more than {MAX_NESTING} "
                          "levels deep; a model file needs at most a few")
            if isinstance(v, Mapping):
                stack.extend((x, depth + 1) for x in v.values())
            elif isinstance(v, (list, tuple)):
                stack.extend((x, depth + 1) for x in v)

    def vec3(self, v: Any, table, key, expect: str, rule: ValueRule) -> Vec3:
        if not isinstance(v, list) or len(v) != 3:
            self.fail(table, key, f"expected {expect}, got {_describe(v)}")
        x, y, z = (self.number(c, table, key, rule, expect) for c in v)
        return (x, y, z)

    def direction(self, v: Vec3, table, key) -> Vec3:
        if zero_directions(np.asarray(v))[0]:
            self.fail(table, key, "direction has zero length; give a non-zero vector")
        n = float(np.linalg.norm(v))
        if abs(n - 1.0) <= 4 * np.finfo(float).eps:  # already unit: keep it (exact round trip)
            n = 1.0
        x, y, z = (float(c) / n for c in v)
        return (x, y, z)


def _eminence_directions(frame: Frame, normal: Vec3 | None,
                         angle: float | None) -> tuple[Vec3, Vec3] | None:
    """(-joint normal, mediolateral) of an eminence support: unit, orthogonal, model frame
    (the first is the direction the eminence pushes the condyle); None if the normal is
    (nearly) mediolateral itself."""
    n = Support("", "", (0.0, 0.0, 0.0), normal=normal, eminence_angle=angle).joint_normal(frame)
    left = np.asarray(frame.left, float)
    ml = left - (left @ n) * n
    if float(np.linalg.norm(ml)) < 1e-6:
        return None
    ml = ml / np.linalg.norm(ml)
    # the eminence pushes the condyle away from the skull: along -n
    return ((float(-n[0]) + 0.0, float(-n[1]) + 0.0, float(-n[2]) + 0.0),
            (float(ml[0]), float(ml[1]), float(ml[2])))


def _typename(v: Any) -> str:
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
             list: "a list", dict: "a table"}
    for t, n in names.items():
        if type(v) is t:
            return n
    return type(v).__name__


def _describe(v: Any) -> str:
    if isinstance(v, list):
        return f"a list of length {len(v)}"
    return _typename(v)


def model_from_dict(data: Mapping[str, Any], *, file: str = "<dict>") -> Model:
    """Validate raw model data (as parsed from TOML) and build a :class:`Model`.

    Raises
    ------
    ModelFileError
        Naming ``file``, the table and the key of the first problem found.
    """
    ck = _Checker(file)
    ck.nesting(data)
    top = ck.table(data, "top", None)
    for key in ("name", "source"):
        ck.text(top, key)
    checks = ck.table(top["checks"], "checks", "checks") if "checks" in top else None

    frame_given = "frame" in top
    if frame_given:
        fr = ck.table(top["frame"], "frame", "frame")
        ant = ck.direction(fr["anterior"], "frame", "anterior")
        sup = ck.direction(fr["superior"], "frame", "superior")
        if abs(float(np.dot(ant, sup))) > tol.FRAME_ORTHOGONALITY:
            ck.fail("frame", "superior", "superior must be orthogonal to anterior "
                    f"(their dot product is {float(np.dot(ant, sup)):.3g})")
        frame = Frame(anterior=ant, superior=sup)
    else:
        frame = Frame()

    segments: dict[str, Segment] = {}
    raw_segments = top["segments"]
    for tname in ("segments", "supports", "muscles", "loads"):
        ck.names(top.get(tname, {}), tname)
    if not raw_segments:
        ck.fail("segments", None, "at least one segment is required")
    for name, raw in raw_segments.items():
        t = ck.table(raw, "segments", f"segments.{name}")
        segments[name] = Segment(name=name, pivot=t.get("pivot"))

    def check_segment(t: dict, table: str) -> str:
        seg = t["segment"]
        if seg not in segments:
            ck.fail(table, "segment",
                    f"unknown segment {seg!r}; defined segments are {', '.join(segments)}")
        return seg

    supports: dict[str, Support] = {}
    if not top["supports"]:
        ck.fail("supports", None, "at least one support is required")
    for name, raw in top["supports"].items():
        table = f"supports.{name}"
        t = ck.table(raw, "supports", table)
        dirs = t.get("directions", Support.directions)
        dirs = tuple(ck.direction(d, table, f"directions[{i}]") for i, d in enumerate(dirs))
        sv = np.linalg.svd(np.array(dirs), compute_uv=False)
        if not sv[-1] >= MIN_DIRECTION_RCOND * sv[0]:
            ck.fail(table, "directions", "directions must be linearly independent and not "
                    f"nearly parallel (singular values {', '.join(f'{x:.3g}' for x in sv)}; "
                    f"the smallest must be at least {MIN_DIRECTION_RCOND:g} of the largest, "
                    "about 0.1 degree between directions)")
        normal = None
        if "normal" in t:
            if "eminence_angle" in t:
                ck.fail(table, "normal", "give either 'normal' or 'eminence_angle', not both "
                        "(the eminence angle defines the normal)")
            normal = ck.direction(t["normal"], table, "normal")
            if float(np.dot(normal, frame.superior)) <= tol.ZERO_DIRECTION:
                ck.fail(table, "normal", "the joint normal points from the condyle towards "
                        "the skull, so its component along the frame's superior direction "
                        f"must be positive (it is {float(np.dot(normal, frame.superior)):.3g})")
        kind = t.get("kind", "ball")
        if kind not in SUPPORT_KINDS:
            ck.fail(table, "kind", f"expected one of {', '.join(map(repr, SUPPORT_KINDS))}, "
                    f"got {kind!r}")
        unilateral = t.get("unilateral", False)
        if kind == "eminence":
            for key in ("directions", "unilateral"):
                if key in t:
                    ck.fail(table, key, "not allowed with kind = \"eminence\" (it holds the "
                            "joint normal, pushing only, and the mediolateral direction)")
            if normal is None and "eminence_angle" not in t:
                ck.fail(table, "kind", "kind = \"eminence\" needs eminence_angle = deg or "
                        "normal = [x, y, z] (the direction the eminence pushes the condyle)")
            unilateral = False
            emi = _eminence_directions(frame, normal, t.get("eminence_angle"))
            if emi is None:
                ck.fail(table, "normal", "the joint normal of an eminence support must not be "
                        "mediolateral (it is the direction the eminence pushes the condyle)")
            dirs = emi
        supports[name] = Support(name=name, segment=check_segment(t, table), point=t["point"],
                                 directions=dirs, unilateral=unilateral,
                                 normal=normal, eminence_angle=t.get("eminence_angle"),
                                 kind=kind)

    muscles: dict[str, Muscle] = {}
    if not top["muscles"]:
        ck.fail("muscles", None, "at least one muscle is required")
    for name, raw in top["muscles"].items():
        table = f"muscles.{name}"
        t = ck.table(raw, "muscles", table)
        if np.linalg.norm(np.subtract(t["origin"], t["insertion"])) < tol.COINCIDENT_MM:
            ck.fail(table, "insertion", "origin and insertion coincide; a muscle needs a line "
                    "of action (give two distinct points)")
        muscles[name] = Muscle(name=name, segment=check_segment(t, table), origin=t["origin"],
                               insertion=t["insertion"], pcsa=t["pcsa"], length=t.get("length"),
                               stiffness=t.get("stiffness"),
                               max_stress=t.get("max_stress", DEFAULT_MAX_STRESS),
                               optimal_length=t.get("optimal_length"),
                               tendon_ratio=t.get("tendon_ratio", 0.0))
        if "tendon_ratio" in t and "optimal_length" not in t:
            ck.fail(table, "tendon_ratio", "needs optimal_length (the force-length scaling "
                    "uses both)")

    loads: dict[str, Load] = {}
    for name, raw in top.get("loads", {}).items():
        table = f"loads.{name}"
        t = ck.table(raw, "loads", table)
        loads[name] = Load(name=name, segment=check_segment(t, table), point=t["point"],
                           direction=ck.direction(t["direction"], table, "direction"),
                           magnitude=t["magnitude"])

    landmarks: dict[str, Vec3] = {}
    raw_landmarks = top.get("landmarks", {})
    ck.names(raw_landmarks, "landmarks")
    for name, raw in raw_landmarks.items():
        landmarks[name] = ck.vec3(raw, "landmarks", name, _EXPECT["vec3"], RULES["point"])

    if "pose" in top:
        ck.table(top["pose"], "pose", "pose")
    extensions = {k: copy.deepcopy(dict(top[k])) for k in EXTENSION_TABLES if k in top}
    if checks is not None:
        extensions["checks"] = dict(checks)
    model = Model(name=top.get("name", ""), source=top.get("source", ""), frame=frame,
                  segments=segments, supports=supports, muscles=muscles, loads=loads,
                  extensions=extensions, frame_given=frame_given,
                  path=None if file.startswith("<") else file, landmarks=landmarks)
    if model.plausibility_checked:
        check_plausibility(model, file)
    _warn_scale(model, file)
    return model


def _warn_scale(model: Model, file: str) -> None:
    pts = [s.point for s in model.supports.values()]
    pts += [m.insertion for m in model.muscles.values()] + [m.origin for m in
                                                            model.muscles.values()]
    pts += [ld.point for ld in model.loads.values()]
    extent = float(np.ptp(np.asarray(pts), axis=0).max()) if len(pts) > 1 else 0.0
    if 0 < extent < tol.IMPLAUSIBLE_EXTENT_MM:
        warnings.warn(f"{file}: the model's points span only {extent:.3g} mm; lengths must be "
                      "in mm (were metres or cm typed?)", InvstatWarning, stacklevel=3)
    elif extent > tol.IMPLAUSIBLE_EXTENT_MAX_MM:
        warnings.warn(f"{file}: the model's points span {extent:.3g} mm, implausibly large for a "
                      "mandible; lengths must be in mm (were micrometres typed?)",
                      InvstatWarning, stacklevel=3)


def model_from_toml(text: str, *, file: str = "<string>") -> Model:
    """Parse and validate model-file text.

    Raises
    ------
    ModelFileError
        For broken TOML (with the parser's line and column) or a contract violation.
    """
    if text.startswith("\ufeff"):
        raise ModelFileError("the file starts with a UTF-8 byte-order mark (BOM), which TOML "
                             "does not allow; save it as plain UTF-8 ('UTF-8', not 'UTF-8 with "
                             "BOM')", file=file)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"not valid TOML: {exc}", file=file) from None
    except RecursionError:
        raise ModelFileError(f"not valid as a model file: tables or arrays are nested too "
                             f"deeply (a model file needs at most {MAX_NESTING} levels)",
                             file=file) from None
    except ValueError as exc:  # an integer of more than 4300 digits
        why = ("it holds an integer of more than 4300 digits (numbers in a model file are at "
               f"most {tol.MAX_ABS_NUMBER:.0e} in magnitude)" if "digits" in str(exc) else exc)
        raise ModelFileError(f"not valid as a model file: {why}", file=file) from None
    return model_from_dict(data, file=file)


def bundled_model_text(name: str) -> str:
    """The TOML text (with its source comments) of a bundled model."""
    if name not in BUNDLED_MODELS:
        raise ModelFileError(f"no bundled model named {name!r}; bundled models are "
                             f"{', '.join(BUNDLED_MODELS)}", file=name)
    return resources.files("invstat.data").joinpath(BUNDLED_MODELS[name]).read_text("utf-8")


def load_model(source: str | os.PathLike | Model) -> Model:
    """Load a model from a file path or a bundled name (``dynjaw``, ``pachnicz2021``,
    ``default``, ``dynjaw24``); a :class:`Model` is returned unchanged.

    A string that is exactly a bundled name always means the bundled model, even when a file of
    that name exists in the current folder (then a warning says how to load the file: write it
    as a path, ``./default``, or pass a :class:`pathlib.Path`). Anything else is a file path.

    Raises
    ------
    ModelFileError
        If the file does not exist, cannot be read, is larger than :data:`MAX_FILE_BYTES`, is
        not UTF-8 text or is invalid (naming file, table and key), or if ``source`` is neither
        a path, a name nor a Model.
    """
    if isinstance(source, Model):
        return source
    if not isinstance(source, (str, os.PathLike)):
        raise ModelFileError(f"expected a model file path, a bundled model name "
                             f"({', '.join(BUNDLED_MODELS)}) or a Model, got "
                             f"{type(source).__name__} {source!r:.60}", file="<model>")
    if isinstance(source, str) and source in BUNDLED_MODELS:
        if Path(source).exists():
            warnings.warn(f"{source!r} is the bundled model {source!r}, not the file {source!r} "
                          f"in the current folder; to load that file write it as a path, "
                          f"e.g. ./{source}", InvstatWarning, stacklevel=2)
        return model_from_toml(bundled_model_text(source), file=f"<bundled {source}>")
    path = Path(source)
    try:
        is_file = path.is_file()
    except (OSError, ValueError) as exc:  # e.g. an embedded NUL or a name too long
        raise ModelFileError(f"not a usable file name ({exc})", file=repr(str(source))) from None
    if not is_file:
        if path.exists():
            raise ModelFileError("not a regular file (a folder or a device); give a model "
                                 "file (TOML)", file=str(path))
        raise ModelFileError(f"no such model file, and not a bundled model name; bundled "
                             f"models are {', '.join(BUNDLED_MODELS)}", file=str(path))
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ModelFileError(f"the file is {size / 2**20:.0f} MiB, more than the "
                                 f"{MAX_FILE_BYTES // 2**20} MiB a model file may have",
                                 file=str(path))
        data = path.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"cannot read the file: {exc.strerror or exc}",
                             file=str(path)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r}"
                             "); model files are TOML, which is UTF-8", file=str(path)) from None
    return model_from_toml(text, file=str(path))
