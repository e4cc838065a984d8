"""Mandible surface meshes: loading and checking, a generated default mesh, the sagittal split,
post-operative segments and their export.

The mesh layer: ``trimesh`` (and ``manifold3d``, the boolean engine trimesh uses) are imported
inside the functions (``invstat.personalise`` uses trimesh's registration the same way).

The model file may name a mesh and place the osteotomy cuts (see ``docs/mesh.md``)::

    [mesh]
    path = "jaw.stl"        # relative to the model file; STL, PLY, OBJ, OFF, GLB
    units = "mm"            # "mm" | "cm" | "m" (scaled to mm before the transform)
    transform = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # mesh -> model frame
    tolerance = 3.0         # mm: every mandibular model point must lie this close to the surface

    [split]                 # sagittal split (Obwegeser, Dal Pont modification), per side
    medial_cut_below_condyle = 24.0        # mm
    buccal_cut_anterior_of_condyle = 44.0  # mm
    sagittal_cut_medial_of_condyle = 2.0   # mm
    sagittal_cut_yaw = 23.0                # deg
    # [split.right] / [split.left]: the same keys for one side only

Without a ``[mesh]`` table the generated default mesh (:func:`default_mesh`, built from the
bundled model's landmarks) is used.

Segment regions (which segment a point belongs to) are defined in
:mod:`invstat.statics.segments`.

The bundled models name the bundled CT-derived template mandible as
``path = "invstat:template_mandible.ply"``: a path starting with ``invstat:`` names a file
shipped with invstat (package data), wherever the model file is.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from invstat import tolerances as tol
from invstat.errors import InputError, InvstatWarning, ModelFileError
from invstat.io import atomic_path
from invstat.model.model import load_model
from invstat.statics.equilibrium import equilibrium
from invstat.statics.plan import transform_points
from invstat.statics.segments import (
    SEGMENT_NAMES,
    SPLIT_DEFAULTS,
    SplitPlanes,
    check_assignment,
    classify_points,
    finite_number,
    model_label,
    model_points,
    split_planes,
)

__all__ = [
    "BUNDLED_MESHES",
    "BUNDLED_PREFIX",
    "MESH_DEFAULTS",
    "MESH_FORMATS",
    "SEGMENT_NAMES",
    "SPLIT_DEFAULTS",
    "UNITS",
    "ContactReport",
    "MeshCheck",
    "MeshSpec",
    "PointCheck",
    "SplitPlanes",
    "check_assignment",
    "check_mesh",
    "classify_points",
    "closed_shells",
    "contact_report",
    "default_mesh",
    "displace",
    "export_mesh",
    "join",
    "load_mesh",
    "mesh_spec",
    "model_points",
    "split_mesh",
    "split_planes",
]

#: Length units a mesh file may be in, and their factor to mm.
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
#: File extensions :func:`export_mesh` writes.
MESH_FORMATS = ("stl", "ply", "obj")
#: ``[mesh] path`` prefix naming a mesh bundled with invstat (package data).
BUNDLED_PREFIX = "invstat:"
#: The meshes bundled with invstat (``path = "invstat:NAME"``).
BUNDLED_MESHES = ("template_mandible.ply",)
#: Defaults of the ``[mesh]`` keys.
MESH_DEFAULTS: dict[str, Any] = {"path": None, "units": "mm", "transform": None,
                                 "tolerance": tol.MESH_POINT_DISTANCE_MM}


# --------------------------------------------------------------------------------------------
# [mesh] table
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MeshSpec:
    """The validated ``[mesh]`` table of a model file.

    Attributes
    ----------
    path : Path
        Mesh file, resolved against the model file's folder.
    units : str
        ``mm``, ``cm`` or ``m``.
    transform : (4, 4) float
        Homogeneous mesh -> model-frame transform, applied after scaling to mm.
    tolerance : float, mm
        Largest allowed distance of a mandibular model point from the surface.
    """

    path: Path
    units: str = "mm"
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))
    tolerance: float = tol.MESH_POINT_DISTANCE_MM


def mesh_spec(model) -> MeshSpec | None:
    """The model's ``[mesh]`` table, validated; None when the model names no mesh.

    Raises
    ------
    ModelFileError
        Unknown key, missing ``path``, unknown ``units``, a ``transform`` that is not a 4x4
        rigid (or uniformly scaled) homogeneous matrix, a non-positive ``tolerance``; the message
        names the file, ``[mesh]`` and the key.
    """
    raw = model.extensions.get("mesh")
    if raw is None:
        return None
    file = model_label(model)
    unknown = sorted(set(raw) - set(MESH_DEFAULTS))
    if unknown:
        raise ModelFileError(f"unknown key; [mesh] keys are {', '.join(MESH_DEFAULTS)}",
                             file=file, table="mesh", key=unknown[0])
    if "path" not in raw:
        raise ModelFileError("missing; give the mesh file (STL, PLY or OBJ) relative to the "
                             "model file", file=file, table="mesh", key="path")
    if not isinstance(raw["path"], str) or not raw["path"]:
        raise ModelFileError(f"expected a file name, got {raw['path']!r}", file=file,
                             table="mesh", key="path")
    path = Path(raw["path"])
    if raw["path"].startswith(BUNDLED_PREFIX):
        name = raw["path"][len(BUNDLED_PREFIX):]
        path = Path(str(resources.files("invstat.data").joinpath(name)))
        if not name or "/" in name or "\\" in name or not path.is_file():
            raise ModelFileError(f"no mesh named {name!r} is bundled with invstat; bundled: "
                                 f"{', '.join(BUNDLED_MESHES)}", file=file, table="mesh",
                                 key="path")
    elif not path.is_absolute():
        base = Path(model.path).parent if model.path else Path.cwd()
        path = base / path
    units = raw.get("units", "mm")
    if units not in UNITS:
        raise ModelFileError(f"unknown units {units!r}; use one of {', '.join(UNITS)}",
                             file=file, table="mesh", key="units")
    T: np.ndarray = np.eye(4)
    if raw.get("transform") is not None:
        try:
            T = np.asarray(raw["transform"], float)
        except (TypeError, ValueError):
            T = np.zeros(0)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ModelFileError("expected a 4x4 homogeneous matrix (4 rows of 4 numbers) "
                                 "mapping mesh coordinates (after units) to the model frame",
                                 file=file, table="mesh", key="transform")
        R = T[:3, :3]
        s = abs(np.linalg.det(R)) ** (1 / 3) if np.linalg.det(R) != 0 else 0.0
        if (not np.allclose(T[3], [0, 0, 0, 1]) or s == 0
                or not np.allclose(R.T @ R, s * s * np.eye(3), atol=1e-6 * s * s)):
            raise ModelFileError("the upper-left 3x3 block must be a rotation (optionally "
                                 "uniformly scaled or mirrored) and the last row [0, 0, 0, 1]",
                                 file=file, table="mesh", key="transform")
    tolerance = finite_number(raw.get("tolerance", MESH_DEFAULTS["tolerance"]), file, "mesh",
                        "tolerance", positive=True)
    return MeshSpec(path=path, units=units, transform=T, tolerance=tolerance)


# --------------------------------------------------------------------------------------------
# trimesh <-> manifold
# --------------------------------------------------------------------------------------------
def _to_manifold(mesh):
    import manifold3d

    try:
        m = manifold3d.Manifold(manifold3d.Mesh64(
            vert_properties=np.array(np.asarray(mesh.vertices), dtype=np.float64, order="C"),
            tri_verts=np.array(np.asarray(mesh.faces), dtype=np.uint64, order="C")))
        status = m.status()
    except Exception as exc:  # manifold3d raises ManifoldError for a non-manifold input
        status = f"{type(exc).__name__}: {exc}"
    if status != manifold3d.Error.NoError:
        raise InputError(f"the mesh is not an oriented closed 2-manifold ({status}); "
                         f"repair it (e.g. close holes, orient the faces consistently, remove "
                         f"self-intersections) first")
    return m


def _clean(m):
    """Drop the zero-volume slivers a boolean of coplanar faces can leave."""
    parts = m.decompose()
    if len(parts) <= 1:
        return m
    total = sum(abs(p.volume()) for p in parts)
    keep = [p for p in parts if p.volume() > tol.MESH_SLIVER_RTOL * total]
    return _compose(keep)


def _compose(parts):
    """One manifold of disjoint pieces: ``Manifold.compose`` where manifold3d has it (< 4.0),
    else their boolean union (the same body for disjoint pieces)."""
    import manifold3d

    if len(parts) == 1:
        return parts[0]
    compose = getattr(manifold3d.Manifold, "compose", None)
    if compose is not None:
        return compose(parts)
    return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)


def _from_manifold(m):
    import trimesh

    mm = _clean(m).to_mesh64()
    return trimesh.Trimesh(vertices=np.asarray(mm.vert_properties)[:, :3],
                           faces=np.asarray(mm.tri_verts), process=False)


# --------------------------------------------------------------------------------------------
# the generated default mesh
# --------------------------------------------------------------------------------------------
def _landmarks(model) -> dict[str, np.ndarray]:
    """Left-side landmarks of the model (right-side entries mirrored), in (L, P, U) coordinates
    relative to the midline point: L = left, P = posterior, U = superior (mm)."""
    A = np.asarray(model.frame.anterior, float)
    U = np.asarray(model.frame.superior, float)
    L = np.asarray(model.frame.left, float)
    mid = model.midline_point()

    def lpu(x):
        d = np.asarray(x, float) - mid
        return np.array([abs(d @ L), -(d @ A), d @ U])

    want = {"condyle": ("supports", "condyle"),
            "bite": ("loads", "bite"),
            "superficial_masseter": ("muscles", "superficial_masseter"),
            "deep_masseter": ("muscles", "deep_masseter"),
            "medial_pterygoid": ("muscles", "medial_pterygoid"),
            "anterior_temporalis": ("muscles", "anterior_temporalis"),
            "middle_temporalis": ("muscles", "middle_temporalis"),
            "posterior_temporalis": ("muscles", "posterior_temporalis")}
    out = {}
    for key, (kind, prefix) in want.items():
        table = getattr(model, kind)
        pts = []
        for name, item in table.items():
            if name.startswith(prefix):
                p = item.insertion if kind == "muscles" else item.point
                pts.append(lpu(p))
        if not pts:
            raise InputError(f"the default mandible mesh is built from the landmarks of the "
                             f"bundled models; model {model.name!r} has no {kind[:-1]} named "
                             f"{prefix}*; give the model a [mesh] table instead")
        out[key] = np.mean(pts, axis=0)
    out["_frame"] = np.array([L, -A, U])
    out["_mid"] = mid
    return out


def _ellipsoid(center, radii, segments):
    import manifold3d

    return manifold3d.Manifold.sphere(1.0, segments).scale(list(radii)).translate(list(center))


def _default_parts(lm: Mapping[str, np.ndarray], segments: int):
    """Convex pieces of the left half (in L, P, U coordinates), each a hull of spheres."""
    import manifold3d

    sph = manifold3d.Manifold.sphere

    def ball(c, r):
        return sph(r, segments).translate(list(map(float, c)))

    C, B = lm["condyle"], lm["bite"]
    SM, MP, DM = lm["superficial_masseter"], lm["medial_pterygoid"], lm["deep_masseter"]
    AT = lm["anterior_temporalis"]
    T = (lm["middle_temporalis"] + lm["posterior_temporalis"]) / 2  # coronoid tip
    # The body: stadium sections (alveolar crest ball over inferior-border ball) along the
    # dental arch, from the symphysis through the first molar (bite point on the occlusal
    # surface) to the gonial angle below the masseter/pterygoid insertions.
    occl = B[2]                                   # occlusal level at the first molar
    angle = (SM + MP) / 2                         # insertion area at the angle
    sections = [  # (L, P, top U, bottom U, half thickness)
        (0.0, B[1] - 24.0, occl - 5.0, occl - 38.0, 6.5),    # symphysis, incisors
        (B[0] * 0.5, B[1] - 18.0, occl - 3.0, occl - 38.0, 6.5),  # canine
        (B[0] * 0.8, B[1] - 8.0, occl - 1.0, occl - 36.0, 6.5),   # premolars
        (B[0], B[1] + 2.0, occl, occl - 34.0, 6.5),               # first molar
        (B[0] + 4.5, B[1] + 16.0, occl, occl - 30.0, 7.0),        # second/third molar
        (B[0] + 10.5, B[1] + 27.0, occl - 1.0, occl - 26.0, 6.5), # retromolar, ramus root
        (angle[0] - 1.5, angle[1] - 4.0, occl - 4.0, angle[2] - 10.0, 4.0),
        (angle[0] + 1.0, angle[1] + 6.0, occl - 10.0, angle[2] - 7.0, 3.0),  # gonial angle
    ]
    parts = []
    prev = None
    for lx, py, top, bot, t in sections:
        # the alveolar part is narrower than the basal bone: crest ball 2 mm thinner
        tc = max(t - 2.0, 2.5)
        sec = [(np.array([lx, py, top - tc]), tc), (np.array([lx, py, bot + t]), t)]
        if prev is not None:
            parts.append(manifold3d.Manifold.batch_hull(
                [ball(c, rad) for c, rad in (*prev, *sec)]))
        prev = sec
    # The ramus plate: from the angle to the sigmoid notch, through the deep masseter insertion.
    r = 3.0
    neck = np.array([C[0] - 3.5, C[1] - 2.0, C[2] - 16.0])
    notch = np.array([(DM[0] + AT[0]) / 2, (AT[1] + C[1]) / 2, C[2] - 15.0])
    parts.append(manifold3d.Manifold.batch_hull([
        ball([angle[0] + 1.0, angle[1] + 6.0, angle[2] - 4.0], r),   # posterior-inferior
        ball([AT[0] + 2.5, AT[1], angle[2] - 2.0], r + 0.5),         # anterior-inferior
        ball([DM[0] - 1.5, DM[1], DM[2]], r),                        # deep masseter area
        ball([AT[0] + 2.5, AT[1] - 1.0, AT[2]], r),                  # anterior border
        ball(notch, r - 0.5), ball(neck, r + 0.5)]))
    # The coronoid process: from the anterior border up to the temporalis tip.
    parts.append(manifold3d.Manifold.batch_hull([
        ball([AT[0] + 2.5, AT[1] - 1.0, AT[2]], r),
        ball([AT[0] + 4.0, AT[1] + 4.0, AT[2] + 3.0], r - 0.5),
        ball([T[0] - 1.0, T[1] - 0.3, T[2] - 2.5], 2.5)]))
    # The condylar process: neck and an ellipsoidal head whose centre lies 1.5 mm below the
    # condyle centre of the model (so the centre is ~2.5 mm inside the articular surface).
    head = _ellipsoid([C[0], C[1], C[2] - 1.5], [8.5, 4.5, 4.0], segments)
    parts.append(manifold3d.Manifold.batch_hull([head, ball(neck, r + 0.5),
                                                 ball(neck + np.array([0.0, 3.0, -4.0]), r)]))
    return parts


_DEFAULT_CACHE: dict[tuple, Any] = {}


def default_mesh(model="default", *, segments: int = 32):
    """The generated default mandible: a watertight surface built from the model's landmarks.

    The body follows the dental arch from the symphysis through the first-molar bite point to
    the gonial angle, the rami rise through the masseter insertions to the sigmoid notch, the
    coronoid processes reach the temporalis insertions and the condylar heads enclose the
    condyle centres. Every piece is the convex hull of a few spheres; the pieces and the mirror
    image of the left half are joined by a boolean union (manifold3d). The result is
    deterministic (the same landmarks give the same mesh) and cached.

    Parameters
    ----------
    model : Model or str
        A model with the bundled landmark names (condyle supports, a bite load, the masseter,
        medial pterygoid and temporalis insertions); default: the bundled default model.
    segments : int
        Sphere resolution (segments around a great circle).

    Returns
    -------
    trimesh.Trimesh
        mm, model frame; watertight.
    """
    import manifold3d

    model = load_model(model)
    lm = _landmarks(model)
    key = (tuple(np.round(np.concatenate([v.ravel() for v in lm.values()]), 9)), segments)
    if key in _DEFAULT_CACHE:
        return _DEFAULT_CACHE[key].copy()
    half = manifold3d.Manifold.batch_boolean(_default_parts(lm, segments),
                                             manifold3d.OpType.Add)
    whole = half + half.mirror([1.0, 0.0, 0.0])
    # (L, P, U) -> model frame
    F = lm["_frame"]                                 # rows L, P, U in the model frame
    T = np.zeros((3, 4))
    T[:, :3] = F.T
    T[:, 3] = lm["_mid"]
    whole = whole.transform(T)
    mesh = _from_manifold(whole)
    if mesh.volume < 0:
        mesh.invert()
    _DEFAULT_CACHE[key] = mesh
    return mesh.copy()


# --------------------------------------------------------------------------------------------
# loading and checking
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointCheck:
    """Distance of one model point from the mesh surface."""

    name: str
    kind: str
    segment: str
    point: np.ndarray
    distance: float
    inside: bool
    ok: bool


@dataclass(frozen=True)
class MeshCheck:
    """Result of :func:`check_mesh`.

    Attributes
    ----------
    watertight : bool
    volume : float, mm^3
    area : float, mm^2
    tolerance : float, mm
    points : tuple of PointCheck
    """

    watertight: bool
    volume: float
    area: float
    tolerance: float
    points: tuple[PointCheck, ...]

    @property
    def failures(self) -> list[PointCheck]:
        """The points farther than ``tolerance`` from the surface."""
        return [p for p in self.points if not p.ok]

    @property
    def ok(self) -> bool:
        return self.watertight and not self.failures

    @property
    def max_distance(self) -> float:
        return max((p.distance for p in self.points), default=0.0)


def check_mesh(mesh, model, *, tolerance: float | None = None) -> MeshCheck:
    """Check a mandible mesh against a model: closed surface, and every mandibular point
    (insertions, supports, loads) within ``tolerance`` of the surface.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        mm, model frame.
    model : Model
    tolerance : float, mm, optional
        Default: the model's ``[mesh] tolerance``, else
        :data:`invstat.tolerances.MESH_POINT_DISTANCE_MM`.

    Returns
    -------
    MeshCheck
    """
    import trimesh

    if tolerance is None:
        spec = mesh_spec(model)
        tolerance = spec.tolerance if spec is not None else tol.MESH_POINT_DISTANCE_MM
    pts = model_points(model)
    P = np.array([p for *_, p in pts]).reshape(-1, 3)
    if len(P):
        _, dist, _ = trimesh.proximity.closest_point(mesh, P)
        inside = mesh.contains(P) if mesh.is_watertight else np.zeros(len(P), bool)
    else:
        dist, inside = np.zeros(0), np.zeros(0, bool)
    checks = tuple(PointCheck(n, k, s, p, float(d), bool(i), bool(d <= tolerance))
                   for (n, k, s, p), d, i in zip(pts, dist, inside, strict=True))
    return MeshCheck(watertight=bool(mesh.is_watertight), volume=float(mesh.volume),
                     area=float(mesh.area), tolerance=float(tolerance), points=checks)


def _read_mesh(path: Path, file: str):
    """The triangle mesh in ``path`` (units of the file, vertices merged).

    Raises
    ------
    ModelFileError
        For a file trimesh cannot read or that holds no triangles, naming ``file``, ``[mesh]``
        and ``path``.
    """
    import trimesh

    def fail(why: str):
        return ModelFileError(f"cannot read the mesh {path}: {why}", file=file, table="mesh",
                              key="path")

    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except ImportError as exc:  # trimesh guesses the encoding of text it cannot decode
        raise fail("it is not a binary mesh and not UTF-8 text (an ASCII STL, OBJ or PLY must "
                   f"be plain ASCII/UTF-8; trimesh: {exc})") from None
    except Exception as exc:  # trimesh raises many kinds for a bad file
        raise fail(" ".join(str(exc).split()) or type(exc).__name__) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ModelFileError(f"{path} holds no triangle mesh", file=file, table="mesh",
                             key="path")
    return mesh


def load_mesh(model, *, check: bool = True):
    """The model's mandible mesh (its ``[mesh]`` file, or the generated default mesh).

    Parameters
    ----------
    model : Model or str
    check : bool
        Check the closed surface (error) and the point distances (one :class:`InvstatWarning`
        listing every point farther than the tolerance).

    Returns
    -------
    trimesh.Trimesh
        mm, model frame.

    Raises
    ------
    ModelFileError
        Unreadable mesh file, unsupported format, or (``check``) not a closed surface; the
        message names the model file, ``[mesh]`` and ``path``.
    """
    import trimesh

    model = load_model(model)
    spec = mesh_spec(model)
    if spec is None:
        mesh = default_mesh(model)
        tolerance = tol.MESH_POINT_DISTANCE_MM
        where = "the generated default mesh"
    else:
        file = model_label(model)
        if not spec.path.is_file():
            raise ModelFileError(f"no such mesh file: {spec.path}", file=file, table="mesh",
                                 key="path")
        mesh = _read_mesh(spec.path, file)
        mesh.apply_scale(UNITS[spec.units])
        mesh.apply_transform(spec.transform)
        if not mesh.is_watertight:  # e.g. invstat's own segments, touching along the cuts
            mesh = _join_touching_bodies(mesh)
        if check and not mesh.is_watertight:
            n_open = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
            raise ModelFileError(f"the mesh {spec.path} is not a closed surface ({n_open} "
                                 f"boundary edges); close its holes first", file=file,
                                 table="mesh", key="path")
        if check and not mesh.is_winding_consistent:
            raise ModelFileError(f"the mesh {spec.path} is closed but its faces are not "
                                 "consistently oriented (some triangles are wound the other "
                                 "way); re-orient them first, e.g. with "
                                 "trimesh.repair.fix_winding or MeshLab's 'Re-Orient all faces "
                                 "coherently'", file=file, table="mesh", key="path")
        if mesh.volume < 0:
            mesh.invert()
        tolerance = spec.tolerance
        where = str(spec.path)
    if check:
        res = check_mesh(mesh, model, tolerance=tolerance)
        if res.failures:
            lines = "; ".join(f"{p.name} ({p.kind}) is {p.distance:.2f} mm from the surface"
                              for p in res.failures)
            warnings.warn(f"{model_label(model)}: {len(res.failures)} model point(s) lie farther "
                          f"than {tolerance:g} mm from {where}: {lines}", InvstatWarning,
                          stacklevel=2)
    return mesh


#: Faces around an edge within this angle (rad) of each other are coplanar (float32 STL).
_COPLANAR_RAD = 1e-5


def _pair_around_edge(fidx, theta, forward) -> list[np.ndarray]:
    """Pair the faces of the bodies meeting at one edge.

    Going around the edge by increasing angle, each body's backward face opens its solid wedge
    and its forward face closes it. Coplanar faces (bodies touching along a face) count as one
    angle, closing before opening; the walk starts after the largest empty gap, and a closing
    face takes the earliest open wedge (robust to slightly overlapping slivers of a boolean cut).
    """
    order = np.argsort(theta)
    ts = theta[order]
    cluster = np.concatenate([[0], np.cumsum(np.diff(ts) > _COPLANAR_RAD)])
    rep = np.empty(len(theta))
    rep[order] = ts[np.searchsorted(cluster, cluster)]  # each face's cluster angle
    order = np.lexsort((~forward, rep))
    n = len(order)
    gaps = (np.roll(rep[order], -1) - rep[order]) % (2 * math.pi)
    closing = [k for k in range(n) if forward[order[k]] and not forward[order[(k + 1) % n]]]
    if not closing:
        return []
    start = max(closing, key=lambda k: gaps[k]) + 1
    pairs, opened = [], []
    for i in np.roll(order, -start):
        if not forward[i]:
            opened.append(i)
        elif opened:
            pairs.append(np.array([fidx[opened.pop(0)], fidx[i]]))
    return pairs


def closed_shells(mesh) -> list[np.ndarray]:
    """The face sets of the closed bodies of a mesh whose bodies may touch along edges.

    Faces are connected across every edge shared by exactly two faces; at an edge shared by more
    (bodies touching there, e.g. segments written into one STL), each face is paired with its
    angular neighbour around the edge on the side of its own interior (consistently oriented
    bodies: in the right-hand sense about the edge, a body's solid wedge runs from the face using
    the edge backwards to the one using it forwards).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Vertices merged, faces oriented outward.

    Returns
    -------
    list of (k,) int arrays
        Face indices of each connected body.
    """
    import trimesh

    faces = np.asarray(mesh.faces)
    V = np.asarray(mesh.vertices)
    edges = mesh.edges  # (3 f, 2), edge i belongs to face i // 3, in the face's order
    order = trimesh.grouping.group_rows(np.sort(edges, axis=1))
    pairs = []
    for group in order:
        fidx = np.asarray(group) // 3
        if len(group) == 2:
            pairs.append(fidx)
            continue
        a, b = np.sort(edges[group[0]])
        d = V[b] - V[a]
        d /= np.linalg.norm(d)
        u = np.cross(d, [1.0, 0.0, 0.0])
        if np.linalg.norm(u) < 0.1:
            u = np.cross(d, [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        theta, forward = [], []
        for e, f in zip(group, fidx, strict=True):
            third = faces[f][~np.isin(faces[f], (a, b))]
            w = V[third[0]] - V[a] if len(third) else u
            theta.append(math.atan2(float(w @ v), float(w @ u)))
            forward.append(bool(edges[e][0] == a))
        pairs += _pair_around_edge(fidx, np.asarray(theta), np.asarray(forward))
    adjacency = np.array(pairs, int).reshape(-1, 2)
    return [np.asarray(c, int) for c in trimesh.graph.connected_components(
        adjacency, nodes=np.arange(len(faces)), min_len=1)]


def _join_touching_bodies(mesh):
    """The boolean union of a mesh's closed bodies that touch along edges or faces (invstat's
    own segments in one STL); the mesh unchanged when it is not made of closed bodies."""
    shells = closed_shells(mesh)
    if len(shells) < 2:
        return mesh
    parts = []
    for idx in shells:
        part = mesh.submesh([idx], append=True, repair=False)
        if not part.is_watertight:
            return mesh
        parts.append(part)
    try:
        joined = join(parts)
    except InputError:
        return mesh
    # the union of bodies touching along float32 (STL) faces leaves specks of ~1e-5 mm^3
    pieces = joined.split(only_watertight=False, repair=False)
    total = sum(abs(p.volume) for p in pieces)
    keep = [p for p in pieces if abs(p.volume) > tol.MESH_JOIN_SPECK_RTOL * total]
    if len(keep) == len(pieces):
        return joined
    import trimesh

    return trimesh.util.concatenate(keep) if len(keep) > 1 else keep[0]


# --------------------------------------------------------------------------------------------
# split, displace, join, report, export
# --------------------------------------------------------------------------------------------
def split_mesh(mesh, model, *, warn: bool = True) -> dict[str, Any]:
    """Cut a closed mandible mesh into the distal and the two proximal segments.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, mm, model frame.
    model : Model
        Gives the cut planes (``[split]``) and, for the assignment check, the points.
    warn : bool
        Run :func:`check_assignment` (warn where a model point falls in another segment).

    Returns
    -------
    dict of str to trimesh.Trimesh
        ``{"distal": ..., "proximal_right": ..., "proximal_left": ...}``; each closed (cut
        faces capped), their volumes summing to the mesh volume.
    """
    planes = split_planes(model)
    if warn:
        check_assignment(model)
    import manifold3d

    whole = _to_manifold(mesh)

    def cut(m, plane):  # (part on the normal side, the rest): an exact partition
        p, n = plane
        return m.split_by_plane(list(map(float, n)), float(np.dot(p, n)))

    pieces: dict[str, list] = {name: [] for name in SEGMENT_NAMES}
    right, left = cut(whole, (planes["right"].midline, planes["right"].lateral))
    for side, half in (("right", right), ("left", left)):
        pl = planes[side]
        post, ant = cut(half, pl.buccal)
        above, below = cut(post, pl.medial)
        lateral, medial = cut(below, pl.sagittal)
        pieces[f"proximal_{side}"] += [above, lateral]
        pieces["distal"] += [ant, medial]
    return {name: _from_manifold(manifold3d.Manifold.batch_boolean(parts,
                                                                   manifold3d.OpType.Add))
            for name, parts in pieces.items()}


def displace(segments: Mapping[str, Any], model, plan: Mapping[str, float] | None = None,
             pose: Mapping[str, float] | None = None
             ) -> dict[str, Any]:
    """Move each segment mesh by an osteotomy plan and then a jaw pose, exactly as the statics
    move its points (:meth:`invstat.statics.Equilibrium.move_points`).

    Parameters
    ----------
    segments : mapping of segment name to trimesh.Trimesh
    model : Model
    plan, pose : mapping, optional
        Osteotomy plan (mm, deg) and jaw pose (``open`` deg, ``glide`` mm, ``gape`` mm).

    Returns
    -------
    dict of str to trimesh.Trimesh
        New meshes (the inputs are not modified).
    """
    eq = equilibrium(model)
    p = eq.parameter_vector(plan, pose=pose)
    out = {}
    for name, m in segments.items():
        new = m.copy()
        new.vertices = eq.move_points(p, name, m.vertices)
        out[name] = new
    return out


def join(segments: Mapping[str, Any] | list):
    """Boolean union of segment meshes (one closed mesh; overlaps counted once)."""
    import manifold3d

    items = list(segments.values()) if isinstance(segments, Mapping) else list(segments)
    u = manifold3d.Manifold.batch_boolean([_to_manifold(m) for m in items],
                                          manifold3d.OpType.Add)
    return _from_manifold(u)


@dataclass(frozen=True)
class ContactReport:
    """Plausibility of a plan at the osteotomy surfaces between two segments.

    Attributes
    ----------
    a, b : str
        Segment names.
    contact_area : float, mm^2
        Area of the cut surface the two segments share pre-operatively.
    gap_max : float, mm
        Largest opening along the cut normal after the plan (0 if none).
    overlap_depth_max : float, mm
        Largest interpenetration along the cut normal after the plan (0 if none).
    sliding_mean : float, mm
        Mean tangential displacement of the two sides of the cut.
    overlap_volume : float, mm^3
        Volume of the intersection of the displaced segments (boolean).
    """

    a: str
    b: str
    contact_area: float
    gap_max: float
    overlap_depth_max: float
    sliding_mean: float
    overlap_volume: float


def contact_report(segments: Mapping[str, Any], model, plan: Mapping[str, float] | None
                   ) -> list[ContactReport]:
    """Overlap and gap between the segments after a plan.

    Each cut face of segment ``a`` (a face lying on one of the split planes) whose far side
    lies in segment ``b`` is a contact of the pair; the two copies of its centre are moved with
    ``a``'s and ``b``'s motion and their separation is split into the normal part (gap > 0,
    overlap < 0) and the tangential part (sliding). The overlap volume is the boolean
    intersection of the displaced meshes.

    Parameters
    ----------
    segments : mapping of str to trimesh.Trimesh
        Pre-operative segments from :func:`split_mesh`.
    model : Model
    plan : mapping or None

    Returns
    -------
    list of ContactReport
        One per pair of segments that touch pre-operatively.
    """
    planes = split_planes(model)
    all_planes = [pn for pl in planes.values() for pn in pl.planes().values()]
    moved = displace(segments, model, plan)
    mani = {n: _to_manifold(m) for n, m in moved.items()}
    names = list(segments)
    acc: dict[tuple[str, str], dict[str, Any]] = {}
    eps = tol.MESH_CUT_PLANE_MM
    for a in names:
        m = segments[a]
        tri = m.triangles
        on_cut = np.zeros(len(tri), bool)
        for p, n in all_planes:
            d = np.abs((tri - p) @ n)
            on_cut |= np.all(d < eps, axis=1)
        if not on_cut.any():
            continue
        cen = m.triangles_center[on_cut]
        nrm = m.face_normals[on_cut]
        area = m.area_faces[on_cut]
        other = classify_points(model, cen + 10 * eps * nrm, planes)
        for b in names:
            if b == a:
                continue
            sel = other == b
            if not sel.any():
                continue
            pa = transform_points(model, plan, a, cen[sel])
            pb = transform_points(model, plan, b, cen[sel])
            na = transform_points(model, plan, a, cen[sel] + nrm[sel]) - pa
            sep = pb - pa
            normal = np.einsum("ij,ij->i", sep, na)
            tang = np.linalg.norm(sep - normal[:, None] * na, axis=1)
            key = (min(a, b), max(a, b))
            e = acc.setdefault(key, {"area": 0.0, "normal": [], "tang": [], "w": []})
            e["area"] += float(area[sel].sum()) / 2  # each pair is seen from both sides
            e["normal"].append(normal)
            e["tang"].append(tang)
            e["w"].append(area[sel])
    out = []
    for (a, b), e in acc.items():
        normal = np.concatenate(e["normal"])
        tang = np.concatenate(e["tang"])
        w = np.concatenate(e["w"])
        inter = (mani[a] ^ mani[b]).volume()
        out.append(ContactReport(a=a, b=b, contact_area=e["area"],
                                 gap_max=float(max(normal.max(), 0.0)),
                                 overlap_depth_max=float(max(-normal.min(), 0.0)),
                                 sliding_mean=float(np.average(tang, weights=w)),
                                 overlap_volume=float(inter)))
    return out


def export_mesh(meshes, path: str | Path) -> Path:
    """Write one mesh, or several (concatenated, one body each), atomically to STL, PLY or OBJ
    (chosen by the extension). A ``[mesh]`` table reads such a file back as the union of its
    bodies (:func:`load_mesh`, :func:`closed_shells`).

    Raises
    ------
    InputError
        For any other extension.
    """
    import trimesh

    path = Path(path)
    ext = path.suffix.lower().lstrip(".")
    if ext not in MESH_FORMATS:
        raise InputError(f"cannot write {path.name!r}: the mesh format is chosen by the "
                         f"extension, one of {', '.join('.' + f for f in MESH_FORMATS)}")
    items = list(meshes.values()) if isinstance(meshes, Mapping) else (
        list(meshes) if isinstance(meshes, (list, tuple)) else [meshes])
    with atomic_path(path) as tmp:
        mesh = trimesh.util.concatenate(items) if len(items) > 1 else items[0]
        mesh.export(tmp, file_type=ext)
    return path
