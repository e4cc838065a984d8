"""``personalise``: a calibrated patient model from a segmented mandible mesh.

Steps: read the mesh (:mod:`~invstat.personalise.inputs`); similarity alignment of the template
(:mod:`~invstat.personalise.alignment`); checks of size and shape
(:mod:`~invstat.personalise.quality`); non-rigid registration and its symmetric refinement
(:mod:`~invstat.personalise.registration`); the warp (:mod:`~invstat.personalise.warp`) carries
every template point: muscle insertions, support points, segment pivots, load points, landmarks
and the split cuts; the bite direction is re-derived from the patient's occlusal plane; muscle
origins on the skull move with the similarity transform (the mandible alone does not show the
skull) or, given skull landmarks (muscle origins), with an affine correction fitted to them;
then the spring
stiffnesses are calibrated on the patient (Steps I-II with the template's targets). The model is
written in mm, in the frame of the patient's mesh, with ``[mesh]`` pointing at that mesh and a
``[provenance]`` table.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import invstat
from invstat.errors import InputError
from invstat.io import write_with
from invstat.mesh.mesh import load_mesh, mesh_spec
from invstat.model.landmarks import read_landmarks_csv
from invstat.personalise.alignment import Similarity, align_similarity, surface_samples
from invstat.personalise.inputs import UNITS, read_patient_mesh
from invstat.personalise.quality import (
    check_registration,
    check_similarity,
    surface_distance,
)
from invstat.personalise.registration import (
    DEFAULT_STEPS,
    REFINE_ITERATIONS,
    REFINE_SMOOTHING,
    refine_symmetric,
    register_nonrigid,
)
from invstat.personalise.warp import Warp, farthest_points
from invstat.statics.segments import check_assignment, model_points, split_planes

__all__ = ["Personalisation", "personalise"]

#: Template vertices carrying the refinement's smoothing spline (farthest-point subset).
_REFINE_CENTRES = 800
#: Landmarks spanning the occlusal plane (the bite direction is its normal).
OCCLUSAL = ("first_molar_right", "first_molar_left", "infradentale")


@dataclass(frozen=True)
class Personalisation:
    """Result of :func:`personalise`.

    Attributes
    ----------
    model : Model
        The patient model (mm, the patient mesh's frame), calibrated unless asked otherwise.
    similarity : Similarity
        Template -> patient similarity transform.
    surface : dict
        Distances after registration, mm: ``patient_to_template`` and ``template_to_patient``
        (each ``mean_mm``, ``p95_mm``, ``max_mm``).
    landmark_residuals : mapping of str to float, mm
        ``|carried template landmark - given landmark|`` per given landmark.
    seconds : float
        Wall time of the whole personalisation.
    problems : tuple of str
        Why the registration landed badly (empty when it landed well).
    registered_mesh : trimesh.Trimesh
        The template surface registered onto the patient (closed, mm, patient frame); written
        beside the model as ``<model stem>.registered.ply`` (a closed surface to use as
        ``[mesh]`` where the patient's own mesh is open).
    path : Path or None
        Where the model was written.
    """

    model: Any
    similarity: Similarity
    surface: Mapping[str, Mapping[str, float]]
    landmark_residuals: Mapping[str, float]
    seconds: float
    problems: tuple[str, ...] = ()
    registered_mesh: Any = field(default=None, repr=False)
    path: Path | None = None


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _barycentric(mesh, points: np.ndarray):
    import trimesh

    cp, _, tri = trimesh.proximity.closest_point(mesh, points)
    return tri, trimesh.triangles.points_to_barycentric(mesh.triangles[tri], cp)


def _skull_warp(template, sim: Similarity, skull: Mapping[str, np.ndarray],
                condyles: Mapping[str, tuple[np.ndarray, np.ndarray]]):
    """Origins -> patient: the given origins exactly; the others by the similarity corrected
    by an affine map fitted (least squares, ridge-regularised in the normalised frame) to the
    similarity's residuals at the given origins and at the condyle centres (``condyles``: their
    template and patient positions)."""
    unknown = [n for n in skull if n not in template.muscles]
    if unknown:
        raise InputError(f"skull landmarks name the muscle whose origin they give; unknown: "
                         f"{', '.join(unknown)}; muscles: {', '.join(template.muscles)}")
    if len(skull) < 2:
        raise InputError("skull landmarks: give at least 2 muscle origins (with the two condyle "
                         "centres they fix the skull's correction)")
    src = [np.asarray(template.muscles[n].origin) for n in skull]
    dst = [np.asarray(skull[n]) for n in skull]
    for a, b in condyles.values():
        src.append(a)
        dst.append(b)
    S = sim.apply(np.array(src))
    c = S.mean(axis=0)
    scale = float(np.sqrt(((S - c) ** 2).sum(axis=1).mean()))
    H = np.hstack([(S - c) / scale, np.ones((len(S), 1))])
    ridge = np.diag([_SKULL_RIDGE] * 3 + [0.0])
    B = np.linalg.solve(H.T @ H + ridge, H.T @ ((np.array(dst) - S) / scale))

    def warp(name: str, origin) -> np.ndarray:
        if name in skull:
            return np.asarray(skull[name], float)
        p = sim.apply(origin)[0]
        return p + (np.append((p - c) / scale, 1.0) @ B) * scale

    return warp


#: Ridge weight of the skull's affine correction (normalised frame, unit RMS radius).
_SKULL_RIDGE = 0.1


def _carried_split(template, W: Warp, frame: dict[str, np.ndarray]) -> dict[str, dict]:
    """The template's cut planes carried by the warp, as per-side ``[split.SIDE]`` values."""
    out = {}
    A, U, L = frame["anterior"], frame["superior"], frame["left"]
    for side, pl in split_planes(template).items():
        C = np.asarray(template.segments[f"proximal_{side}"].pivot, float)
        Pm, Pb, (Ps, n) = pl.medial[0], pl.buccal[0], pl.sagittal
        t = np.cross(np.asarray(template.frame.superior, float), n)
        Cp, Pmp, Pbp, Psp, Ptp = W(np.array([C, Pm, Pb, Ps, Ps + 10.0 * t]))
        M = L if side == "left" else -L
        tp = Ptp - Psp
        tp = tp - (tp @ U) * U
        n_p = np.cross(U, tp)
        if n_p @ M < 0:
            n_p = -n_p
        n_p = _unit(n_p)
        out[side] = {
            "medial_cut_below_condyle": float((Cp - Pmp) @ U),
            "buccal_cut_anterior_of_condyle": float((Pbp - Cp) @ A),
            "sagittal_cut_medial_of_condyle": float(-(Psp - Cp) @ M),
            "sagittal_cut_yaw": float(math.degrees(math.atan2(n_p @ A, n_p @ M))),
        }
    return out


def _separate_sagittal(template, data: dict, file: str) -> None:
    """Move a carried sagittal cut that now puts a model point in the wrong segment: the plane
    is placed between that side's nearest distal and proximal points (those below the medial cut
    and behind the buccal cut, which the sagittal cut decides) at the template's fraction."""
    model = invstat.model_from_dict(data, file=file)
    bad = check_assignment(model, warn=False)
    if not bad:
        return
    for side in {b[1].split("_")[-1] if b[1] != "distal" else b[2].split("_")[-1] for b in bad}:
        fracs = []
        for mdl in (template, model):
            pl = split_planes(mdl)[side]
            C = np.asarray(mdl.segments[f"proximal_{side}"].pivot, float)
            (Pm, nm), (Pb, nb), (Ps, ns) = pl.medial, pl.buccal, pl.sagittal
            dist: list[float] = []
            prox: list[float] = []
            for _, _, seg, x in model_points(mdl):
                if (x - pl.midline) @ pl.lateral <= 0 or (x - Pm) @ nm > 0 or (x - Pb) @ nb <= 0:
                    continue
                (prox if seg == f"proximal_{side}" else dist).append(float((x - C) @ ns))
            if not dist or not prox or min(prox) <= max(dist):
                return
            fracs.append((max(dist), min(prox), float((Ps - C) @ ns), float(ns @ pl.lateral)))
        (td, tp, tplane, _), (pd, pp, _, cos_yaw) = fracs
        frac = (tplane - td) / (tp - td)
        # f(x) = (x - C) . n + m cos(yaw): the plane f = 0 at the template's fraction
        m = -(pd + frac * (pp - pd)) / cos_yaw
        data["split"][side]["sagittal_cut_medial_of_condyle"] = float(m)


def personalise(mesh: str | Path, *, out: str | Path | None = None,
                landmarks: str | Path | Mapping[str, Any] | None = None, units: str = "mm",
                template: str | Path | Any = "default",
                skull_landmarks: str | Path | Mapping[str, Any] | None = None,
                calibrate: bool = True, targets: str | Mapping[str, float] = "table1",
                accept_poor: bool = False, seed: int = 0) -> Personalisation:
    """Build a patient model from a segmented mandible mesh.

    Parameters
    ----------
    mesh : str or Path
        The patient's mandible (STL, PLY, OBJ), in ``units``, any pose.
    out : str or Path, optional
        Write the model file here (TOML); its ``[mesh] path`` is relative to it.
    landmarks : CSV path or mapping, optional
        Patient landmarks ``name,x,y,z`` in the mesh's frame and ``units`` (names from
        :data:`invstat.model.landmarks.LANDMARKS`); at least 3 the template has.
    units : {"mm", "cm", "m"}
        Units of the mesh and of both landmark files.
    template : str, Path or Model
        A model with ``[mesh]`` and ``[landmarks]`` (default: the bundled default model).
    skull_landmarks : CSV path or mapping, optional
        The patient's muscle origins, named by the muscle (e.g. ``superficial_masseter_right``),
        in the mesh's frame and ``units``; at least 2. Without them origins move with the
        similarity transform.
    calibrate : bool
        Calibrate the stiffnesses on the patient (Steps I-II with ``targets``).
    targets : str or mapping
        Calibration targets (default: the bundled Table 1 forces, the default template's).
    accept_poor : bool
        Write the model even when the registration landed badly (the problems are recorded in
        ``[provenance]`` and returned); otherwise that is an error.
    seed : int
        Seed of the surface sampling (the result is deterministic for a seed).

    Returns
    -------
    Personalisation

    Raises
    ------
    InputError
        A mesh that cannot be read, is empty, of the wrong size (units) or not a mandible's
        shape; bad landmark files; a registration that landed badly (unless ``accept_poor``).
    """
    import trimesh

    t0 = time.perf_counter()
    tm = invstat.load_model(template)
    if not tm.landmarks:
        raise InputError(f"the template model {tm.name!r} has no [landmarks] table; a template "
                         "needs [mesh] and [landmarks] (the bundled models have both)")
    if mesh_spec(tm) is None:
        raise InputError(f"the template model {tm.name!r} has no [mesh] table; a template needs "
                         "its own mandible surface (the bundled models have one)")
    template_mesh = load_mesh(tm, check=False)
    patient = read_patient_mesh(mesh, units)
    pmesh = patient.mesh
    f = UNITS[units]

    def read(src) -> dict[str, np.ndarray] | None:
        if src is None:
            return None
        if isinstance(src, Mapping):
            return {str(k): np.asarray(v, float) * f for k, v in src.items()}
        return {k: np.asarray(v, float) for k, v in read_landmarks_csv(src, scale=f).items()}

    plm = read(landmarks)
    skull = read(skull_landmarks)
    tlm = {n: np.asarray(p, float) for n, p in tm.landmarks.items()}
    if plm:
        unknown = [n for n in plm if n not in tlm]
        if unknown:
            raise InputError(f"landmarks unknown to the template {tm.name!r}: "
                             f"{', '.join(unknown)}; its landmarks: {', '.join(tlm)}")

    # 1. similarity alignment, size and shape checks
    sim = align_similarity(template_mesh, pmesh, template_landmarks=tlm, patient_landmarks=plm,
                           seed=seed)
    tv = np.asarray(template_mesh.vertices)
    radius = float(np.sqrt(((tv - tv.mean(axis=0)) ** 2).sum(axis=1).mean()))
    check_similarity(sim, radius, str(patient.path), units)

    # 2. non-rigid registration (landmark pairs as constraints), symmetric refinement
    src = trimesh.Trimesh(sim.apply(tv), template_mesh.faces, process=False)
    kw: dict[str, Any] = {}
    if plm:
        names = list(plm)
        kw = {"source_landmarks": _barycentric(src, sim.apply(np.array([tlm[n] for n in names]))),
              "target_positions": np.array([plm[n] for n in names])}
    reg = register_nonrigid(src, pmesh, **kw)
    dense = surface_samples(pmesh, 20000, seed + 2)
    reg = refine_symmetric(reg, dense, centres=farthest_points(reg.source, _REFINE_CENTRES))
    W = Warp(sim, reg)
    registered = trimesh.Trimesh(reg.target, template_mesh.faces, process=False)

    # 3. carry the model
    R = sim.rotation
    frame = {"anterior": _unit(R @ np.asarray(tm.frame.anterior)),
             "superior": _unit(R @ np.asarray(tm.frame.superior))}
    frame["left"] = np.cross(frame["superior"], frame["anterior"])
    data = tm.to_dict()
    data["name"] = f"{Path(mesh).stem} (personalised from {tm.name})"
    data["source"] = (f"invstat personalise of {Path(mesh).name} from the template {tm.name} "
                      f"({tm.source})")
    data["frame"] = {"anterior": frame["anterior"].tolist(),
                     "superior": frame["superior"].tolist()}
    for name, seg in tm.segments.items():
        if seg.pivot is not None:
            data["segments"][name]["pivot"] = W(seg.pivot)[0].tolist()
    for name, s in tm.supports.items():
        data["supports"][name]["point"] = W(s.point)[0].tolist()
        data["supports"][name]["directions"] = sim.rotate(s.directions).tolist()
    new_lm = {n: W(p)[0] for n, p in tlm.items()}
    data["landmarks"] = {n: p.tolist() for n, p in new_lm.items()}
    occlusal = None
    if all(n in tlm for n in OCCLUSAL):
        a, b, c = (tlm[n] for n in OCCLUSAL)
        n_t = _unit(np.cross(b - a, c - a))
        n_t = n_t if n_t @ np.asarray(tm.frame.superior) > 0 else -n_t
        a, b, c = (new_lm[n] for n in OCCLUSAL)
        n_p = _unit(np.cross(b - a, c - a))
        occlusal = (n_t, n_p if n_p @ frame["superior"] > 0 else -n_p)
    for name, ld in tm.loads.items():
        data["loads"][name]["point"] = W(ld.point)[0].tolist()
        d = np.asarray(ld.direction, float)
        if occlusal is not None and abs(abs(d @ occlusal[0]) - 1.0) < 1e-3:
            newd = np.sign(d @ occlusal[0]) * occlusal[1]
        else:
            newd = W.direction(ld.point, d)
        data["loads"][name]["direction"] = newd.tolist()
    condyles = {n: (np.asarray(s.point, float), np.asarray(data["supports"][n]["point"]))
                for n, s in tm.supports.items()}
    origin_of = (_skull_warp(tm, sim, skull, condyles) if skull else
                 (lambda name, o: sim.apply(o)[0]))
    for name, m in tm.muscles.items():
        data["muscles"][name]["insertion"] = W(m.insertion)[0].tolist()
        data["muscles"][name]["origin"] = np.asarray(origin_of(name, m.origin)).tolist()
        if m.optimal_length is not None:  # the template's ratio to its closed length, kept
            length = float(np.linalg.norm(np.subtract(data["muscles"][name]["origin"],
                                                      data["muscles"][name]["insertion"])))
            data["muscles"][name]["optimal_length"] = m.optimal_length * length / m.line_length
    if "proximal_right" in tm.segments and "proximal_left" in tm.segments:
        data["split"] = _carried_split(tm, W, frame)
        _separate_sagittal(tm, data, str(patient.path))

    # 4. quality
    p2t = surface_distance(dense[:: 4], registered)
    t2p = surface_distance(surface_samples(registered, 5000, seed + 3), pmesh)
    residuals = {n: float(np.linalg.norm(new_lm[n] - plm[n])) for n in plm} if plm else {}
    problems = check_registration(p2t, residuals, str(patient.path))
    if problems and not accept_poor:
        raise InputError(f"{patient.path}: the registration landed badly ({'; '.join(problems)})"
                         "; check the mesh and the landmarks (or accept it with --accept-poor)")

    # 5. the model file
    out_path = Path(out) if out is not None else None
    mesh_path = (os.path.relpath(Path(mesh).resolve(), out_path.resolve().parent)
                 if out_path is not None else str(Path(mesh).resolve()))
    data["mesh"] = {"path": Path(mesh_path).as_posix(), "units": units}
    data["provenance"] = {
        "tool": f"invstat {invstat.__version__} personalise",
        "template": tm.name,
        "mesh": Path(mesh).name,
        "units": units,
        "shells_in_file": patient.shells,
        "closed_surface": patient.closed,
        "similarity": {"scale": sim.scale, "matrix": sim.matrix.tolist(),
                       "rms_after_alignment_mm": sim.rms},
        "registration": {"method": "trimesh nricp_amberg + symmetric refinement + "
                                   "thin-plate-spline warp",
                         "steps": [list(s) for s in DEFAULT_STEPS], "seed": seed,
                         "refinement": {"iterations": REFINE_ITERATIONS,
                                        "smoothing": REFINE_SMOOTHING,
                                        "centres": _REFINE_CENTRES},
                         "landmarks": sorted(plm) if plm else [],
                         "skull": "skull landmarks (affine correction)" if skull else
                                  "similarity transform (approximation)",
                         "skull_landmarks": sorted(skull) if skull else []},
        "surface_distance": {"patient_to_template": p2t.as_dict(),
                             "template_to_patient": t2p.as_dict()},
        "landmark_residual_mm": residuals,
        "quality": "poor: " + "; ".join(problems) if problems else "ok",
    }
    label = str(out_path) if out_path is not None else "<personalised>"
    model = invstat.model_from_dict(data, file=label)
    if calibrate:
        cal = invstat.calibrate(model, targets)
        data = cal.model.to_dict()
        data["provenance"]["calibration"] = {
            "targets": targets if isinstance(targets, str) else "<mapping>",
            "reference": cal.reference, "reference_stiffness": cal.reference_stiffness,
            "bite_force_N": cal.bite_force}
    if out_path is not None:  # the closed registered template, e.g. for an open patient mesh
        reg_path = out_path.with_name(f"{out_path.stem}.registered.ply")
        write_with(reg_path, lambda p: registered.export(p, file_type="ply"))
        data["provenance"]["registered_mesh"] = reg_path.name
    seconds = time.perf_counter() - t0
    data["provenance"]["seconds"] = seconds
    model = invstat.model_from_dict(data, file=label)
    if out_path is not None:
        model.save(out_path, header=(
            f"Personalised by `invstat personalise` from {Path(mesh).name} ({units}) with the "
            f"template {tm.name}; see [provenance]. Muscle origins: "
            + ("from the skull landmarks." if skull else
               "moved with the similarity transform (an approximation: the mandible alone does "
               "not show the skull).")))
    return Personalisation(model=model, similarity=sim,
                           surface={"patient_to_template": p2t.as_dict(),
                                    "template_to_patient": t2p.as_dict()},
                           landmark_residuals=residuals, seconds=seconds,
                           problems=tuple(problems), registered_mesh=registered, path=out_path)
