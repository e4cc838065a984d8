"""Mandible meshes: the generated default mesh, the ArtiSynth mesh, the split, plans, export,
pictures."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from problems import ARTISYNTH

import invstat
from invstat.cli.app import main
from invstat.errors import InputError, InvstatWarning, ModelFileError
from invstat.mesh import mesh as M
from invstat.model.model import bundled_model_text
from invstat.statics.plan import transform_points

trimesh = pytest.importorskip("trimesh")


def _artisynth_dir() -> Path | None:
    """../shared/data/artisynth_dynjaw from the repository (or from a worktree's parent)."""
    here = Path(__file__).resolve().parents[1]
    for base in (here, *here.parents):
        cand = base.parent / "shared" / "data" / "artisynth_dynjaw"
        if (cand / "jaw_smooth.obj").is_file():
            return cand
    return ARTISYNTH if (ARTISYNTH / "jaw_smooth.obj").is_file() else None


JAW = _artisynth_dir()
needs_jaw = pytest.mark.skipif(JAW is None, reason="../shared/data/artisynth_dynjaw not present")


def _model_file(tmp_path, base="dynjaw", extra=""):
    path = tmp_path / "model.toml"
    text = bundled_model_text(base)
    if "[mesh]" in extra:  # replace the bundled model's own [mesh] table
        text = text.replace('[mesh]\npath = "invstat:template_mandible.ply"\nunits = "mm"\n', "")
    path.write_text(text + "\n" + extra, encoding="utf-8")
    return invstat.load_model(path)


@pytest.fixture(scope="module")
def default():
    model = invstat.load_model("default")
    mesh = M.default_mesh(model)
    return model, mesh, M.split_mesh(mesh, model)


# ---------------------------------------------------------------- the generated default mesh
def test_default_mesh_watertight_plausible_volume_and_near_every_point(default):
    _, mesh, _ = default
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0
    # adult mandibles (with teeth) are roughly 40-100 cm^3; the ArtiSynth CT mesh is 57.6 cm^3
    assert 40e3 < mesh.volume < 100e3
    for name in ("default", "dynjaw", "pachnicz2021"):
        res = M.check_mesh(mesh, invstat.load_model(name))
        assert res.ok, [(p.name, p.distance) for p in res.failures]
        assert len(res.points) == 15
        assert res.tolerance == invstat.tolerances.MESH_POINT_DISTANCE_MM == 3.0
        assert res.max_distance < 2.6


def test_default_mesh_is_deterministic_and_symmetric(default):
    _, mesh, _ = default
    again = M.default_mesh(invstat.load_model("dynjaw"))
    assert np.allclose(np.sort(again.vertices, axis=0), np.sort(mesh.vertices, axis=0))
    mirrored = mesh.vertices * [-1, 1, 1]  # the bundled frame: x = left
    _, d, _ = trimesh.proximity.closest_point(mesh, mirrored[::7])
    assert d.max() < 1e-6


def test_default_mesh_needs_bundled_landmarks():
    model = invstat.load_model("default")
    bare = model.replace(muscles={})
    with pytest.raises(InputError, match="no muscle named superficial_masseter"):
        M.default_mesh(bare)


# ---------------------------------------------------------------- the ArtiSynth CT mesh
@needs_jaw
def test_artisynth_mesh_loads_checks_and_splits_with_dynjaw(tmp_path):
    rel = os.path.relpath(JAW / "jaw_smooth.obj", tmp_path)
    model = _model_file(tmp_path, extra=f'[mesh]\npath = "{rel}"\nunits = "mm"\n')
    spec = M.mesh_spec(model)
    assert spec.path.resolve() == (JAW / "jaw_smooth.obj").resolve()
    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)
        mesh = M.load_mesh(model)
        segs = M.split_mesh(mesh, model)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(57635.07, rel=1e-4)
    res = M.check_mesh(mesh, model)
    assert res.ok
    assert res.max_distance == pytest.approx(2.40, abs=0.01)  # condyle centres, 4 mm lowered
    assert all(s.is_watertight for s in segs.values())
    assert sum(s.volume for s in segs.values()) == pytest.approx(mesh.volume, rel=1e-9)
    assert segs["proximal_right"].volume == pytest.approx(segs["proximal_left"].volume,
                                                          rel=1e-3)
    rejoined = M.join(M.displace(segs, model, None))
    assert rejoined.volume == pytest.approx(mesh.volume, rel=1e-3)


# ---------------------------------------------------------------- the split and plans
def test_split_volumes_sum_and_zero_plan_rejoin(default):
    model, mesh, segs = default
    assert set(segs) == set(M.SEGMENT_NAMES)
    assert all(s.is_watertight for s in segs.values())
    assert sum(s.volume for s in segs.values()) == pytest.approx(mesh.volume, rel=1e-9)
    rejoined = M.join(M.displace(segs, model, {"dtr": 0.0}))
    assert rejoined.is_watertight
    assert abs(rejoined.volume / mesh.volume - 1) < 1e-3
    # mirror-symmetric cut of a mirror-symmetric mesh
    assert segs["proximal_right"].volume == pytest.approx(segs["proximal_left"].volume,
                                                          rel=1e-6)


def test_dtr_moves_distal_centroid_5mm_anterior(default):
    model, _, segs = default
    moved = M.displace(segs, model, {"dtr": 5.0})
    A = np.asarray(model.frame.anterior)
    shift = moved["distal"].center_mass - segs["distal"].center_mass
    assert np.allclose(shift, 5.0 * A, atol=1e-9)
    for side in ("proximal_right", "proximal_left"):
        assert np.allclose(moved[side].vertices, segs[side].vertices)


def test_rotation_moves_segment_as_the_statics_do(default):
    model, _, segs = default
    plan = {"yaw_right": 4.0, "pitch_right": -2.0, "drot": 3.0}
    moved = M.displace(segs, model, plan)
    for name in M.SEGMENT_NAMES:
        expect = transform_points(model, plan, name, segs[name].center_mass)[0]
        assert np.allclose(moved[name].center_mass, expect, atol=1e-9)
        assert moved[name].volume == pytest.approx(segs[name].volume, rel=1e-12)


def test_model_points_fall_in_their_segments(default):
    model, _, _ = default
    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)
        assert M.check_assignment(model) == []
    got = M.classify_points(model, [m.insertion for m in model.muscles.values()])
    assert list(got) == [m.segment for m in model.muscles.values()]


def test_misplaced_cut_warns_naming_points(tmp_path):
    model = _model_file(tmp_path, extra="[split]\nbuccal_cut_anterior_of_condyle = 5.0\n")
    with pytest.warns(InvstatWarning, match="anterior_temporalis_right is on segment "
                                            "'proximal_right' in the model but falls in "
                                            "'distal'"):
        bad = M.check_assignment(model)
    assert ("middle_temporalis_left", "proximal_left", "distal") in bad


def test_split_per_side_override(tmp_path):
    model = _model_file(tmp_path, extra="[split.left]\nmedial_cut_below_condyle = 30.0\n")
    planes = M.split_planes(model)
    C = np.asarray(model.segments["proximal_left"].pivot)
    assert np.allclose(planes["left"].medial[0], C - [0, 0, 30.0])
    C = np.asarray(model.segments["proximal_right"].pivot)
    assert np.allclose(planes["right"].medial[0], C - [0, 0, 24.0])


@pytest.mark.parametrize(("extra", "match"), [
    ("[split]\nwidth = 3\n", r"\[split\] key 'width': unknown key"),
    ("[split]\nsagittal_cut_yaw = 95.0\n", r"\[split\] key 'sagittal_cut_yaw'"),
    ("[split.left]\nmedial_cut_below_condyle = -1.0\n",
     r"\[split.left\] key 'medial_cut_below_condyle': must be > 0"),
    ("[split]\nmedial_cut_below_condyle = \"low\"\n", "expected a finite number"),
])
def test_split_errors_name_table_and_key(tmp_path, extra, match):
    model = _model_file(tmp_path, extra=extra)
    with pytest.raises(ModelFileError, match=match):
        M.split_planes(model)


def test_contact_report_zero_plan_and_advancement(default):
    model, _, segs = default
    zero = M.contact_report(segs, model, None)
    assert {(c.a, c.b) for c in zero} == {("distal", "proximal_right"),
                                          ("distal", "proximal_left")}
    for c in zero:
        assert c.contact_area > 500.0
        assert max(c.gap_max, c.overlap_depth_max, c.sliding_mean) < 1e-9
        assert abs(c.overlap_volume) < 1e-6 * segs["distal"].volume
    adv = M.contact_report(segs, model, {"dtr": 5.0})
    for c in adv:
        assert c.gap_max == pytest.approx(5.0, abs=1e-9)  # the buccal (Dal Pont) cut opens
        assert 0.0 < c.sliding_mean <= 5.0 + 1e-9
        assert c.overlap_volume > 0.0  # the yawed sagittal cut makes the cortices overlap


# ---------------------------------------------------------------- [mesh] table
def _write_mesh(mesh, path):
    mesh.export(path)
    return path


def test_mesh_table_units_and_transform(tmp_path, default):
    _, mesh, _ = default
    cm = mesh.copy()
    cm.apply_translation([0.0, 0.0, -10.0])
    cm.apply_scale(0.1)
    _write_mesh(cm, tmp_path / "jaw_cm.ply")
    T = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 10.0], [0, 0, 0, 1]]
    model = _model_file(tmp_path, extra=f'[mesh]\npath = "jaw_cm.ply"\nunits = "cm"\n'
                                        f'transform = {T}\ntolerance = 2.6\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)
        loaded = M.load_mesh(model)
    assert loaded.volume == pytest.approx(mesh.volume, rel=1e-6)
    assert M.check_mesh(loaded, model).tolerance == 2.6


def test_mesh_far_from_points_warns_each(tmp_path, default):
    _, mesh, _ = default
    _write_mesh(mesh, tmp_path / "jaw.stl")
    model = _model_file(tmp_path, extra='[mesh]\npath = "jaw.stl"\n'
                                        'transform = [[1,0,0,0],[0,1,0,60],[0,0,1,0],'
                                        '[0,0,0,1]]\n')
    with pytest.warns(InvstatWarning, match=r"15 model point\(s\) lie farther than 3 mm") as w:
        M.load_mesh(model)
    assert "condyle_left (support)" in str(w[0].message)


def test_open_mesh_is_an_error(tmp_path, default):
    _, mesh, _ = default
    holed = mesh.copy()
    holed.update_faces(np.arange(len(holed.faces)) != 0)
    _write_mesh(holed, tmp_path / "open.stl")
    model = _model_file(tmp_path, extra='[mesh]\npath = "open.stl"\n')
    with pytest.raises(ModelFileError, match=r"\[mesh\] key 'path': the mesh .* is not a closed "
                                             r"surface \(3 boundary edges\)"):
        M.load_mesh(model)


@pytest.mark.parametrize(("extra", "match"), [
    ('[mesh]\nunits = "mm"\n', r"\[mesh\] key 'path': missing"),
    ('[mesh]\npath = "x.stl"\nunits = "inch"\n', r"key 'units': unknown units 'inch'"),
    ('[mesh]\npath = "x.stl"\ncolour = 1\n', r"key 'colour': unknown key"),
    ('[mesh]\npath = "x.stl"\ntransform = [[1, 0, 0], [0, 1, 0]]\n', r"key 'transform'"),
    ('[mesh]\npath = "x.stl"\ntransform = [[1,1,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n',
     r"must be a rotation"),
    ('[mesh]\npath = "x.stl"\ntolerance = 0\n', r"key 'tolerance': must be > 0"),
])
def test_mesh_table_errors_name_file_table_key(tmp_path, extra, match):
    model = _model_file(tmp_path, extra=extra)
    with pytest.raises(ModelFileError, match=match) as exc:
        M.load_mesh(model)
    assert exc.value.file == str(tmp_path / "model.toml") and exc.value.table == "mesh"


def test_missing_mesh_file(tmp_path):
    model = _model_file(tmp_path, extra='[mesh]\npath = "nowhere.stl"\n')
    with pytest.raises(ModelFileError, match=r"no such mesh file: .*nowhere\.stl"):
        M.load_mesh(model)


# ---------------------------------------------------------------- export and CLI
@pytest.mark.parametrize("ext", M.MESH_FORMATS)
def test_export_formats_roundtrip(tmp_path, default, ext):
    _, _, segs = default
    out = M.export_mesh(M.join(segs), tmp_path / f"jaw.{ext}")
    back = trimesh.load(out, force="mesh")
    assert back.volume == pytest.approx(sum(s.volume for s in segs.values()), rel=1e-3)
    assert not list(tmp_path.glob(".jaw*"))  # atomic: no temporary left behind


def test_export_bad_extension(tmp_path, default):
    with pytest.raises(InputError, match=r"one of \.stl, \.ply, \.obj"):
        M.export_mesh(default[1], tmp_path / "jaw.vtk")


def test_cli_mesh_writes_post_operative_segments(tmp_path, capsys, default):
    model = default[0]
    segs = M.split_mesh(M.load_mesh(model), model)  # the bundled template mandible
    out = tmp_path / "post.stl"
    assert main(["mesh", "default", "--plan", "dtr=5", "--segments", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "osteotomy surfaces after the plan (dtr=5)" in text and "5.00" in text
    back = trimesh.load(out, force="mesh")
    assert back.volume == pytest.approx(sum(s.volume for s in segs.values()), rel=1e-4)
    A = np.asarray(model.frame.anterior)
    # the chin (distal) is the most anterior part: advanced by 5 mm
    assert (back.vertices @ A).max() == pytest.approx((segs["distal"].vertices @ A).max() + 5,
                                                      abs=1e-4)
    assert main(["mesh", "default", "--out", str(tmp_path / "x.vtk")]) == 2


def test_cli_show_writes_png(tmp_path, capsys):
    out = tmp_path / "fig.png"
    assert main(["show", "default", "--plan", "dtr=5", "--out", str(out), "--dpi", "60"]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert main(["show", "default", "--out", str(tmp_path / "fig.txt")]) == 2
    assert main(["show", "default", "--plan", "nope=1", "--out", str(out)]) == 2


def test_render_preoperative_figure(default):
    from invstat.output import pictures as view

    model, mesh, _ = default
    fig = view.render(model, mesh=mesh, dpi=50)
    assert "pre-operative" in fig._suptitle.get_text()
    titles = [ax.get_title() for ax in fig.axes[:3]]
    assert titles[0].startswith("lateral") and titles[1].startswith("frontal")
    assert titles[2].startswith("top")
    # one scale in all views
    spans = {round(ax.get_xlim()[1] - ax.get_xlim()[0], 6) for ax in fig.axes[:3]}
    assert len(spans) == 1
    # lateral view: anterior to the right, so the bite point lies right of the condyles
    right, up, _ = view.view_axes(model, "lateral")
    assert np.allclose(right, model.frame.anterior) and np.allclose(up, model.frame.superior)


def test_cli_show_unknown_criterion(tmp_path):
    assert main(["show", "default", "--criterion", "nope", "--out",
                 str(tmp_path / "f.png")]) == 2
    assert not (tmp_path / "f.png").exists()
