"""Export an invstat model to an OpenSim 4.x model file (``.osim``), with the standard library.

Mapping (``docs/opensim.md`` has the full table):

- the skull is OpenSim's ground; the mandible is one body (``mandible``), pre-operative or, with
  a plan, post-operative (the plan applied to every point, :func:`postoperative_model`);
- the supports become the joint that allows the same rigid motions
  (:func:`~invstat.interop.supports.joint_for_supports`; two ball condyles: a ``PinJoint`` about
  the intercondylar axis) and a ``Marker`` at each support point;
- each muscle is a straight two-point path, origin on ground and insertion on the mandible:
  ``Millard2012EquilibriumMuscle`` (default) or ``PathActuator``, with
  ``max_isometric_force`` (``optimal_force``) ``= max_stress * pcsa``, ``optimal_fiber_length`` =
  the belly length and ``tendon_slack_length`` = the rest of the line (at least 1 % of it);
  ``min_control = 0`` and ``max_control = 1`` (the activation ``a = F / Fmax``);
- a muscle's secant stiffness is a ``PathSpring`` on the same path (``<muscle>_stiffness``,
  N/m, resting length = the line length) with ``appliesForce = false``, so it carries the
  number without adding a force;
- each load is a ``PrescribedForce`` on the mandible (point in the body frame, force in ground,
  constant functions);
- the mandible mesh (the model's ``[mesh]`` or the generated one, displaced by the plan) is
  written beside the ``.osim`` as STL in the body frame (m) and attached to the body;
- lengths are metres in OpenSim's axes (x anterior, y superior, z right), gravity is zero (the
  statics have none), and the transform is recorded in the ``<invstat>`` element together with
  what OpenSim has no place for (segments and pivots, support directions, each point's segment,
  ``max_stress``), so that :func:`~invstat.interop.reader.import_osim` restores the model.
"""

from __future__ import annotations

import json
import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from invstat.errors import InputError, InvstatWarning, OptionError
from invstat.interop import names as N
from invstat.interop.postop import postoperative_model
from invstat.interop.supports import JointSpec, joint_for_supports
from invstat.interop.transform import FrameTransform, euler_xyz, model_transform
from invstat.io import refuse_compression, write_text_atomic, writes_directly
from invstat.mesh import displace, export_mesh, join, load_mesh, split_mesh
from invstat.model.model import Model, load_model

__all__ = ["MANDIBLE_MASS_KG", "METADATA_FORMAT", "OsimExport", "export_osim", "osim_text"]

#: kg: mass written for the mandible body (an adult mandible); inertia is that of a solid
#: sphere of radius 40 mm. The statics do not use them (no gravity, no acceleration).
MANDIBLE_MASS_KG = 0.2
_INERTIA_RADIUS_M = 0.04
#: Version tag of the ``<invstat>`` element's JSON.
METADATA_FORMAT = "invstat-osim/1"
#: Smallest tendon slack length, as a fraction of the muscle's line length.
_MIN_TENDON_FRACTION = 0.01
_BAD_NAME = re.compile(r"[\s/\\*+]")


@dataclass(frozen=True)
class OsimExport:
    """What :func:`export_osim` wrote.

    Attributes
    ----------
    path : Path
        The ``.osim`` file.
    mesh_path : Path or None
        The mesh written beside it (None if none).
    model : Model
        The model exported (post-operative if a plan was given).
    joint : JointSpec
        The joint written for the supports.
    joint_name : str
    coordinates : tuple of str
        The joint's coordinate names, in the order of ``joint.twists``.
    transform : FrameTransform
        Model frame (mm) -> OpenSim ground (m).
    notes : tuple of str
        Sentences for the user: the joint chosen and what it means, what was not written.
    """

    path: Path
    mesh_path: Path | None
    model: Model
    joint: JointSpec
    joint_name: str
    coordinates: tuple[str, ...]
    transform: FrameTransform
    notes: tuple[str, ...]


def _num(x: float) -> str:
    """Shortest text that reads back to the same float (``repr``), ``-0`` written as ``0``."""
    x = float(x) + 0.0
    return "0" if x == 0 else repr(x)


def _vec(v) -> str:
    return " ".join(_num(x) for x in np.asarray(v, float).ravel())


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    el = ET.SubElement(parent, tag, attrib)
    if text is not None:
        el.text = text
    return el


def _objects(parent: ET.Element, tag: str, name: str) -> ET.Element:
    s = _sub(parent, tag, name=name) if name else _sub(parent, tag)
    objs = _sub(s, "objects")
    _sub(s, "groups")
    return objs


def _constants(parent: ET.Element, name: str, values) -> None:
    objs = _objects(parent, "FunctionSet", name)
    for v in values:
        c = _sub(objs, "Constant")
        _sub(c, "value", _num(v))


def _check_names(model: Model) -> None:
    for table in ("segments", "supports", "muscles", "loads"):
        for name in getattr(model, table):
            if _BAD_NAME.search(name):
                raise InputError(f"[{table}.{name}]: OpenSim names cannot contain whitespace or "
                                 "any of / \\ * +; rename it before exporting")


def _coordinate_names(joint: JointSpec) -> tuple[str, ...]:
    if joint.kind == "PinJoint":
        return ("jaw_rotation",)
    if joint.kind == "SliderJoint":
        return ("jaw_translation",)
    if joint.kind in ("BallJoint", "FreeJoint"):
        names = ("jaw_rx", "jaw_ry", "jaw_rz")
        return names if joint.kind == "BallJoint" else (*names, "jaw_tx", "jaw_ty", "jaw_tz")
    if joint.kind == "CustomJoint":
        return (tuple(f"jaw_rotation{i + 1}" for i in range(len(joint.rotations)))
                + tuple(f"jaw_translation{i + 1}" for i in range(len(joint.translations))))
    return ()


def _complete_basis(axes: list[np.ndarray]) -> list[np.ndarray]:
    """``axes`` (orthonormal) followed by unit vectors completing an orthonormal basis."""
    out = [np.asarray(a, float) for a in axes]
    for e in np.eye(3):
        if len(out) == 3:
            break
        v = e - sum((e @ u) * u for u in out)
        if np.linalg.norm(v) > 1e-6:
            out.append(v / np.linalg.norm(v))
    return out


def _write_joint(parent: ET.Element, joint: JointSpec, name: str, coords: tuple[str, ...],
                 tf: FrameTransform) -> None:
    el = _sub(parent, joint.kind, name=name)
    _sub(el, "socket_parent_frame", f"{N.GROUND}_offset")
    _sub(el, "socket_child_frame", f"{N.MANDIBLE}_offset")
    cs = _sub(el, "coordinates")
    for c in coords:
        co = _sub(cs, "Coordinate", name=c)
        _sub(co, "default_value", "0")
    frames = _sub(el, "frames")
    centre = tf.points_to_osim(joint.centre)
    Rj = tf.vectors_to_osim(joint.axes.T).T  # columns: joint axes in OpenSim ground
    angles = euler_xyz(Rj)
    for frame, owner in ((f"{N.GROUND}_offset", f"/{N.GROUND}"),
                         (f"{N.MANDIBLE}_offset", f"/bodyset/{N.MANDIBLE}")):
        f = _sub(frames, "PhysicalOffsetFrame", name=frame)
        _sub(f, "socket_parent", owner)
        _sub(f, "translation", _vec(centre))
        _sub(f, "orientation", _vec(angles))
    if joint.kind != "CustomJoint":
        return
    # axes in the joint frame (whose axes are joint.axes)
    rot = [joint.axes.T @ np.asarray(a) for a in joint.rotations]
    tra = [joint.axes.T @ np.asarray(a) for a in joint.translations]
    st = _sub(el, "SpatialTransform")
    n_rot = len(rot)
    for kind, used, offset in (("rotation", rot, 0), ("translation", tra, n_rot)):
        basis = _complete_basis(used)
        for i, axis in enumerate(basis):
            ta = _sub(st, "TransformAxis", name=f"{kind}{i + 1}")
            _sub(ta, "coordinates", coords[offset + i] if i < len(used) else "")
            _sub(ta, "axis", _vec(axis))
            if i < len(used):
                fn = _sub(ta, "LinearFunction", name="function")
                _sub(fn, "coefficients", "1 0")
            else:
                fn = _sub(ta, "Constant", name="function")
                _sub(fn, "value", "0")


def _path(parent: ET.Element, muscle_name: str, origin_m, insertion_m) -> None:
    gp = _sub(parent, "GeometryPath", name="path")
    pts = _objects(gp, "PathPointSet", "")
    for suffix, frame, loc in (("origin", f"/{N.GROUND}", origin_m),
                               ("insertion", f"/bodyset/{N.MANDIBLE}", insertion_m)):
        pp = _sub(pts, "PathPoint", name=f"{muscle_name}-{suffix}")
        _sub(pp, "socket_parent_frame", frame)
        _sub(pp, "location", _vec(loc))


def _joint_note(joint: JointSpec, name: str, model: Model, tf: FrameTransform) -> str:
    sup = ", ".join(model.supports)
    if joint.kind == "PinJoint":
        e = tf.vectors_to_osim(joint.rotations[0])
        return (f"supports ({sup}) -> {joint.kind} {name!r} about the axis through them "
                f"(OpenSim direction {np.round(e, 6).tolist()}, coordinate 'jaw_rotation' "
                "positive closes the jaw); OpenSim reports the joint's reaction force and "
                "moment at its centre, invstat the forces at each support")
    if joint.kind == "WeldJoint":
        return (f"supports ({sup}) hold the mandible completely -> WeldJoint {name!r}; "
                "muscle forces are then not determined by equilibrium")
    return (f"supports ({sup}) allow {joint.dof} motion(s) -> {joint.kind} {name!r}; OpenSim "
            "reports the joint's reaction force and moment at its centre, invstat the forces "
            "at each support")


def _metadata(model: Model, source_model: Model, plan: Mapping[str, float], tf: FrameTransform,
              joint: JointSpec, joint_name: str, coords: tuple[str, ...],
              mesh_info: dict | None) -> dict:
    ext = {k: v for k, v in model.to_dict().items()
           if k in model.extensions and k != "mesh"}
    return {
        "format": METADATA_FORMAT,
        "transform": tf.to_dict(),
        "name": model.name, "source": model.source,
        "frame": ({"anterior": list(model.frame.anterior),
                   "superior": list(model.frame.superior)} if model.frame_given else None),
        "plan": {k: v for k, v in plan.items() if v},
        "joint": {"name": joint_name, "kind": joint.kind, "coordinates": list(coords)},
        "segments": {n: {"pivot": None if s.pivot is None else list(s.pivot)}
                     for n, s in model.segments.items()},
        "supports": {n: {"segment": s.segment, "directions": [list(d) for d in s.directions],
                         "unilateral": s.unilateral,
                         **({"kind": s.kind} if s.kind != "ball" else {}),
                         **({"normal": list(s.normal)} if s.normal is not None else {}),
                         **({"eminence_angle": s.eminence_angle}
                            if s.eminence_angle is not None else {})}
                     for n, s in model.supports.items()},
        "muscles": {n: {"segment": m.segment, "max_stress": m.max_stress,
                        "length_given": m.length is not None,
                        **({"optimal_length": m.optimal_length, "tendon_ratio": m.tendon_ratio}
                           if m.optimal_length is not None else {})}
                    for n, m in model.muscles.items()},
        "loads": {n: {"segment": ld.segment,
                      **({"direction": list(ld.direction)} if ld.magnitude == 0 else {})}
                  for n, ld in model.loads.items()},
        "extensions": ext,
        "landmarks": {n: list(x) for n, x in model.landmarks.items()},
        "mesh": mesh_info,
    }


def osim_text(model: Model | str | Path, *, plan: Mapping[str, float] | None = None,
              actuator: str = "Millard2012EquilibriumMuscle", mesh_file: str | None = None,
              ) -> tuple[str, OsimExport]:
    """The ``.osim`` XML text of a model (nothing written).

    Parameters
    ----------
    model : Model, path or bundled name
    plan : mapping, optional
        Osteotomy plan applied to every point before export (mm, degrees).
    actuator : {"Millard2012EquilibriumMuscle", "PathActuator"}
    mesh_file : str, optional
        File name (relative to the ``.osim``) of a mesh to attach to the mandible; its
        vertices must be in the mandible body frame, metres.

    Returns
    -------
    text : str
    info : OsimExport
        With ``path`` and ``mesh_path`` empty (``Path()``, None).

    Raises
    ------
    OptionError
        Unknown ``actuator``.
    InputError
        Names OpenSim cannot carry, supports that allow a screw motion.
    PlanError
        An invalid plan.
    """
    if actuator not in N.ACTUATOR_CLASSES:
        raise OptionError(f"unknown actuator {actuator!r}; choose one of "
                          f"{', '.join(N.ACTUATOR_CLASSES)}")
    source_model = load_model(model)
    plan_values = {k: float(v) for k, v in (plan or {}).items()}
    m = postoperative_model(source_model, plan_values)
    _check_names(m)
    tf = model_transform(m.frame)
    joint = joint_for_supports(m, ground_axes=tf.rotation.T)
    coords = _coordinate_names(joint)
    joint_name = N.JOINT

    doc = ET.Element("OpenSimDocument", Version=N.DOCUMENT_VERSION)
    root = _sub(doc, "Model", name=(m.name or "invstat_model").replace(" ", "_"))
    _sub(root, "credits", "Exported by invstat (optimisation-based inverse statics of the "
                          "masticatory system); the <invstat> element lets invstat read it back")
    _sub(root, "publications", m.source or "")
    _sub(root, "length_units", "meters")
    _sub(root, "force_units", "N")
    _sub(root, "gravity", "0 0 0")
    _sub(root, "Ground", name=N.GROUND)

    mandible_pts = ([s.point for s in m.supports.values()]
                    + [mu.insertion for mu in m.muscles.values()]
                    + [ld.point for ld in m.loads.values()])
    com = tf.points_to_osim(np.mean(np.asarray(mandible_pts, float), axis=0))
    bodies = _objects(root, "BodySet", "bodyset")
    body = _sub(bodies, "Body", name=N.MANDIBLE)
    if mesh_file is not None:
        ag = _sub(body, "attached_geometry")
        mesh_el = _sub(ag, "Mesh", name=f"{N.MANDIBLE}_mesh")
        _sub(mesh_el, "socket_frame", "..")
        _sub(mesh_el, "scale_factors", "1 1 1")
        _sub(mesh_el, "mesh_file", mesh_file)
    _sub(body, "mass", _num(MANDIBLE_MASS_KG))
    _sub(body, "mass_center", _vec(com))
    inertia = 0.4 * MANDIBLE_MASS_KG * _INERTIA_RADIUS_M ** 2
    _sub(body, "inertia", _vec([inertia, inertia, inertia, 0, 0, 0]))

    joints = _objects(root, "JointSet", "jointset")
    _write_joint(joints, joint, joint_name, coords, tf)

    forces = _objects(root, "ForceSet", "forceset")
    for mu in m.muscles.values():
        o = tf.points_to_osim(mu.origin)
        x = tf.points_to_osim(mu.insertion)
        el = _sub(forces, actuator, name=mu.name)
        _sub(el, "min_control", "0")
        _sub(el, "max_control", "1")
        _path(el, mu.name, o, x)
        if actuator == "PathActuator":
            _sub(el, "optimal_force", _num(mu.fmax))
        else:
            line = mu.line_length * tf.scale
            fibre = mu.belly_length * tf.scale
            tendon = max(line - fibre, _MIN_TENDON_FRACTION * line)
            _sub(el, "max_isometric_force", _num(mu.fmax))
            _sub(el, "optimal_fiber_length", _num(fibre))
            _sub(el, "tendon_slack_length", _num(tendon))
            _sub(el, "pennation_angle_at_optimal", "0")
            _sub(el, "minimum_activation", "0")
            _sub(el, "ignore_tendon_compliance", "true")
        if mu.stiffness is not None:
            sp = _sub(forces, "PathSpring", name=f"{mu.name}{N.SPRING_SUFFIX}")
            _sub(sp, "appliesForce", "false")
            _path(sp, f"{mu.name}{N.SPRING_SUFFIX}", o, x)
            _sub(sp, "resting_length", _num(mu.line_length * tf.scale))
            _sub(sp, "stiffness", _num(mu.stiffness / tf.scale))  # N/mm -> N/m
            _sub(sp, "dissipation", "0")
    for ld in m.loads.values():
        el = _sub(forces, "PrescribedForce", name=ld.name)
        _sub(el, "socket_frame", f"/bodyset/{N.MANDIBLE}")
        _sub(el, "pointIsGlobal", "false")
        _sub(el, "forceIsGlobal", "true")
        _constants(el, "forceFunctions", tf.vectors_to_osim(ld.force))
        _constants(el, "pointFunctions", tf.points_to_osim(ld.point))

    markers = _objects(root, "MarkerSet", "markerset")
    for s in m.supports.values():
        mk = _sub(markers, "Marker", name=s.name)
        _sub(mk, "socket_parent_frame", f"/bodyset/{N.MANDIBLE}")
        _sub(mk, "location", _vec(tf.points_to_osim(s.point)))

    mesh_info = None if mesh_file is None else {"file": mesh_file}
    meta = _metadata(m, source_model, plan_values, tf, joint, joint_name, coords, mesh_info)
    _sub(root, N.METADATA_TAG, json.dumps(meta, indent=1))
    ET.indent(doc, space="\t")
    text = ('<?xml version="1.0" encoding="UTF-8" ?>\n'
            + ET.tostring(doc, encoding="unicode") + "\n")
    notes = [_joint_note(joint, joint_name, m, tf)]
    if any(s.unilateral for s in m.supports.values()):
        notes.append("unilateral supports are written as the joint, which holds in both "
                     "directions: OpenSim does not keep the reactions from pulling")
    if len(m.segments) > 1:
        notes.append(f"the segments ({', '.join(m.segments)}) are one rigid body in OpenSim; "
                     "invstat keeps them in the <invstat> element")
    info = OsimExport(path=Path(), mesh_path=None, model=m, joint=joint,
                      joint_name=joint_name, coordinates=coords, transform=tf,
                      notes=tuple(notes))
    return text, info


def _write_mesh(model: Model, plan: Mapping[str, float], tf: FrameTransform, path: Path,
                required: bool) -> Path | None:
    try:
        surface = load_mesh(model, check=False)
    except InputError as exc:
        if required:
            raise
        warnings.warn(f"no mesh written: {exc}", InvstatWarning, stacklevel=3)
        return None
    if any(plan.values()):
        surface = join(displace(split_mesh(surface, model, warn=False), model, plan))
    surface = surface.copy()
    surface.vertices = tf.points_to_osim(surface.vertices)
    return export_mesh(surface, path)


def export_osim(model: Model | str | Path, path: str | Path, *,
                plan: Mapping[str, float] | None = None,
                actuator: str = "Millard2012EquilibriumMuscle",
                mesh: bool | None = None) -> OsimExport:
    """Write a model (pre- or post-operative) as an OpenSim 4.x ``.osim`` file.

    Parameters
    ----------
    model : Model, path or bundled name
    path : str or Path
        The ``.osim`` file to write (atomically).
    plan : mapping, optional
        Osteotomy plan applied to every point (mm, degrees); the mesh is split and displaced
        with it.
    actuator : {"Millard2012EquilibriumMuscle", "PathActuator"}
        The OpenSim class of the muscles.
    mesh : bool or None
        Write the mandible mesh beside the file as ``<stem>_mandible.stl`` and attach it. None
        (default): if the model has a ``[mesh]`` or the generated default mesh can be built
        for it (a warning says why not otherwise); True: required; False: no mesh.

    Returns
    -------
    OsimExport

    Raises
    ------
    InputError, OptionError, PlanError
        See :func:`osim_text`; a missing mesh when ``mesh=True``.
    """
    path = Path(path)
    refuse_compression(path, "an OpenSim model (.osim)")
    if writes_directly(path):  # /dev/null or a pipe: no mesh file beside it
        if mesh:
            raise InputError(f"cannot write the mesh beside {str(path)!r} (a device or a pipe); "
                             "write the model to a file, or use --no-mesh")
        mesh = False
    source = load_model(model)
    plan_values = {k: float(v) for k, v in (plan or {}).items()}
    post = postoperative_model(source, plan_values)
    tf = model_transform(post.frame)
    mesh_path = None
    if mesh is not False:
        mesh_path = _write_mesh(source, plan_values, tf,
                                path.with_name(f"{path.stem}_{N.MANDIBLE}.stl"),
                                required=bool(mesh))
    text, info = osim_text(source, plan=plan_values, actuator=actuator,
                           mesh_file=None if mesh_path is None else mesh_path.name)
    write_text_atomic(path, text)
    return OsimExport(path=path, mesh_path=mesh_path, model=info.model, joint=info.joint,
                      joint_name=info.joint_name, coordinates=info.coordinates,
                      transform=info.transform, notes=info.notes)
