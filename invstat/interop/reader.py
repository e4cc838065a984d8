"""Import an OpenSim model file (``.osim``, OpenSim 3.x or 4.x) as an invstat model, with the
standard library.

What is read (``docs/opensim.md`` has the full table):

- bodies, and every joint at the coordinates' default values: the mandible (``mandible=``, by
  default a body named ``mandible``, ``jaw`` or ``mandibula``) is the one moving body; every
  other body is fixed to the skull in its default pose;
- the joints whose child is the mandible: the motions they allow at the default pose (several
  joints: the motions all of them allow) become point supports that allow exactly the same
  motions (one rotation: two ball supports on the axis; three rotations about a point: one ball);
- muscles (any ``...Muscle``) and ``PathActuator`` s: a straight line from the first to the last
  path point, ``pcsa = max_isometric_force / max_stress`` (40 N/cm^2) and ``length`` = the
  optimal fibre length; via points, conditional and moving path points between them and wrapping
  surfaces are dropped with a warning that names each one;
- ``PathSpring`` s on a muscle's path (``<muscle>_stiffness``, or the same two points): the
  muscle's stiffness (N/m -> N/mm);
- ``PrescribedForce`` s on the mandible: loads (functions of time evaluated at t = 0);
- the mandible's attached mesh: the ``[mesh]`` table (units m, transform into the model frame);
- a file written by :func:`~invstat.interop.writer.export_osim` carries an ``<invstat>`` element:
  segments, pivots, support directions, each point's segment, ``max_stress`` and the frame
  transform are then restored, so ``import_osim(export_osim(m))`` equals ``m``.

Every problem with the file is a :class:`~invstat.errors.ModelFileError` (exit code 2) naming
the element.
"""

from __future__ import annotations

import json
import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from invstat.errors import InputError, InvstatWarning, ModelFileError
from invstat.interop import names as N
from invstat.interop.functions import UnsupportedFunction, evaluate, find_function
from invstat.interop.kinematics import UnsupportedJoint, joint_motion
from invstat.interop.supports import support_twists, supports_for_twists, twist_space_equal
from invstat.interop.transform import FrameTransform, rotation_xyz
from invstat.model.model import DEFAULT_MAX_STRESS, Model, model_from_dict

__all__ = ["OsimImport", "import_osim", "read_osim"]

#: Segment of every point of a model without invstat metadata.
DEFAULT_SEGMENT = "mandible"


@dataclass(frozen=True)
class OsimImport:
    """What :func:`import_osim` read and what the user should know.

    Attributes
    ----------
    model : Model
        The validated model.
    version : int
        ``OpenSimDocument Version`` (30000-39999: OpenSim 3.x).
    mandible : str
        The body taken as the mandible.
    joints : tuple of str
        The joints that hold it.
    restored : bool
        True if the file carried invstat's metadata (segments, pivots, directions restored).
    notes : tuple of str
        The joint mapping and what it means for the reactions.
    dropped : tuple of str
        One sentence per element dropped or changed (also issued as warnings).
    to_add : tuple of str
        What ``.osim`` cannot carry and the model may need (segments, stiffnesses).
    """

    model: Model
    version: int
    mandible: str
    joints: tuple[str, ...]
    restored: bool
    notes: tuple[str, ...] = ()
    dropped: tuple[str, ...] = ()
    to_add: tuple[str, ...] = ()


# --------------------------------------------------------------------------------------------
# small XML helpers
# --------------------------------------------------------------------------------------------
class _Fail:
    """Raises :class:`ModelFileError` naming the file and an element."""

    def __init__(self, file: str):
        self.file = file

    def __call__(self, element: str, problem: str) -> NoReturn:
        raise ModelFileError(f"{element}: {problem}", file=self.file)


def _label(el: ET.Element) -> str:
    name = el.get("name")
    return f"<{el.tag} name={name!r}>" if name is not None else f"<{el.tag}>"


def _text(el: ET.Element | None, tag: str, default: str | None = None) -> str | None:
    if el is None:
        return default
    child = el.find(tag)
    if child is None or child.text is None or not child.text.strip():
        return default
    return child.text.strip()


def _floats(el: ET.Element, tag: str, n: int, fail: _Fail, default=None) -> np.ndarray:
    t = _text(el, tag)
    if t is None:
        if default is not None:
            return np.asarray(default, float)
        fail(_label(el), f"missing <{tag}>")
    try:
        v = np.array([float(x) for x in t.split()])
    except ValueError:
        fail(_label(el), f"<{tag}> must hold {n} numbers, got {t!r}")
    if v.size != n or not np.all(np.isfinite(v)):
        fail(_label(el), f"<{tag}> must hold {n} finite numbers, got {t!r}")
    return v


def _bool(el: ET.Element, tag: str, default: bool) -> bool:
    t = _text(el, tag)
    return default if t is None else t.lower() in ("true", "1")


def _last(path: str) -> str:
    return path.rstrip("/").split("/")[-1]


@dataclass
class _Pose:
    """A frame: its base body and its pose in that body (m)."""

    body: str
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))


# --------------------------------------------------------------------------------------------
# the reader
# --------------------------------------------------------------------------------------------
class _Reader:
    def __init__(self, root: ET.Element, file: str, base: Path, mandible: str | None):
        self.file = file
        self.fail = _Fail(file)
        self.base = base
        self.dropped: list[str] = []
        self.notes: list[str] = []
        if root.tag == "OpenSimDocument":
            model = root.find("Model")
            try:
                self.version = int(root.get("Version", "0"))
            except ValueError:
                self.version = 0
        elif root.tag == "Model":
            model, self.version = root, 0
        else:
            model = None
        if model is None:
            self.fail(f"<{root.tag}>", "not an OpenSim model: expected an <OpenSimDocument> "
                      "holding a <Model> element")
        self.model_el = model
        bodyset = model.find("BodySet/objects")
        self.bodies = {b.get("name", ""): b for b in (bodyset if bodyset is not None else [])
                       if b.tag == "Body"}
        ground_el = model.find("Ground")
        self.v3 = model.find("JointSet") is None and ground_el is None
        if self.version == 0:
            self.version = 30000 if self.v3 else 40000
        self.ground = ground_el.get("name", N.GROUND) if ground_el is not None else N.GROUND
        self.bodies.pop(self.ground, None)
        self.mandible = self._find_mandible(mandible)
        meta_el = model.find(N.METADATA_TAG)
        self.meta: dict[str, Any] | None = None
        if meta_el is not None and meta_el.text:
            try:
                meta = json.loads(meta_el.text)
            except json.JSONDecodeError:
                meta = None
            if isinstance(meta, dict) and str(meta.get("format", "")).startswith("invstat-osim/"):
                self.meta = meta
            else:
                self._drop(f"<{N.METADATA_TAG}> is not invstat's metadata: ignored")
        self.frames: dict[str, _Pose] = {self.ground: _Pose(self.ground)}
        for name in self.bodies:
            self.frames[name] = _Pose(name)
        self.coord_values: dict[str, float] = {}
        self.joints = self._joints()
        self.poses = self._body_poses()

    # -- bookkeeping -----------------------------------------------------------------------
    def _drop(self, sentence: str) -> None:
        self.dropped.append(sentence)
        warnings.warn(f"{self.file}: {sentence}", InvstatWarning, stacklevel=4)

    def _find_mandible(self, name: str | None) -> str:
        bodies = list(self.bodies)
        if name is not None:
            if name not in self.bodies:
                self.fail("<BodySet>", f"no body named {name!r}; the bodies are "
                          f"{', '.join(bodies) or 'none'}")
            return name
        for want in N.MANDIBLE_NAMES:
            hits = [b for b in bodies if b.lower() == want]
            if hits:
                return hits[0]
        hits = [b for b in bodies if any(w in b.lower() for w in N.MANDIBLE_NAMES)]
        if len(hits) == 1:
            return hits[0]
        self.fail("<BodySet>", f"no mandible body: none of the bodies "
                  f"({', '.join(bodies) or 'none'}) is named {', '.join(N.MANDIBLE_NAMES)}"
                  + (" (several contain such a name)" if hits else "")
                  + "; name the mandible body (--mandible NAME / mandible=)")
        raise AssertionError  # pragma: no cover

    # -- frames and joints -----------------------------------------------------------------
    def _offset_frames(self, parent: ET.Element, owner: str) -> dict[str, tuple[str, ET.Element]]:
        out = {}
        for f in parent.findall("PhysicalOffsetFrame"):
            out[f.get("name", "")] = (owner, f)
        return out

    def _resolve(self, path: str, local: Mapping[str, tuple[str, ET.Element]]) -> _Pose:
        """A frame's pose from a socket path (4.x): a joint's own offset frames first, then
        bodies, ground and offset frames anywhere."""
        name = _last(path)
        if name in local:
            return self._offset_pose(local[name][1], local, local[name][0])
        if name in self.frames:
            return self.frames[name]
        if name in self.global_frames:
            owner, el = self.global_frames[name]
            return self._offset_pose(el, self.global_frames, owner)
        self.fail(f"socket {path!r}", "names no frame of the model")
        raise AssertionError  # pragma: no cover

    def _offset_pose(self, f: ET.Element, local, owner: str = "") -> _Pose:
        parent = _text(f, "socket_parent") or _text(f, "socket_parent_frame")
        if parent is None:
            self.fail(_label(f), "missing <socket_parent>")
        if parent.strip("./") == "" and owner in self.frames:  # '..': the owning body
            base = self.frames[owner]
        else:
            base = self._resolve(parent, {k: v for k, v in local.items()
                                          if k != f.get("name")})
        t = _floats(f, "translation", 3, self.fail, default=np.zeros(3))
        R = rotation_xyz(_floats(f, "orientation", 3, self.fail, default=np.zeros(3)))
        return _Pose(base.body, base.R @ R, base.R @ t + base.p)

    def _coordinates(self, joint: ET.Element) -> list[tuple[str, float]]:
        cs = joint.find("coordinates")
        if cs is None:
            cs = joint.find("CoordinateSet/objects")
        out = []
        for c in cs if cs is not None else []:
            if c.tag != "Coordinate":
                continue
            v = float(_text(c, "default_value", "0") or 0.0)
            out.append((c.get("name", ""), v))
            self.coord_values[c.get("name", "")] = v
        return out

    def _joints(self) -> list[dict]:
        self.global_frames: dict[str, tuple[str, ET.Element]] = {}
        comps = self.model_el.find("components")
        if comps is not None:
            self.global_frames.update(self._offset_frames(comps, ""))
        for name, b in self.bodies.items():
            c = b.find("components")
            if c is not None:
                self.global_frames.update(self._offset_frames(c, name))
        out = []
        if self.v3:
            for child, b in self.bodies.items():
                jel = b.find("Joint")
                if jel is None or len(jel) == 0:
                    continue
                j = jel[0]
                parent = _text(j, "parent_body")
                if parent is None:
                    self.fail(_label(j), "missing <parent_body>")
                F = _Pose(parent, rotation_xyz(_floats(j, "orientation_in_parent", 3, self.fail,
                                                      default=np.zeros(3))),
                          _floats(j, "location_in_parent", 3, self.fail, default=np.zeros(3)))
                M = _Pose(child, rotation_xyz(_floats(j, "orientation", 3, self.fail,
                                                     default=np.zeros(3))),
                          _floats(j, "location", 3, self.fail, default=np.zeros(3)))
                out.append({"el": j, "F": F, "M": M, "coords": self._coordinates(j)})
            return out
        js = self.model_el.find("JointSet/objects")
        for j in js if js is not None else []:
            frames_el = j.find("frames")
            local = self._offset_frames(frames_el if frames_el is not None
                                        else ET.Element("frames"), "")
            pf = _text(j, "socket_parent_frame") or _text(j, "parent_frame")
            cf = _text(j, "socket_child_frame") or _text(j, "child_frame")
            if pf is None or cf is None:
                self.fail(_label(j), "missing <socket_parent_frame> or <socket_child_frame>")
            out.append({"el": j, "F": self._resolve(pf, local), "M": self._resolve(cf, local),
                        "coords": self._coordinates(j)})
        return out

    def _motion(self, j: dict):
        el = j["el"]
        names = [c for c, _ in j["coords"]]
        try:
            return joint_motion(el.tag, [v for _, v in j["coords"]], el.find("SpatialTransform"),
                                names, self.coord_values)
        except UnsupportedJoint as exc:
            self.fail(_label(el), f"cannot evaluate {exc}")
        raise AssertionError  # pragma: no cover

    def _body_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Each body's pose in ground at the default coordinates (R_GB, p_GB in m)."""
        poses = {self.ground: (np.eye(3), np.zeros(3))}
        pending = list(self.joints)
        while pending:
            progressed = False
            for j in list(pending):
                F, M = j["F"], j["M"]
                if F.body in poses:
                    mo = self._motion(j)
                    Rp, pp = poses[F.body]
                    R_GF, p_GF = Rp @ F.R, Rp @ F.p + pp
                    R_GM, p_GM = R_GF @ mo.R, R_GF @ mo.p + p_GF
                    R_GB = R_GM @ M.R.T
                    poses.setdefault(M.body, (R_GB, p_GM - R_GB @ M.p))
                    pending.remove(j)
                    progressed = True
            if not progressed:
                break
        for name in self.bodies:
            if name not in poses:
                self.fail(f"<Body name={name!r}>", "is not connected to ground by joints")
        return poses

    def point_in_ground(self, frame: _Pose, location: np.ndarray) -> np.ndarray:
        R, p = self.poses[frame.body]
        return R @ (frame.R @ location + frame.p) + p

    def _frame_of(self, el: ET.Element, socket: str, v3_tag: str) -> _Pose:
        if self.v3:
            body = _text(el, v3_tag)
            if body is None or (body not in self.bodies and body != self.ground):
                self.fail(_label(el), f"<{v3_tag}> names no body ({body!r})")
            return self.frames[body]
        path = _text(el, socket)
        if path is None:
            self.fail(_label(el), f"missing <{socket}>")
        return self._resolve(path, {})

    # -- the mandible's joints -> supports ---------------------------------------------------
    def mandible_twists(self) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray]:
        """Allowed twists of the mandible in ground (m, about the origin), joint names, joint
        centre (m) and the first joint's frame axes."""
        holding, others = [], []
        for j in self.joints:
            if j["M"].body == self.mandible:
                holding.append(j)
            elif j["F"].body == self.mandible:
                others.append(j)
        for j in others:
            self._drop(f"joint {_label(j['el'])} hangs body {j['M'].body!r} on the mandible: "
                       f"that body is taken as fixed in its default pose")
        if not holding:
            self.fail(f"<Body name={self.mandible!r}>", "no joint connects the mandible to the "
                      "rest of the model")
        constraint = np.zeros((0, 6))
        centre = np.zeros(3)
        axes = np.eye(3)
        for i, j in enumerate(holding):
            mo = self._motion(j)
            F = j["F"]
            Rp, pp = self.poses[F.body]
            R_GF = Rp @ F.R
            p_GF = Rp @ F.p + pp
            o_M = R_GF @ mo.p + p_GF
            tw = []
            for row in mo.twists:
                w = R_GF @ row[3:]
                v = R_GF @ row[:3]
                tw.append(np.concatenate([v - np.cross(w, o_M), w]))
            W = np.array(tw).reshape(-1, 6)
            # constraints = orthogonal complement (in the power pairing) of W
            S = np.diag([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])
            if W.shape[0]:
                _, sv, vt = np.linalg.svd(W @ S)
                rank = int(np.sum(sv > 1e-9 * sv.max()))
                comp = vt[rank:] @ S  # wrenches [f; m] with f.v + m.w = 0
            else:
                comp = np.eye(6)
            constraint = np.vstack([constraint, comp])
            if i == 0:
                centre = o_M
                axes = R_GF @ mo.R
        if constraint.shape[0] == 0:
            W_all = np.eye(6)
        else:
            S = np.diag([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])  # twists [v; w], w ~ v / 0.1 m
            _, sv, vt = np.linalg.svd(constraint @ S)
            rank = int(np.sum(sv > 1e-9 * sv.max()))
            W_all = vt[rank:] @ S
        return W_all, [j["el"].get("name", j["el"].tag) for j in holding], centre, axes

    # -- forces ----------------------------------------------------------------------------
    def _path_points(self, el: ET.Element) -> tuple[list[ET.Element], list[ET.Element]]:
        gp = el.find("GeometryPath")
        if gp is None:
            alt = el.find("path")
            gp = alt if alt is not None else el
        pts = gp.find("PathPointSet/objects")
        points = [p for p in (pts if pts is not None else [])]
        wraps = gp.findall("PathWrapSet/objects/PathWrap")
        return points, wraps

    def _point_location(self, pp: ET.Element) -> tuple[np.ndarray, str]:
        frame = self._frame_of(pp, "socket_parent_frame", "body")
        if pp.tag == "MovingPathPoint":
            loc = []
            for axis in "xyz":
                fel = pp.find(f"{axis}_location")
                fn = find_function(fel) if fel is not None else None
                if fn is None:
                    loc.append(0.0)
                    continue
                cname = (_text(pp, f"socket_{axis}_coordinate")
                         or _text(pp, f"{axis}_coordinate") or "")
                try:
                    v, _ = evaluate(fn, self.coord_values.get(_last(cname), 0.0))
                except UnsupportedFunction as exc:
                    self.fail(_label(pp), f"cannot evaluate its location: {exc}")
                loc.append(v)
            location = np.array(loc)
        else:
            location = _floats(pp, "location", 3, self.fail)
        return self.point_in_ground(frame, location), frame.body

    def muscles(self) -> dict[str, dict]:
        out: dict[str, dict] = {}
        springs: dict[str, dict] = {}
        loads: dict[str, dict] = {}
        fs = self.model_el.find("ForceSet/objects")
        for el in fs if fs is not None else []:
            name = el.get("name", "")
            tag = el.tag
            if tag in N.MUSCLE_CLASSES or tag.endswith("Muscle") or tag == "PathActuator":
                item = self._muscle(el)
                if item is not None:
                    out[name] = item
            elif tag == "PathSpring":
                item = self._muscle(el, spring=True)
                if item is not None:
                    springs[name] = item
            elif tag == "PrescribedForce":
                ld = self._load(el)
                if ld is not None:
                    loads[name] = ld
            else:
                self._drop(f"force {_label(el)} is not a muscle, path actuator, path spring or "
                           "prescribed force: dropped")
        self._attach_springs(out, springs)
        weight = self._weight()
        if weight is not None:
            loads[f"{self.mandible}_weight"] = weight
        self.loads = loads
        return out

    def _weight(self) -> dict | None:
        """The mandible's weight under the model's gravity, as a load at its mass centre (what
        OpenSim's static optimization balances too)."""
        g = _floats(self.model_el, "gravity", 3, self.fail, default=np.zeros(3))
        body = self.bodies[self.mandible]
        mass = float(_text(body, "mass", "0") or 0.0)
        if not mass > 0 or not np.linalg.norm(g) > 0:
            return None
        com = _floats(body, "mass_center", 3, self.fail, default=np.zeros(3))
        self.notes.append(f"gravity {g.tolist()} m/s^2: the mandible's weight ({mass:g} kg) is "
                          f"the load '{self.mandible}_weight' at its mass centre; other bodies "
                          "are fixed, so their weight does not act on the mandible")
        return {"point": self.point_in_ground(_Pose(self.mandible), com), "force": mass * g,
                "el": body}

    def _muscle(self, el: ET.Element, spring: bool = False) -> dict | None:
        points, wraps = self._path_points(el)
        if len(points) < 2:
            self.fail(_label(el), f"its path has {len(points)} point(s); a muscle needs at "
                      "least two (origin and insertion)")
        for w in wraps:
            self._drop(f"wrapping {_label(w)} (object {_text(w, 'wrap_object')!r}) of "
                       f"{_label(el)} dropped: the muscle is a straight line")
        for p in points[1:-1]:
            kind = "via point" if p.tag == "PathPoint" else p.tag
            self._drop(f"{kind} {_label(p)} of {_label(el)} dropped: the muscle is a straight "
                       "line from its first to its last path point")
        for p in (points[0], points[-1]):
            if p.tag in N.DROPPED_PATH_POINTS:
                self._drop(f"{p.tag} {_label(p)} of {_label(el)} kept as a fixed point at the "
                           "default pose")
        (a, body_a), (b, body_b) = (self._point_location(points[0]),
                                    self._point_location(points[-1]))
        on = (body_a == self.mandible, body_b == self.mandible)
        if on[0] == on[1]:
            where = "on the mandible" if on[0] else "off the mandible"
            self._drop(f"{_label(el)} dropped: both ends of its path are {where}, so it exerts "
                       "no force on the mandible")
            return None
        insertion, origin = (a, b) if on[0] else (b, a)
        item: dict[str, Any] = {"origin": origin, "insertion": insertion, "el": el}
        if spring:
            item["stiffness"] = float(_text(el, "stiffness", "nan") or "nan")
            return item
        key = "optimal_force" if el.tag == "PathActuator" else "max_isometric_force"
        fmax = _text(el, key)
        try:
            item["fmax"] = float(fmax) if fmax is not None else float("nan")
        except ValueError:
            item["fmax"] = float("nan")
        if not item["fmax"] > 0:
            self.fail(_label(el), f"needs a positive <{key}>, got {fmax!r}")
        ofl = _text(el, "optimal_fiber_length")
        item["fibre"] = float(ofl) if ofl is not None else None
        return item

    def _attach_springs(self, muscles: dict[str, dict], springs: dict[str, dict]) -> None:
        for sname, sp in springs.items():
            target = None
            if sname.endswith(N.SPRING_SUFFIX) and sname[:-len(N.SPRING_SUFFIX)] in muscles:
                target = sname[:-len(N.SPRING_SUFFIX)]
            else:
                for mname, mu in muscles.items():
                    if (np.allclose(mu["origin"], sp["origin"], atol=1e-9)
                            and np.allclose(mu["insertion"], sp["insertion"], atol=1e-9)):
                        target = mname
                        break
            if target is None or not sp["stiffness"] > 0:
                self._drop(f"path spring {_label(sp['el'])} matches no muscle's path: dropped")
                continue
            muscles[target]["stiffness"] = sp["stiffness"]

    def _functions(self, el: ET.Element, name: str) -> np.ndarray | None:
        fs = None
        for f in el.findall("FunctionSet"):
            if f.get("name") == name:
                fs = f
        if fs is None:
            return None
        objs = fs.find("objects")
        fns = [f for f in (objs if objs is not None else [])]
        if len(fns) != 3:
            self.fail(_label(el), f"<FunctionSet name={name!r}> must hold 3 functions, it "
                      f"holds {len(fns)}")
        vals = []
        for f in fns:
            try:
                v, _ = evaluate(f, 0.0)
            except UnsupportedFunction as exc:
                self.fail(_label(el), f"cannot evaluate {name}: {exc}")
            if f.tag != "Constant":
                self._drop(f"{_label(el)}: {name} is a {f.tag} of time; its value at t = 0 "
                           "is used")
            vals.append(v)
        return np.array(vals)

    def _load(self, el: ET.Element) -> dict | None:
        frame = self._frame_of(el, "socket_frame", "body")
        if frame.body != self.mandible:
            self._drop(f"prescribed force {_label(el)} acts on {frame.body!r}, not on the "
                       "mandible: dropped")
            return None
        force = self._functions(el, "forceFunctions")
        point = self._functions(el, "pointFunctions")
        torque = self._functions(el, "torqueFunctions")
        if torque is not None and np.linalg.norm(torque) > 0:
            self._drop(f"the torque of prescribed force {_label(el)} is dropped: invstat loads "
                       "are forces (add it as two opposite forces if it matters)")
        if force is None:
            self._drop(f"prescribed force {_label(el)} has no force functions: dropped")
            return None
        R, _ = self.poses[frame.body]
        if not _bool(el, "forceIsGlobal", True):
            force = R @ (frame.R @ force)
        if point is None:
            x = self.point_in_ground(frame, np.zeros(3))
        elif _bool(el, "pointIsGlobal", False):
            x = point
        else:
            x = self.point_in_ground(frame, point)
        return {"point": x, "force": force, "el": el}

    # -- mesh ------------------------------------------------------------------------------
    def mesh(self) -> tuple[Path, np.ndarray] | None:
        """The mandible's mesh file and its 4x4 transform (mesh m -> ground m), if any."""
        body = self.bodies[self.mandible]
        found: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = []
        if self.v3:
            for g in body.findall("VisibleObject/geometry_files"):
                for f in (g.text or "").split():
                    found.append((f, np.ones(3), np.eye(3), np.zeros(3)))
            for d in body.findall("VisibleObject/GeometrySet/objects/DisplayGeometry"):
                gfile = _text(d, "geometry_file")
                if gfile:
                    tr = _floats(d, "transform", 6, self.fail, default=np.zeros(6))
                    sc = _floats(d, "scale_factors", 3, self.fail, default=np.ones(3))
                    found.append((gfile, sc, rotation_xyz(tr[:3]), tr[3:]))
        else:
            holders = [(body, _Pose(self.mandible))]
            comps = body.find("components")
            for fr in comps.findall("PhysicalOffsetFrame") if comps is not None else []:
                pose = self._offset_pose(fr, {}, self.mandible)
                if pose.body == self.mandible:
                    holders.append((fr, pose))
            for holder, pose in holders:
                for mesh_el in holder.findall("attached_geometry/Mesh"):
                    mfile = _text(mesh_el, "mesh_file")
                    if mfile:
                        sc = _floats(mesh_el, "scale_factors", 3, self.fail,
                                     default=np.ones(3))
                        found.append((mfile, sc, pose.R, pose.p))
        for fname, sc, R_BF, p_BF in found:
            path = None
            for cand in (self.base / fname, self.base / "Geometry" / fname):
                if cand.is_file():
                    path = cand
                    break
            if path is None:
                self._drop(f"mesh {fname!r} of body {self.mandible!r} not found beside the "
                           "file (or in its Geometry folder): no [mesh] table")
                continue
            if path.suffix.lower() == ".vtp":
                self._drop(f"mesh {fname!r} is a VTK .vtp file, which invstat cannot read: "
                           "convert it to STL and add a [mesh] table")
                continue
            if not np.allclose(sc, sc[0]) or not sc[0] > 0:
                self._drop(f"mesh {fname!r} has non-uniform scale factors {sc.tolist()}: no "
                           "[mesh] table")
                continue
            R_GB, p_GB = self.poses[self.mandible]
            T = np.eye(4)
            T[:3, :3] = R_GB @ R_BF * sc[0]
            T[:3, 3] = R_GB @ p_BF + p_GB
            return path, T
        return None


# --------------------------------------------------------------------------------------------
# building the model
# --------------------------------------------------------------------------------------------
def _transform(meta: Mapping[str, Any] | None, fail: _Fail) -> FrameTransform:
    if meta is None:
        # OpenSim's axes kept: x anterior, y superior, z right; mm
        return FrameTransform(rotation=np.eye(3), origin=np.zeros(3))
    try:
        return FrameTransform.from_dict(meta["transform"])
    except (KeyError, TypeError, ValueError) as exc:
        fail(f"<{N.METADATA_TAG}>", f"the recorded frame transform is unusable ({exc})")
    raise AssertionError  # pragma: no cover


def _plain(v: np.ndarray) -> list[float]:
    return [float(x) + 0.0 for x in v]


def read_osim(path: str | Path, *, mandible: str | None = None,
              out: str | Path | None = None) -> OsimImport:
    """Read an ``.osim`` file into a validated model (see the module docstring).

    Parameters
    ----------
    path : str or Path
    mandible : str, optional
        The mandible body's name (default: ``mandible``, ``jaw`` or ``mandibula``, any case).
    out : str or Path, optional
        Where the model file will be written: the ``[mesh]`` path is made relative to it.

    Returns
    -------
    OsimImport

    Raises
    ------
    ModelFileError
        The file cannot be read or is not XML, not an OpenSim model, has no mandible body, a
        muscle path with fewer than two points, an unsupported joint or function; the message
        names the element.
    """
    path = Path(path)
    file = str(path)
    fail = _Fail(file)
    try:
        tree = ET.parse(path)
    except ET.ParseError as exc:
        raise ModelFileError(f"not an XML file ({exc})", file=file) from None
    except OSError as exc:
        raise ModelFileError(f"cannot read the file: {exc.strerror or exc}", file=file) from None
    r = _Reader(tree.getroot(), file, path.parent, mandible)
    meta = r.meta
    tf = _transform(meta, fail)
    muscles = r.muscles()
    if not muscles:
        fail(f"<Body name={r.mandible!r}>", "no muscle of the model pulls on the mandible "
             "(a muscle or path actuator with one end on it)")
    W_m, joint_names, centre_m, axes_g = r.mandible_twists()

    # twists in the model frame, mm: [v; w] with v of the model origin
    Rt = tf.rotation
    W = []
    for row in W_m:
        v_g, w_g = row[:3], row[3:]
        w = w_g @ Rt
        # velocity of the model origin: ground point x0 = to_osim(0)
        x0 = tf.points_to_osim(np.zeros(3))
        v0 = v_g + np.cross(w_g, x0)
        W.append(np.concatenate([(v0 / tf.scale) @ Rt, w]))
    W_model = np.array(W).reshape(-1, 6)
    centre = tf.points_to_model(centre_m)
    axes = tf.vectors_to_model(axes_g.T).T

    data: dict[str, Any] = {}
    restored = meta is not None
    to_add: list[str] = []
    left = tf.vectors_to_model([0.0, 0.0, -1.0])
    if restored:
        assert meta is not None
        data["name"] = str(meta.get("name") or r.model_el.get("name", ""))
        data["source"] = str(meta.get("source", ""))
        if meta.get("frame"):
            data["frame"] = meta["frame"]
        data["segments"] = {n: ({} if s.get("pivot") is None else {"pivot": s["pivot"]})
                            for n, s in meta.get("segments", {}).items()}
        if not data["segments"]:
            data["segments"] = {DEFAULT_SEGMENT: {}}
        left = np.asarray(_frame_left(meta.get("frame")), float)
        for key, value in (meta.get("extensions") or {}).items():
            data[key] = value
        if meta.get("landmarks"):
            data["landmarks"] = meta["landmarks"]
    else:
        data["name"] = r.model_el.get("name", path.stem)
        data["source"] = f"imported from the OpenSim model {path.name}"
        data["frame"] = {"anterior": [1.0, 0.0, 0.0], "superior": [0.0, 1.0, 0.0]}
        data["segments"] = {DEFAULT_SEGMENT: {}}
        r.notes.append("frame: OpenSim's convention assumed (x anterior, y superior, z right); "
                       "edit [frame] if the model is oriented otherwise")
        to_add.append(f"osteotomy segments: every point is on one segment "
                      f"{DEFAULT_SEGMENT!r}; for a BSSO plan split the mandible into 'distal', "
                      "'proximal_right' and 'proximal_left' (with pivots) in the model file")
    segs = list(data["segments"])

    # supports
    sup_meta = (meta or {}).get("supports") or {}
    markers = _markers(r)
    supports: dict[str, dict] = {}
    if sup_meta and all(n in markers for n in sup_meta):
        for n, s in sup_meta.items():
            supports[n] = {"segment": s.get("segment", segs[0]),
                           "point": _plain(tf.points_to_model(markers[n])),
                           "directions": s["directions"], "unilateral": bool(s.get("unilateral"))}
            # the joint normal / eminence and the support kind (directions follow from them)
            supports[n].update({k: s[k] for k in ("kind", "normal", "eminence_angle") if k in s})
        recorded = support_twists([s["point"] for s in supports.values()],
                                  [s["directions"] for s in supports.values()])
        if not twist_space_equal(recorded, W_model):
            r._drop("the recorded supports no longer allow the joint's motion (the joint was "
                    "changed in OpenSim): supports rebuilt from the joint")
            supports = {}
    if not supports:
        try:
            built = supports_for_twists(W_model, centre, axes, joint_names[0], left=left)
        except InputError as exc:
            fail(f"<{joint_names[0]}>", str(exc))
        for n, p, dirs in built:
            supports[n] = {"segment": segs[0], "point": _plain(p),
                           "directions": [_plain(d) for d in dirs], "unilateral": False}
        r.notes.append(_support_note(joint_names, supports, W_model.shape[0]))
    else:
        r.notes.append(f"supports {', '.join(supports)} restored from the file (they allow the "
                       f"motion of joint(s) {', '.join(joint_names)})")
    for s in supports.values():
        if s.get("kind") == "eminence":
            del s["directions"], s["unilateral"]
    data["supports"] = supports

    mus_meta = (meta or {}).get("muscles") or {}
    data["muscles"] = {}
    no_stiffness = []
    for n, mu in muscles.items():
        mm = mus_meta.get(n, {})
        stress = float(mm.get("max_stress", DEFAULT_MAX_STRESS))
        d: dict[str, Any] = {"segment": mm.get("segment", segs[0]) if mm.get("segment") in segs
                             else segs[0],
                             "origin": _plain(tf.points_to_model(mu["origin"])),
                             "insertion": _plain(tf.points_to_model(mu["insertion"])),
                             "pcsa": mu["fmax"] / stress}
        fibre = mu.get("fibre")
        if fibre is not None and fibre > 0 and mm.get("length_given", not restored):
            d["length"] = fibre / tf.scale
        if "stiffness" in mu:
            d["stiffness"] = mu["stiffness"] * tf.scale
        else:
            no_stiffness.append(n)
        d["max_stress"] = stress
        for key in ("optimal_length", "tendon_ratio"):
            if key in mm:
                d[key] = mm[key]
        data["muscles"][n] = d
    if no_stiffness and not restored:
        to_add.append("stiffnesses: no muscle has a PathSpring, so the spring criterion needs "
                      "muscles.NAME.stiffness (or `invstat calibrate`); the other criteria work "
                      "as they are")
    if not restored:
        to_add.append(f"max_stress: {DEFAULT_MAX_STRESS:g} N/cm^2 assumed, so pcsa = "
                      "max_isometric_force / 40; Fmax is kept exactly")
    load_meta = (meta or {}).get("loads") or {}
    data["loads"] = {}
    for n, ld in r.loads.items():
        lm = load_meta.get(n, {})
        f = tf.vectors_to_model(ld["force"])
        mag = float(np.linalg.norm(f))
        direction = (f / mag) if mag > 0 else np.asarray(lm.get("direction", [0.0, 0.0, -1.0]))
        data["loads"][n] = {"segment": lm.get("segment", segs[0]) if lm.get("segment") in segs
                            else segs[0],
                            "point": _plain(tf.points_to_model(ld["point"])),
                            "direction": _plain(direction), "magnitude": mag}
    mesh = r.mesh()
    if mesh is not None:
        mpath, T_g = mesh
        # mesh (m) -> ground (m) -> model (mm); the [mesh] transform acts after units (m -> mm)
        T = np.eye(4)
        T[:3, :3] = Rt.T @ T_g[:3, :3]
        T[:3, 3] = (T_g[:3, 3] / tf.scale) @ Rt + tf.origin
        rel = _relative(mpath, out)
        data["mesh"] = {"path": rel, "units": "m",
                        "transform": [[float(x) + 0.0 for x in row] for row in T]}
    try:
        model = model_from_dict(data, file=file)
    except ModelFileError as exc:
        raise ModelFileError(f"the imported model does not validate: {exc.reason}", file=file,
                             table=exc.table, key=exc.key) from None
    return OsimImport(model=model, version=r.version, mandible=r.mandible,
                      joints=tuple(joint_names), restored=restored, notes=tuple(r.notes),
                      dropped=tuple(r.dropped), to_add=tuple(to_add))


def import_osim(path: str | Path, *, mandible: str | None = None,
                out: str | Path | None = None) -> tuple[Model, OsimImport]:
    """Import an ``.osim`` file: ``(model, report)`` (see :func:`read_osim`)."""
    rep = read_osim(path, mandible=mandible, out=out)
    return rep.model, rep


def _markers(r: _Reader) -> dict[str, np.ndarray]:
    out = {}
    ms = r.model_el.find("MarkerSet/objects")
    for mk in ms if ms is not None else []:
        if mk.tag != "Marker":
            continue
        frame = r._frame_of(mk, "socket_parent_frame", "body")
        out[mk.get("name", "")] = r.point_in_ground(frame, _floats(mk, "location", 3, r.fail))
    return out


def _frame_left(frame: Mapping[str, Any] | None) -> np.ndarray:
    if not frame:
        return np.array([-1.0, 0.0, 0.0])
    return np.cross(np.asarray(frame["superior"], float), np.asarray(frame["anterior"], float))


def _relative(path: Path, out: str | Path | None) -> str:
    if out is None:
        return str(path.resolve())
    return os.path.relpath(path.resolve(), Path(out).resolve().parent)


def _support_note(joints: list[str], supports: Mapping[str, dict], dof: int) -> str:
    names = ", ".join(supports)
    what = {0: "no motion", 1: "one motion"}.get(dof, f"{dof} motions")
    return (f"joint(s) {', '.join(joints)} allow {what} at the default pose -> supports "
            f"{names} that allow exactly the same; their reactions together are the joint's "
            "reaction force and moment (a moment carried as forces at points 50 mm apart), and "
            "a part of them along the line between two ball supports is statically "
            "indeterminate (the minimum-norm split is reported)")
