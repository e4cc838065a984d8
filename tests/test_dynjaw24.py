"""The bundled 24-muscle jaw: contents, every criterion, the spring criterion's slack muscles."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from problems import ARTISYNTH, TABLE1

import invstat

OPENERS = ("superior_lateral_pterygoid", "inferior_lateral_pterygoid", "anterior_digastric",
           "anterior_mylohyoid", "posterior_mylohyoid", "geniohyoid")


def test_contents_and_maximum_forces():
    m = invstat.load_model("dynjaw24")
    assert len(m.muscles) == 24
    fmax = {n: mu.fmax for n, mu in m.muscles.items()}
    # Peck et al. 2000 (ArtiSynth), Buchaillard et al. 2009 (mylohyoid 177 mm^2 split, geniohyoid
    # 80 mm^2), van Eijden et al. 1997 (anterior digastric), all at 40 N/cm^2
    expect = {"superior_lateral_pterygoid": 66.9 / 0.7 * 0.3, "inferior_lateral_pterygoid": 66.9,
              "anterior_digastric": 40.0, "anterior_mylohyoid": 35.4,
              "posterior_mylohyoid": 35.4, "geniohyoid": 32.0,
              "superficial_masseter": 190.4, "medial_pterygoid": 174.8}
    for base, f in expect.items():
        for side in ("right", "left"):
            assert fmax[f"{base}_{side}"] == pytest.approx(f, rel=1e-12)
    for side in ("right", "left"):
        assert m.muscles[f"geniohyoid_{side}"].segment == "distal"
        assert m.muscles[f"inferior_lateral_pterygoid_{side}"].segment == f"proximal_{side}"
        assert all(m.muscles[f"{b}_{side}"].stiffness is None for b in OPENERS)
        assert m.supports[f"condyle_{side}"].eminence_angle == 40.0
    assert set(m.landmarks) >= {"infradentale", "condyle_centre_right", "condyle_centre_left"}
    assert invstat.model_from_toml(m.to_toml()) == m


@pytest.mark.parametrize("pose", [{}, {"gape": 20.0}])
def test_every_criterion_solves_it(pose):
    m = invstat.load_model("dynjaw24")
    for crit in invstat.available_criteria():
        r = invstat.solve(m, crit, pose=pose)
        assert r.status == "optimal", (crit, r.message)
        assert r.residual < 1e-8


def test_spring_openers_are_slack_and_closers_keep_table1():
    r = invstat.solve("dynjaw24", "spring")
    for name, f in r.muscle_forces.items():
        base, side = name.rsplit("_", 1)
        if base in OPENERS:
            assert f == 0.0
        else:
            assert f == pytest.approx(TABLE1[base][0 if side == "right" else 1], rel=1e-9)
    assert set(r.info["slack"]) == {f"{b}_{s}" for b in OPENERS for s in ("right", "left")}
    assert "carry no force" in r.message
    # min_energy agrees (no spring compressed)
    e = invstat.solve("dynjaw24", "min_energy")
    np.testing.assert_allclose(e.x, r.x, rtol=1e-7, atol=1e-6)


@pytest.mark.parametrize("crit", ["spring", "min_energy"])
def test_without_stiffness_error_names_the_muscles(crit):
    with pytest.raises(invstat.ModelFileError, match=r"missing for .*geniohyoid_left"):
        invstat.solve("dynjaw24", crit, options={"without_stiffness": "error"})
    with pytest.raises(invstat.ModelFileError, match="stiffness"):
        invstat.solve("dynjaw", crit)  # no muscle has a stiffness: refused either way


@pytest.mark.skipif(not ARTISYNTH.is_dir(), reason="needs the shared ArtiSynth data")
def test_the_tool_regenerates_the_bundled_file(tmp_path):
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "dynjaw24.toml"
    subprocess.run([sys.executable, "tools/make_dynjaw24.py", "--out", str(out)], cwd=root,
                   check=True)
    assert out.read_text() == (root / "invstat" / "data" / "dynjaw24.toml").read_text()


def test_opensim_round_trip_keeps_eminence_supports_and_optimal_lengths(tmp_path):
    from invstat.interop import export_osim, import_osim
    from invstat.statics.pose import on_eminence

    m = on_eminence(invstat.load_model("dynjaw24"))
    m2, rep = import_osim(export_osim(m, tmp_path / "e.osim").path)
    assert rep.restored and rep.dropped == ()
    assert dict(m2.supports) == dict(m.supports)
    for n, mu in m.muscles.items():
        assert m2.muscles[n].optimal_length == mu.optimal_length
        assert m2.muscles[n].tendon_ratio == mu.tendon_ratio
    a = invstat.solve(m, "min_max_activation", pose={"gape": 15.0})
    b = invstat.solve(m2, "min_max_activation", pose={"gape": 15.0})
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-9)


def test_calibration_leaves_the_openers_slack():
    cal = invstat.calibrate("dynjaw24", "table1")
    ref = invstat.load_model("pachnicz2021")
    assert set(cal.stiffness) == set(ref.muscles)
    for name, c in cal.stiffness.items():
        assert c == pytest.approx(ref.muscles[name].stiffness, rel=1e-12)
    assert cal.check_max_error_N < 1e-9
    assert cal.model.muscles["geniohyoid_left"].stiffness is None
    d = invstat.load_model("dynjaw24").to_dict()
    d["muscles"]["geniohyoid_left"]["stiffness"] = 3.0
    with pytest.raises(invstat.ModelFileError, match="no target force for geniohyoid_left"):
        invstat.calibrate(invstat.model_from_dict(d), "table1")


def test_personalise_with_the_24_muscle_template(tmp_path):
    """A patient 10 % larger than the template: 24 muscles, optimal lengths scaled with them."""
    import trimesh

    from invstat.personalise.builder import personalise

    mesh = trimesh.load(Path(invstat.__file__).parent / "data" / "template_mandible.ply")
    mesh.apply_scale(1.1)
    mesh.export(tmp_path / "patient.stl")
    res = personalise(tmp_path / "patient.stl", out=tmp_path / "patient.toml",
                      template="dynjaw24")
    m = invstat.load_model(tmp_path / "patient.toml")
    t = invstat.load_model("dynjaw24")
    assert len(m.muscles) == 24 and res.similarity.scale == pytest.approx(1.1, rel=0.02)
    for name, mu in m.muscles.items():
        ratio = mu.optimal_length / mu.line_length
        assert ratio == pytest.approx(t.muscles[name].optimal_length
                                      / t.muscles[name].line_length, rel=1e-6)
        assert (mu.stiffness is None) == (t.muscles[name].stiffness is None)
    cap = invstat.capacity(m, "incisal", pose={"gape": 20.0})
    assert cap.status == "optimal" and cap.magnitude > 0
