"""The bundled CT-derived template mandible, the `invstat:` mesh paths, segments in several
pieces (manifold3d without `compose`), one closed body from `invstat mesh` and invstat's own
segment files loaded back as [mesh]."""

from __future__ import annotations

import os
import warnings
from importlib import resources

import numpy as np
import pytest
import trimesh
from problems import ARTISYNTH

import invstat
from invstat.cli.app import main
from invstat.errors import InvstatWarning, ModelFileError
from invstat.mesh import mesh as M
from invstat.model.model import bundled_model_text


def _model_file(tmp_path, mesh_table: str, base="default"):
    text = bundled_model_text(base).replace(
        '[mesh]\npath = "invstat:template_mandible.ply"\nunits = "mm"\n', mesh_table)
    (tmp_path / "model.toml").write_text(text, encoding="utf-8")
    return invstat.load_model(tmp_path / "model.toml")


@pytest.fixture(scope="module")
def template():
    model = invstat.load_model("default")
    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)
        mesh = M.load_mesh(model)
    return model, mesh


def test_bundled_template_is_small_closed_and_fits_the_model(template):
    model, mesh = template
    spec = M.mesh_spec(model)
    assert spec.path.name == "template_mandible.ply" and spec.path.is_file()
    assert spec.path.stat().st_size < 150_000  # binary PLY, 112 KiB
    assert len(mesh.vertices) == 3002 and len(mesh.faces) == 6000
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert mesh.volume == pytest.approx(57526.0, rel=1e-4)  # the CT mesh: 57635 mm^3
    res = M.check_mesh(mesh, model)
    assert res.ok and res.max_distance == pytest.approx(2.40, abs=0.05)  # condyle centres
    licence = resources.files("invstat.data").joinpath("LICENSE_artisynth_models.txt")
    assert "Redistributions of source code and data must retain" in licence.read_text()
    # the same mesh for dynjaw, and the bundled models' frame: x = left, symmetric
    assert M.mesh_spec(invstat.load_model("dynjaw")).path == spec.path
    _, d, _ = trimesh.proximity.closest_point(mesh, mesh.vertices[::5] * [-1, 1, 1])
    assert d.max() < 0.3


def test_template_splits_into_closed_segments(template):
    model, mesh = template
    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)
        segs = M.split_mesh(mesh, model)
    assert all(s.is_watertight for s in segs.values())
    assert sum(s.volume for s in segs.values()) == pytest.approx(mesh.volume, rel=1e-9)
    assert segs["proximal_right"].volume == pytest.approx(segs["proximal_left"].volume,
                                                          rel=2e-2)


@pytest.mark.skipif(not (ARTISYNTH / "jaw_smooth.obj").is_file(),
                    reason="the full-resolution ArtiSynth mesh is not present")
def test_template_is_within_its_decimation_error_of_the_ct_mesh(template):
    full = trimesh.load(ARTISYNTH / "jaw_smooth.obj", force="mesh")
    _, d, _ = trimesh.proximity.closest_point(template[1], full.vertices)
    assert d.mean() < 0.03 and d.max() < 0.15  # measured 0.025 / 0.145 mm


def test_bundled_mesh_path_errors(tmp_path):
    model = _model_file(tmp_path, '[mesh]\npath = "invstat:nope.ply"\n')
    with pytest.raises(ModelFileError, match=r"key 'path': no mesh named 'nope.ply' is bundled "
                                             r"with invstat; bundled: template_mandible.ply"):
        M.load_mesh(model)


def test_copied_bundled_model_still_finds_the_template(tmp_path, capsys):
    assert main(["model", "default"]) == 0
    (tmp_path / "mine.toml").write_text(capsys.readouterr().out)
    assert M.load_mesh(invstat.load_model(tmp_path / "mine.toml")).is_watertight


def test_segment_in_two_pieces(tmp_path, template):
    """A loose shell in the proximal region: that segment has two pieces (manifold3d 4 has no
    Manifold.compose)."""
    model, mesh = template
    C = np.asarray(model.supports["condyle_right"].point)
    loose = trimesh.creation.icosphere(subdivisions=2, radius=2.0)
    loose.apply_translation(C + np.array([-12.0, 0.0, 0.0]))  # lateral of the condyle
    two = trimesh.util.concatenate([mesh, loose])
    two.export(tmp_path / "two.stl")
    m2 = _model_file(tmp_path, '[mesh]\npath = "two.stl"\n')
    surface = M.load_mesh(m2)
    segs = M.split_mesh(surface, m2)
    assert len(segs["proximal_right"].split(only_watertight=False, repair=False)) == 2
    assert sum(s.volume for s in segs.values()) == pytest.approx(mesh.volume + loose.volume,
                                                                 rel=1e-6)
    assert main(["mesh", str(tmp_path / "model.toml"), "--out", str(tmp_path / "o.stl")]) == 0


def test_cli_mesh_without_plan_writes_one_closed_body(tmp_path, template, capsys):
    _, mesh = template
    assert main(["mesh", "default", "--out", str(tmp_path / "pre.stl")]) == 0
    back = trimesh.load(tmp_path / "pre.stl", force="mesh")
    assert back.is_watertight and len(back.split(only_watertight=False, repair=False)) == 1
    assert back.volume == pytest.approx(mesh.volume, rel=1e-5)
    # with a plan: one body too (the union of the displaced segments)
    assert main(["mesh", "default", "--plan", "dtr=5", "--out", str(tmp_path / "post.stl")]) == 0
    post = trimesh.load(tmp_path / "post.stl", force="mesh")
    assert post.is_watertight and len(post.split(only_watertight=False, repair=False)) == 1


@pytest.mark.parametrize("ext", ["stl", "ply", "obj"])
def test_own_three_segment_output_loads_back_as_mesh(tmp_path, template, ext, capsys):
    _, mesh = template
    out = tmp_path / f"segments.{ext}"
    assert main(["mesh", "default", "--segments", "--out", str(out)]) == 0
    raw = trimesh.load(out, force="mesh")
    assert not raw.is_watertight  # three bodies touching along the cut faces
    model = _model_file(tmp_path, f'[mesh]\npath = "{os.path.basename(out)}"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)
        back = M.load_mesh(model)
    assert back.is_watertight and len(back.split(only_watertight=False, repair=False)) == 1
    assert back.volume == pytest.approx(mesh.volume, rel=1e-5)
    assert main(["mesh", str(tmp_path / "model.toml")]) == 0


def test_closed_shells_of_touching_bodies(template):
    model, mesh = template
    segs = M.split_mesh(mesh, model)
    soup = trimesh.util.concatenate(list(segs.values()))
    soup.merge_vertices()
    shells = M.closed_shells(soup)
    assert sorted(len(s) for s in shells) == sorted(len(s.faces) for s in segs.values())
