"""Patient-specific models from a mandible mesh: synthetic patients with known truth,
the real ArtiSynth mesh, the command line, bad meshes."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import trimesh
from problems import ARTISYNTH
from synthetic_patient import deform, patient_mesh, truth_model

import invstat
from invstat.cli.app import main
from invstat.errors import InputError, InvstatWarning
from invstat.model.landmarks import format_landmarks_csv
from invstat.personalise import personalise

SHARED_JAW = ARTISYNTH  # ../shared/data/artisynth_dynjaw beside the repository, if present
PLANS = ({}, {"dtr": 5.0}, {"drot": 3.0}, {"yaw_right": 3.0})


@pytest.fixture(scope="module")
def patient(tmp_path_factory):
    """The synthetic patient written in cm, its landmarks CSV (cm, 0.3 mm noise), the truth."""
    d = tmp_path_factory.mktemp("patient")
    mesh = patient_mesh()
    cm = mesh.copy()
    cm.apply_scale(0.1)
    cm.export(d / "patient_cm.stl")
    rng = np.random.default_rng(1)
    model = invstat.load_model("default")
    lm = {n: (deform(p)[0] + rng.normal(0, 0.3, 3)) / 10 for n, p in model.landmarks.items()}
    (d / "landmarks_cm.csv").write_text(format_landmarks_csv(lm))
    return {"dir": d, "mesh": d / "patient_cm.stl", "landmarks": d / "landmarks_cm.csv",
            "truth": truth_model(), "mm": mesh}


@pytest.fixture(scope="module", params=["without_landmarks", "with_landmarks"])
def personalised(request, patient):
    kw = {"landmarks": patient["landmarks"]} if request.param == "with_landmarks" else {}
    out = patient["dir"] / f"{request.param}.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)
        res = personalise(patient["mesh"], units="cm", out=out, **kw)
    return request.param, res


def _points(model):
    pts = {f"insertion {n}": m.insertion for n, m in model.muscles.items()}
    pts.update({f"support {n}": s.point for n, s in model.supports.items()})
    pts.update({f"load {n}": ld.point for n, ld in model.loads.items()})
    return {k: np.asarray(v, float) for k, v in pts.items()}


def test_carried_points_within_1mm_mean_2_5mm_max(personalised, patient):
    kind, res = personalised
    got, want = _points(res.model), _points(patient["truth"])
    err = np.array([np.linalg.norm(got[k] - want[k]) for k in want])
    # measured: mean 0.74 / 0.74 mm, max 1.02 / 0.99 mm (without / with landmarks)
    assert err.mean() < 1.0, (kind, err.mean())
    assert err.max() < 2.5, (kind, dict(zip(want, err.round(2), strict=True)))
    assert 1.05 < res.similarity.scale < 1.10  # the mean of the 12/-10/11 % scaling
    d = res.surface["patient_to_template"]
    assert d["mean_mm"] < 0.3 and d["p95_mm"] < 0.8
    if kind == "with_landmarks":
        assert set(res.landmark_residuals) == set(invstat.load_model("default").landmarks)
        assert max(res.landmark_residuals.values()) < 2.5


def test_spring_forces_within_2_percent_of_the_truth(personalised, patient):
    _, res = personalised
    truth = invstat.calibrate(patient["truth"], "table1").model
    assert res.model.muscles["deep_masseter_left"].stiffness is not None  # calibrated
    for plan in PLANS:
        a = invstat.solve(res.model, "spring", plan=plan).muscle_forces
        b = invstat.solve(truth, "spring", plan=plan).muscle_forces
        for name in b:
            # measured: at most 0.33 % (without) / 0.27 % (with landmarks)
            assert abs(a[name] - b[name]) <= 0.02 * abs(b[name]), (plan, name, a[name], b[name])


def test_bite_direction_from_the_patients_occlusal_plane(personalised, patient):
    _, res = personalised
    for name, ld in patient["truth"].loads.items():
        cos = float(np.dot(res.model.loads[name].direction, ld.direction))
        assert cos > np.cos(np.radians(2.0))


def test_model_file_validates_round_trips_and_records_provenance(personalised, patient):
    kind, res = personalised
    back = invstat.load_model(res.path)
    assert back == res.model
    assert invstat.model_from_toml(back.to_toml(), file=str(res.path)) == back
    prov = back.extensions["provenance"]
    assert prov["template"] == "pachnicz2021" and prov["units"] == "cm"
    assert set(prov["surface_distance"]["patient_to_template"]) == {"mean_mm", "p95_mm",
                                                                    "max_mm"}
    assert prov["quality"] == "ok" and prov["seconds"] > 0
    assert prov["registration"]["skull"].startswith("similarity")
    assert (kind == "with_landmarks") == bool(prov["landmark_residual_mm"])
    assert set(back.muscles) == set(patient["truth"].muscles)
    # [mesh] points at the patient's mesh, relative to the model file
    assert back.extensions["mesh"] == {"path": "patient_cm.stl", "units": "cm"}
    from invstat.mesh import mesh as M

    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)
        surf = M.load_mesh(back)  # every model point near the surface, the split consistent
        segs = M.split_mesh(surf, back)
    assert sum(s.volume for s in segs.values()) == pytest.approx(surf.volume, rel=1e-6)


def test_cli_personalise_then_study_bsso(patient, tmp_path):
    """As from planning software: holes (an open surface) and a loose shell, in cm."""
    mesh = patient["mm"].copy()
    centre = mesh.vertices[mesh.faces].mean(axis=1)
    lowest = np.argsort(centre @ mesh.vertices.mean(axis=0))[:40]  # punch a few holes
    mesh.update_faces(np.setdiff1d(np.arange(len(mesh.faces)), lowest[::4]))
    loose = trimesh.creation.icosphere(subdivisions=1, radius=1.5)
    loose.apply_translation(mesh.vertices.mean(axis=0) + 80.0)
    raw = trimesh.util.concatenate([mesh, loose])
    assert not raw.is_watertight
    raw.apply_scale(0.1)
    raw.export(tmp_path / "planning_export_cm.stl")
    env = dict(os.environ)
    out = tmp_path / "patient.toml"
    run = [sys.executable, "-m", "invstat"]
    p = subprocess.run([*run, "personalise", str(tmp_path / "planning_export_cm.stl"), "--units",
                        "cm", "--out", str(out), "--landmarks", str(patient["landmarks"])],
                       capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "the mesh has 2 shells; the largest" in p.stderr
    assert "surface distance after registration" in p.stdout
    prov = invstat.load_model(out).extensions["provenance"]
    assert prov["closed_surface"] is False and prov["shells_in_file"] == 2
    assert "the patient's mesh is not closed" in p.stdout
    registered = trimesh.load(tmp_path / prov["registered_mesh"], force="mesh")
    assert registered.is_watertight and len(registered.vertices) == 3002
    q = subprocess.run([*run, "study", "bsso", str(out), "--n-random", "0", "--out",
                        str(tmp_path / "bsso"), "--no-figures"], capture_output=True, text=True,
                       env=env, timeout=600)
    assert q.returncode == 0, q.stderr
    assert "seeded combinations" in q.stdout
    assert (tmp_path / "bsso").is_dir() and any((tmp_path / "bsso").glob("*.csv"))
    r = subprocess.run([*run, "landmarks", str(out)], capture_output=True, text=True, env=env)
    assert r.returncode == 0 and r.stdout.startswith("name,x,y,z\n")
    assert len(r.stdout.splitlines()) == 14


# ---------------------------------------------------------------- bad meshes
def _cli(capsys, *args):
    code = main(["personalise", *map(str, args)])
    return code, capsys.readouterr()


def test_not_a_mesh_is_refused(tmp_path, capsys):
    bad = tmp_path / "notes.stl"
    bad.write_text("this is not a mesh\n")
    code, out = _cli(capsys, bad, "--out", tmp_path / "p.toml")
    assert code == 2 and "holds no triangles: an empty mesh, or not a mesh" in out.err
    assert not out.out
    (tmp_path / "notes.txt").write_text("this is not a mesh\n")
    code, out = _cli(capsys, tmp_path / "notes.txt", "--out", tmp_path / "p.toml")
    assert code == 2 and "is not a triangle mesh trimesh can read" in out.err
    code, out = _cli(capsys, tmp_path / "missing.stl", "--out", tmp_path / "p.toml")
    assert code == 2 and "no such mesh file" in out.err
    assert not (tmp_path / "p.toml").exists()


def test_empty_mesh_is_refused(tmp_path, capsys):
    empty = tmp_path / "empty.ply"
    empty.write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y"
                     "\nproperty float z\nelement face 0\nproperty list uchar int "
                     "vertex_indices\nend_header\n")
    code, out = _cli(capsys, empty, "--out", tmp_path / "p.toml")
    assert code == 2 and "holds no triangles: an empty mesh" in out.err


def test_sphere_is_refused_as_not_a_mandible(tmp_path, capsys):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    sphere.export(tmp_path / "ball.stl")
    code, out = _cli(capsys, tmp_path / "ball.stl", "--out", tmp_path / "p.toml")
    assert code == 2 and "far from a mandible" in out.err, out.err
    with pytest.raises(InputError, match=r"% of the jaw's size, allowed 12 %"):
        personalise(tmp_path / "ball.stl")


def test_wrong_units_are_refused_with_the_fix(patient, tmp_path, capsys):
    code, out = _cli(capsys, patient["mesh"], "--out", tmp_path / "p.toml")  # cm read as mm
    assert code == 2
    assert "times the size of the template mandible" in out.err
    assert "give --units cm" in out.err
    code, out = _cli(capsys, patient["mesh"], "--units", "m", "--out", tmp_path / "p.toml")
    assert code == 2 and "give --units cm" in out.err


def test_several_shells_use_the_largest_with_a_warning(patient, tmp_path):
    from invstat.personalise.inputs import read_patient_mesh

    loose = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    loose.apply_translation([30.0, 0.0, 0.0])
    two = trimesh.util.concatenate([patient["mm"], loose])
    two.export(tmp_path / "two.ply")
    with pytest.warns(InvstatWarning, match=r"has 2 shells; the largest .* ignored: 80 "
                                            r"triangles"):
        pm = read_patient_mesh(tmp_path / "two.ply")
    assert len(pm.mesh.faces) == len(patient["mm"].faces) and pm.shells == 2


def test_bad_landmark_files_name_the_problem(patient, tmp_path):
    bad = tmp_path / "lm.csv"
    bad.write_text("name,x,y,z\npogonion,1,2\n")
    with pytest.raises(InputError, match=r"lm.csv: line 2: expected 4 fields"):
        personalise(patient["mesh"], units="cm", landmarks=bad)
    bad.write_text("name,x,y,z\nchin_tip,1,2,3\n")
    with pytest.raises(InputError, match=r"landmarks unknown to the template .*: chin_tip"):
        personalise(patient["mesh"], units="cm", landmarks=bad)


def test_template_needs_mesh_and_landmarks(patient, tmp_path):
    data = invstat.load_model("default").to_dict()
    del data["mesh"]
    invstat.model_from_dict(data).save(tmp_path / "no_mesh.toml")
    with pytest.raises(InputError, match=r"template model .* has no \[mesh\] table"):
        personalise(patient["mesh"], units="cm", template=tmp_path / "no_mesh.toml")
    del data["landmarks"]
    invstat.model_from_dict(data).save(tmp_path / "bare.toml")
    with pytest.raises(InputError, match=r"has no \[landmarks\] table"):
        personalise(patient["mesh"], units="cm", template=tmp_path / "bare.toml")


# ---------------------------------------------------------------- the real second mesh
@pytest.mark.skipif(not (SHARED_JAW / "jaw_smooth.obj").is_file(),
                    reason="the full-resolution ArtiSynth mesh is not present")
def test_full_resolution_artisynth_mesh_from_the_decimated_template(tmp_path):
    res = personalise(SHARED_JAW / "jaw_smooth.obj", calibrate=False)
    assert res.surface["patient_to_template"]["mean_mm"] < 0.5
    assert res.surface["template_to_patient"]["mean_mm"] < 0.5
    # the template was cut from this mesh: the pose is the identity and the points stay put
    assert res.similarity.scale == pytest.approx(1.0, abs=0.01)
    tm = invstat.load_model("default")
    got, want = _points(res.model), _points(tm)
    err = np.array([np.linalg.norm(got[k] - want[k]) for k in want])
    assert err.mean() < 0.5


def test_badly_landed_registration_is_refused_not_written(patient, tmp_path):
    """A landmark 15 mm off (menton digitised on the hyoid, say): reported, nothing written."""
    text = patient["landmarks"].read_text().splitlines()
    rows = [ln if not ln.startswith("menton,") else
            "menton," + ",".join(repr(float(v) + d) for v, d in
                                 zip(ln.split(",")[1:], (0.0, 0.0, -1.5), strict=True))
            for ln in text]
    bad = tmp_path / "bad_cm.csv"
    bad.write_text("\n".join(rows) + "\n")
    out = tmp_path / "p.toml"
    with pytest.raises(InputError, match=r"the registration landed badly \(.*(landmark menton "
                                         r"residual|surface distance)"):
        personalise(patient["mesh"], units="cm", landmarks=bad, out=out, calibrate=False)
    assert not out.exists()


def test_poor_registration_verdict_and_thresholds():
    from invstat.personalise.quality import SurfaceDistance, check_registration

    ok = SurfaceDistance(0.2, 0.5, 1.0)
    assert check_registration(ok, {"menton": 0.4}, "x.stl") == []
    bad = check_registration(SurfaceDistance(1.2, 2.6, 5.0), {"menton": 3.5}, "x.stl")
    assert bad == ["mean surface distance 1.20 mm > 1 mm",
                   "95th-percentile surface distance 2.60 mm > 2.5 mm",
                   "landmark menton residual 3.50 mm > 3 mm"]
