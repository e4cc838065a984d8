"""OpenSim interoperability without OpenSim: export to .osim and import back (invstat.interop).

The cross-check against OpenSim itself runs in its own virtual environment and process
(tools/opensim_check/, run by .ci/run); these tests need only the standard library's XML.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh
from problems import hinge_dict

import invstat
from invstat.cli import main
from invstat.errors import InputError, InvstatWarning, ModelFileError, OptionError
from invstat.interop import (
    allowed_twists,
    export_osim,
    import_osim,
    joint_for_supports,
    osim_text,
    postoperative_model,
)
from invstat.interop.functions import evaluate, spline
from invstat.interop.supports import twist_space_equal
from invstat.model import BUNDLED_MODELS

BUNDLED = sorted(set(BUNDLED_MODELS) - {"default"})


def _max_rel(a: dict, b: dict, floor: float = 1e-300) -> float:
    scale = max(max(abs(v) for v in a.values()), floor)
    return max(abs(a[k] - b[k]) for k in a) / scale


def _assert_same_model(m, m0, *, atol_mm=1e-9, supports=True):
    assert m.name == m0.name and m.source == m0.source
    assert m.frame == m0.frame and m.frame_given == m0.frame_given
    assert dict(m.segments) == dict(m0.segments)
    assert list(m.muscles) == list(m0.muscles) and list(m.loads) == list(m0.loads)
    for n, mu in m0.muscles.items():
        got = m.muscles[n]
        assert got.segment == mu.segment
        np.testing.assert_allclose(got.origin, mu.origin, rtol=0, atol=atol_mm)
        np.testing.assert_allclose(got.insertion, mu.insertion, rtol=0, atol=atol_mm)
        assert got.pcsa == pytest.approx(mu.pcsa, rel=1e-12)
        assert got.max_stress == mu.max_stress
        assert (got.length is None) == (mu.length is None)
        assert (got.stiffness is None) == (mu.stiffness is None)
        if mu.stiffness is not None:
            assert got.stiffness == pytest.approx(mu.stiffness, rel=1e-12)
    for n, ld in m0.loads.items():
        got = m.loads[n]
        assert got.segment == ld.segment
        np.testing.assert_allclose(got.point, ld.point, rtol=0, atol=atol_mm)
        np.testing.assert_allclose(got.force, ld.force, rtol=1e-12, atol=1e-12)
    if supports:
        assert list(m.supports) == list(m0.supports)
        for n, s in m0.supports.items():
            got = m.supports[n]
            assert got.segment == s.segment and got.unilateral == s.unilateral
            np.testing.assert_allclose(got.point, s.point, rtol=0, atol=atol_mm)
            np.testing.assert_allclose(got.directions, s.directions, rtol=0, atol=1e-15)
    ext = {k: v for k, v in m.extensions.items() if k != "mesh"}
    ext0 = {k: v for k, v in m0.extensions.items() if k != "mesh"}
    assert ext == ext0


# --------------------------------------------------------------------------------------------
# round trip: import(export(m)) == m
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", BUNDLED)
def test_round_trip_every_bundled_model(name, tmp_path):
    m0 = invstat.load_model(name)
    out = export_osim(m0, tmp_path / f"{name}.osim")
    assert out.mesh_path is not None and out.mesh_path.is_file()
    with warnings.catch_warnings():
        warnings.simplefilter("error", InvstatWarning)  # nothing dropped
        m, rep = import_osim(out.path, out=tmp_path / f"{name}.toml")
    assert rep.restored and rep.dropped == ()
    _assert_same_model(m, m0)
    solved = 0
    for c in invstat.available_criteria():
        try:
            a = invstat.solve(m0, c)
        except InputError as exc:  # e.g. a criterion that needs stiffnesses dynjaw lacks
            with pytest.raises(type(exc)):
                invstat.solve(m, c)
            continue
        b = invstat.solve(m, c)
        solved += 1
        assert a.status == b.status == "optimal", c
        assert _max_rel(a.muscle_forces, b.muscle_forces) <= 1e-9, c
        ra = {f"{k}{i}": v for k, vec in a.support_reactions.items() for i, v in enumerate(vec)}
        rb = {f"{k}{i}": v for k, vec in b.support_reactions.items() for i, v in enumerate(vec)}
        # relative to at least 1 N: dynjaw24's 24 muscles can balance the bite with joint
        # reactions of 1e-8 N under min_joint_reaction
        assert _max_rel(ra, rb, floor=1.0) <= 1e-9, c
    assert solved >= (9 if name == "pachnicz2021" else 7)
    # the written model validates and loads back unchanged from TOML
    m.save(tmp_path / f"{name}.toml")
    again = invstat.load_model(tmp_path / f"{name}.toml")
    _assert_same_model(again, m0)


def test_round_trip_path_actuators_and_postoperative(tmp_path):
    m0 = invstat.load_model("default")
    plan = {"dtr": 5.0, "drot": -2.0, "yaw_left": 1.5}
    out = export_osim(m0, tmp_path / "post.osim", plan=plan, actuator="PathActuator",
                      mesh=False)
    text = out.path.read_text()
    assert text.count("<PathActuator ") == len(m0.muscles)
    assert "Millard" not in text and out.mesh_path is None
    m, _ = import_osim(out.path)
    post = postoperative_model(m0, plan)
    assert post.name == "pachnicz2021 dtr=5, drot=-2, yaw_left=1.5"
    _assert_same_model(m, post)
    # the post-operative model is what invstat computes for the plan
    for c in ("spring", "polynomial", "min_force"):
        a = invstat.solve(m0, c, plan=plan).muscle_forces
        assert _max_rel(a, invstat.solve(m, c).muscle_forces) <= 1e-9, c


def test_postoperative_model_moves_points_with_their_segment():
    m0 = invstat.load_model("default")
    post = postoperative_model(m0, {"dtr": 4.0})
    mp = m0.muscles["medial_pterygoid_right"]  # distal: moves 4 mm anteriorly (-y)
    np.testing.assert_allclose(np.subtract(post.muscles[mp.name].insertion, mp.insertion),
                               [0, -4.0, 0], atol=1e-12)
    assert post.muscles[mp.name].origin == mp.origin
    sm = m0.muscles["superficial_masseter_right"]  # proximal: unchanged
    assert post.muscles[sm.name].insertion == sm.insertion
    assert postoperative_model(m0, None) is m0


def test_export_writes_metres_y_up_and_the_transform(tmp_path):
    m0 = invstat.load_model("default")
    out = export_osim(m0, tmp_path / "d.osim", mesh=False)
    root = ET.parse(out.path).getroot()
    assert root.tag == "OpenSimDocument" and root.get("Version") == "40000"
    model = root.find("Model")
    assert model.findtext("gravity") == "0 0 0"
    joint = model.find("JointSet/objects/PinJoint")
    assert joint.get("name") == "tmj" and joint.find("coordinates/Coordinate") is not None
    # intercondylar axis = OpenSim z (the subject's right): no rotation of the joint frames
    for f in joint.findall("frames/PhysicalOffsetFrame"):
        assert f.findtext("orientation") == "0 0 0"
        np.testing.assert_allclose([float(x) for x in f.findtext("translation").split()],
                                   [-0.03145, 0.07964, 0.0], atol=1e-15)
    mus = model.find("ForceSet/objects/Millard2012EquilibriumMuscle"
                     "[@name='superficial_masseter_right']")
    assert float(mus.findtext("max_isometric_force")) == pytest.approx(40.0 * 4.76, rel=1e-15)
    pts = mus.findall("GeometryPath/PathPointSet/objects/PathPoint")
    assert [p.findtext("socket_parent_frame") for p in pts] == ["/ground", "/bodyset/mandible"]
    # model (x, y, z) mm with anterior -y, superior +z -> OpenSim (-y, z, -x) m
    np.testing.assert_allclose([float(x) for x in pts[1].findtext("location").split()],
                               [-0.018192, 0.03111, 0.047121], atol=1e-15)
    spring = model.find("ForceSet/objects/PathSpring[@name='superficial_masseter_right"
                        "_stiffness']")
    assert spring.findtext("appliesForce") == "false"
    assert float(spring.findtext("stiffness")) == pytest.approx(11000.0)  # 11 N/mm
    pf = model.find("ForceSet/objects/PrescribedForce")
    force = [float(c.findtext("value")) for c in
             pf.findall("FunctionSet[@name='forceFunctions']/objects/Constant")]
    ld = m0.loads["bite_right_first_molar"]
    np.testing.assert_allclose(force, ld.magnitude * np.array([-ld.direction[1],
                                                               ld.direction[2],
                                                               -ld.direction[0]]), rtol=1e-15)
    assert model.find("invstat") is not None
    assert out.transform.points_to_model(out.transform.points_to_osim([1.0, 2.0, 3.0])) \
        == pytest.approx([1.0, 2.0, 3.0], abs=1e-13)


def test_export_attaches_the_mesh_in_the_body_frame(tmp_path):
    m0 = invstat.load_model("default")
    out = export_osim(m0, tmp_path / "jaw.osim")
    assert out.mesh_path == tmp_path / "jaw_mandible.stl"
    root = ET.parse(out.path).getroot()
    assert root.findtext(".//Body[@name='mandible']/attached_geometry/Mesh/mesh_file") \
        == "jaw_mandible.stl"
    written = trimesh.load(out.mesh_path, force="mesh")
    from invstat.mesh import load_mesh

    original = load_mesh(m0, check=False)
    np.testing.assert_allclose(written.bounds[0],
                               out.transform.points_to_osim(original.vertices).min(axis=0),
                               atol=1e-6)
    # the import links it with a transform back to the model frame
    m, _ = import_osim(out.path, out=tmp_path / "jaw.toml")
    assert m.extensions["mesh"]["path"] == "jaw_mandible.stl"
    assert m.extensions["mesh"]["units"] == "m"
    m.save(tmp_path / "jaw.toml")
    back = load_mesh(invstat.load_model(tmp_path / "jaw.toml"), check=False)
    np.testing.assert_allclose(back.bounds, original.bounds, atol=1e-4)  # float32 STL


# --------------------------------------------------------------------------------------------
# supports <-> joints
# --------------------------------------------------------------------------------------------
def _hinge_model(**supports):
    data = hinge_dict([{"insertion": [10, 20, -30], "origin": [12, 10, 30], "pcsa": 2.0},
                       {"insertion": [-10, 20, -30], "origin": [-12, 10, 30], "pcsa": 2.0},
                       {"insertion": [20, 40, -20], "origin": [25, 30, 40], "pcsa": 1.0},
                       {"insertion": [-20, 40, -20], "origin": [-25, 30, 40], "pcsa": 1.0},
                       {"insertion": [30, 10, -10], "origin": [40, -10, 30], "pcsa": 1.5},
                       {"insertion": [-30, 10, -10], "origin": [-40, -10, 30], "pcsa": 1.5},
                       {"insertion": [0, 50, -25], "origin": [0, 45, 35], "pcsa": 1.0},
                       ])
    if supports:
        data["supports"] = supports
    return invstat.model_from_dict(data)


@pytest.mark.parametrize("supports, kind, dof", [
    ({}, "PinJoint", 1),
    ({"ball": {"segment": "body", "point": [0.0, 0.0, 0.0]}}, "BallJoint", 3),
    ({"a": {"segment": "body", "point": [50.0, 0.0, 0.0]},
      "b": {"segment": "body", "point": [-50.0, 0.0, 0.0]},
      "c": {"segment": "body", "point": [0.0, 30.0, 0.0]}}, "WeldJoint", 0),
    # gliding condyles: held only vertically -> 2 translations, 2 rotations
    ({"a": {"segment": "body", "point": [50.0, 0.0, 0.0], "directions": [[0, 0, 1.0]]},
      "b": {"segment": "body", "point": [-50.0, 0.0, 0.0], "directions": [[0, 0, 1.0]]}},
     "CustomJoint", 4),
    # a ball and a point held along one direction: rotation about the line through them
    ({"a": {"segment": "body", "point": [50.0, 0.0, 0.0]},
      "b": {"segment": "body", "point": [-50.0, 0.0, 0.0],
            "directions": [[0, 1.0, 0], [0, 0, 1.0]]}}, "PinJoint", 1),
    ({"a": {"segment": "body", "point": [50.0, 0.0, 0.0], "directions": [[0, 0, 1.0],
                                                                         [1.0, 0, 0]]},
      "b": {"segment": "body", "point": [-50.0, 0.0, 0.0], "directions": [[0, 0, 1.0],
                                                                          [1.0, 0, 0]]},
      "c": {"segment": "body", "point": [0.0, 30.0, 0.0], "directions": [[0, 0, 1.0],
                                                                         [1.0, 0, 0]]}},
     "SliderJoint", 1),
])
def test_supports_map_to_a_joint_allowing_the_same_motion(supports, kind, dof, tmp_path):
    model = _hinge_model(**supports)
    joint = joint_for_supports(model)
    assert joint.kind == kind and joint.dof == dof
    W, _ = allowed_twists(model)
    assert twist_space_equal(joint.twists, W)
    out = export_osim(model, tmp_path / "m.osim", mesh=False)
    assert ET.parse(out.path).getroot().find(f"Model/JointSet/objects/{kind}") is not None
    # without invstat's metadata the joint alone gives supports allowing the same motion
    text = re.sub(r"<invstat>.*?</invstat>", "", out.path.read_text(), flags=re.S)
    bare = tmp_path / "bare.osim"
    bare.write_text(text)
    m, rep = import_osim(bare)
    assert not rep.restored
    assert any("allow" in n and "supports" in n for n in rep.notes)
    # hinge_dict: anterior +y, superior +z; OpenSim axes (anterior, superior, right) are the
    # rows of R, and the import (no metadata) keeps OpenSim's axes: x_imported = R x
    R = np.array([[0, 1.0, 0], [0, 0, 1.0], [1.0, 0, 0]])
    W_imp, _ = allowed_twists(m)
    W_back = np.hstack([W_imp[:, :3] @ R, W_imp[:, 3:] @ R])
    assert twist_space_equal(W_back, W)
    if dof == 1 and kind == "PinJoint":
        for c in ("polynomial", "min_force", "min_max_activation"):
            a, b = invstat.solve(model, c), invstat.solve(m, c)
            assert _max_rel(a.muscle_forces, b.muscle_forces) <= 1e-9, c


def test_two_ball_condyles_give_the_documented_pin():
    m0 = invstat.load_model("default")
    joint = joint_for_supports(m0)
    assert joint.kind == "PinJoint"
    np.testing.assert_array_equal(joint.rotations[0], (-1.0, 0.0, 0.0))  # patient's right
    np.testing.assert_array_equal(joint.centre, [0.0, 31.45, 79.64])
    # the moment arms about the pin are invstat's: G of the statics, about the same axis
    eq = invstat.equilibrium(m0)
    s = eq.numeric(eq.p0)
    f = s.A_F[:3]
    moment_about_origin = s.A_F[3:] * eq.L + np.cross(eq.c0, f.T).T
    arms = joint.twists @ np.vstack([f, moment_about_origin])
    _, axis = eq.hinge(eq.p0)
    np.testing.assert_allclose(axis, joint.rotations[0], atol=1e-15)
    assert arms[0] == pytest.approx(s.G[0] * eq.L, rel=1e-12)


def test_screw_supports_cannot_be_exported():
    # three single-direction supports whose normals make a screw: a rotation about z coupled
    # to a translation along z
    sup = {}
    for i, ang in enumerate(np.radians([0, 120, 240])):
        p = [50 * np.cos(ang), 50 * np.sin(ang), 0.0]
        t = np.array([-np.sin(ang), np.cos(ang), 0.0])
        d = (t + np.array([0, 0, 1.0])) / np.sqrt(2)
        n1 = np.array([np.cos(ang), np.sin(ang), 0.0])
        sup[f"s{i}"] = {"segment": "body", "point": p, "directions": [list(d), list(n1)]}
    model = _hinge_model(**sup)
    with pytest.raises(InputError, match="screw motion"):
        joint_for_supports(model)


# --------------------------------------------------------------------------------------------
# foreign OpenSim files
# --------------------------------------------------------------------------------------------
OSIM3 = """<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="30000">
<Model name="jaw3">
 <gravity>0 -9.8066 0</gravity>
 <BodySet><objects>
  <Body name="ground"><mass>0</mass></Body>
  <Body name="skull"><mass>4</mass>
   <Joint><WeldJoint name="skull_weld"><parent_body>ground</parent_body>
    <location_in_parent>0.01 0.02 0.0</location_in_parent>
    <orientation_in_parent>0 0 0</orientation_in_parent>
    <location>0 0 0</location><orientation>0 0 0</orientation></WeldJoint></Joint></Body>
  <Body name="jaw"><mass>0.2</mass>
   <Joint><CustomJoint name="tmj"><parent_body>skull</parent_body>
    <location_in_parent>0 0.08 0</location_in_parent>
    <orientation_in_parent>0 0 0</orientation_in_parent>
    <location>0 0.08 0</location><orientation>0 0 0</orientation>
    <CoordinateSet><objects><Coordinate name="jaw_open"><default_value>0</default_value>
    </Coordinate></objects></CoordinateSet>
    <SpatialTransform>
     <TransformAxis name="rotation1"><coordinates>jaw_open</coordinates><axis>0 0 1</axis>
      <function><LinearFunction><coefficients>1 0</coefficients></LinearFunction></function>
     </TransformAxis>
     <TransformAxis name="rotation2"><coordinates></coordinates><axis>1 0 0</axis>
      <function><Constant><value>0</value></Constant></function></TransformAxis>
     <TransformAxis name="rotation3"><coordinates></coordinates><axis>0 1 0</axis>
      <function><Constant><value>0</value></Constant></function></TransformAxis>
     <TransformAxis name="translation1"><coordinates>jaw_open</coordinates><axis>1 0 0</axis>
      <function><SimmSpline><x>-0.5 0 0.5 1</x><y>0.01 0 0.003 0.012</y></SimmSpline>
      </function></TransformAxis>
     <TransformAxis name="translation2"><coordinates></coordinates><axis>0 1 0</axis>
      <function><Constant><value>0</value></Constant></function></TransformAxis>
     <TransformAxis name="translation3"><coordinates></coordinates><axis>0 0 1</axis>
      <function><Constant><value>0</value></Constant></function></TransformAxis>
    </SpatialTransform></CustomJoint></Joint></Body>
 </objects></BodySet>
 <ForceSet><objects>
  <Thelen2003Muscle name="masseter_r">
   <GeometryPath><PathPointSet><objects>
    <PathPoint name="o"><location>0.01 0.06 0.05</location><body>skull</body></PathPoint>
    <PathPoint name="via"><location>0.012 0.04 0.05</location><body>skull</body></PathPoint>
    <PathPoint name="i"><location>-0.01 0.02 0.05</location><body>jaw</body></PathPoint>
   </objects></PathPointSet>
   <PathWrapSet><objects><PathWrap><wrap_object>cyl</wrap_object></PathWrap></objects>
   </PathWrapSet></GeometryPath>
   <max_isometric_force>200</max_isometric_force><optimal_fiber_length>0.03
   </optimal_fiber_length></Thelen2003Muscle>
  <Thelen2003Muscle name="masseter_l">
   <GeometryPath><PathPointSet><objects>
    <PathPoint name="o"><location>0.01 0.06 -0.05</location><body>skull</body></PathPoint>
    <ConditionalPathPoint name="c"><location>0.0 0.04 -0.05</location><body>jaw</body>
    </ConditionalPathPoint>
    <PathPoint name="i"><location>-0.01 0.02 -0.05</location><body>jaw</body></PathPoint>
   </objects></PathPointSet></GeometryPath>
   <max_isometric_force>200</max_isometric_force></Thelen2003Muscle>
  <PathActuator name="temporalis">
   <GeometryPath><PathPointSet><objects>
    <PathPoint name="o"><location>0.03 0.12 0.04</location><body>skull</body></PathPoint>
    <PathPoint name="i"><location>0.02 0.07 0.04</location><body>jaw</body></PathPoint>
   </objects></PathPointSet></GeometryPath>
   <optimal_force>150</optimal_force></PathActuator>
  <CoordinateActuator name="jaw_torque"><coordinate>jaw_open</coordinate></CoordinateActuator>
  <PrescribedForce name="bite"><body>jaw</body><pointIsGlobal>false</pointIsGlobal>
   <forceIsGlobal>true</forceIsGlobal>
   <FunctionSet name="forceFunctions"><objects><Constant><value>0</value></Constant>
    <Constant><value>-100</value></Constant><Constant><value>0</value></Constant></objects>
   </FunctionSet>
   <FunctionSet name="pointFunctions"><objects><Constant><value>0.05</value></Constant>
    <Constant><value>0.0</value></Constant><Constant><value>0.02</value></Constant></objects>
   </FunctionSet></PrescribedForce>
 </objects></ForceSet>
</Model></OpenSimDocument>
"""


def test_opensim3_file_with_via_points_wrapping_and_a_coupled_joint(tmp_path):
    f = tmp_path / "jaw3.osim"
    f.write_text(OSIM3)
    with pytest.warns(InvstatWarning) as rec:
        m, rep = import_osim(f)
    text = " ".join(str(w.message) for w in rec)
    assert rep.version == 30000 and rep.mandible == "jaw" and rep.joints == ("tmj",)
    for element in ("<PathPoint name='via'>", "<PathWrap>", "<ConditionalPathPoint name='c'>",
                    "<CoordinateActuator name='jaw_torque'>"):
        assert element in text
    assert len(rep.dropped) == 4
    assert set(m.muscles) == {"masseter_r", "masseter_l", "temporalis"}
    # straight lines from the first to the last path point, skull offset applied, mm
    np.testing.assert_allclose(m.muscles["masseter_r"].origin, [20.0, 80.0, 50.0], atol=1e-12)
    np.testing.assert_allclose(m.muscles["masseter_r"].insertion, [0.0, 40.0, 50.0],
                               atol=1e-12)
    assert m.muscles["masseter_r"].length == pytest.approx(30.0)
    assert m.muscles["temporalis"].fmax == pytest.approx(150.0, rel=1e-15)
    ld = m.loads["bite"]
    assert ld.magnitude == pytest.approx(100.0)
    np.testing.assert_allclose(ld.point, [60.0, 20.0, 20.0], atol=1e-12)
    # the coupled joint: rotation about z through (10, 100, 0) mm plus x-translation at the
    # spline's slope, i.e. a rotation about a parallel axis shifted along y
    b, _, _ = spline([-0.5, 0, 0.5, 1], [0.01, 0, 0.003, 0.012])
    slope_mm = b[1] * 1000.0
    (W, _) = allowed_twists(m)
    assert W.shape[0] == 1
    v, w = W[0, :3], W[0, 3:]
    w_n = w / np.linalg.norm(w)
    np.testing.assert_allclose(np.abs(w_n), [0, 0, 1.0], atol=1e-12)
    centre = np.array([10.0, 100.0, 0.0])
    expected_v = -np.cross(w, centre) + np.array([slope_mm, 0, 0]) * (w @ [0, 0, 1.0])
    np.testing.assert_allclose(v, expected_v, atol=1e-9 * np.linalg.norm(v))
    assert any("stiffness" in t for t in rep.to_add)
    assert any("segments" in t for t in rep.to_add)
    assert invstat.solve(m, "polynomial").status == "optimal"


def test_spline_reproduces_a_quadratic():
    # the Forsythe-Malcolm-Moler end conditions are exact for cubics through the end knots
    x, y = [0.0, 1.0, 2.0, 4.0], [0.0, 1.0, 4.0, 16.0]  # y = x^2: a cubic spline fits exactly
    el = ET.fromstring("<SimmSpline><x>0 1 2 4</x><y>0 1 4 16</y></SimmSpline>")
    for u in (0.0, 0.3, 1.0, 1.7, 3.2, 4.0):
        val, der = evaluate(el, u)
        assert val == pytest.approx(u * u, abs=1e-12) and der == pytest.approx(2 * u, abs=1e-12)
    assert spline(x, y)[0][0] == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------------------------
# bad input: exit 2 with a message naming the element
# --------------------------------------------------------------------------------------------
def _default_text(tmp_path) -> str:
    return osim_text("default")[0]


@pytest.mark.parametrize("edit, message", [
    (lambda t: "this is not < xml", r"not an XML file"),
    (lambda t: "<?xml version='1.0'?><Skeleton><bone/></Skeleton>",
     r"<Skeleton>: not an OpenSim model"),
    (lambda t: t.replace('<Body name="mandible">', '<Body name="skull_part">'),
     r"<BodySet>: no mandible body: none of the bodies \(skull_part\)"),
    (lambda t: re.sub(r'(<Millard2012EquilibriumMuscle name="deep_masseter_left">.*?)'
                      r'<PathPoint name="deep_masseter_left-insertion">.*?</PathPoint>',
                      r"\1", t, count=1, flags=re.S),
     r"<Millard2012EquilibriumMuscle name='deep_masseter_left'>: its path has 1 point"),
    (lambda t: t.replace("<PinJoint", "<EllipsoidJoint").replace("</PinJoint>",
                                                                  "</EllipsoidJoint>"),
     r"<EllipsoidJoint name='tmj'>: cannot evaluate the joint type EllipsoidJoint"),
])
def test_bad_osim_input_exits_2_naming_the_element(edit, message, tmp_path, capsys):
    f = tmp_path / "bad.osim"
    f.write_text(edit(_default_text(tmp_path)))
    with pytest.raises(ModelFileError, match=message):
        import_osim(f)
    code = main(["import", str(f), "--out", str(tmp_path / "out.toml")])
    cap = capsys.readouterr()
    assert code == 2 and cap.out == ""
    assert re.search(message, cap.err) and cap.err.startswith("invstat: error:")
    assert not (tmp_path / "out.toml").exists()


def test_named_mandible_and_missing_name(tmp_path):
    text = _default_text(tmp_path).replace('"mandible"', '"lower_jaw_bone"').replace(
        "/mandible<", "/lower_jaw_bone<")
    f = tmp_path / "named.osim"
    f.write_text(text)
    m, rep = import_osim(f)  # contains "jaw": found
    assert rep.mandible == "lower_jaw_bone" and len(m.muscles) == 12
    with pytest.raises(ModelFileError, match=r"no body named 'nope'; the bodies are "
                                             r"lower_jaw_bone"):
        import_osim(f, mandible="nope")


def test_export_errors(tmp_path, capsys):
    data = invstat.load_model("default").to_dict()
    data["muscles"]["bad name"] = copy.deepcopy(data["muscles"]["deep_masseter_left"])
    with pytest.raises(InputError, match=r"\[muscles\]: invalid name 'bad name'"):
        invstat.model_from_dict(data)  # the loader refuses it (docs/model-format.md, Names)
    # a Model built by hand skips the loader: the writer still says what OpenSim cannot take
    m = invstat.load_model("default")
    muscles = dict(m.muscles)
    muscles["bad name"] = dataclasses.replace(muscles.pop("deep_masseter_left"), name="bad name")
    with pytest.raises(InputError, match=r"\[muscles.bad name\]: OpenSim names cannot contain"):
        osim_text(m.replace(muscles=muscles))
    with pytest.raises(OptionError, match="unknown actuator 'Hill'; choose one of"):
        osim_text("default", actuator="Hill")
    code = main(["export", "default", "--plan", "nokey=1", "--out", str(tmp_path / "x.osim")])
    assert code == 2 and "unknown plan key 'nokey'" in capsys.readouterr().err
    assert not (tmp_path / "x.osim").exists()


def test_cli_export_then_import(tmp_path, capsys):
    osim = tmp_path / "jaw.osim"
    assert main(["export", "default", "--plan", "dtr=3", "--out", str(osim)]) == 0
    out = capsys.readouterr().out
    assert "joint PinJoint (jaw_rotation)" in out and "jaw_mandible.stl" in out
    toml = tmp_path / "jaw.toml"
    assert main(["import", str(osim), "--out", str(toml)]) == 0
    out = capsys.readouterr().out
    assert "segments and directions restored" in out
    m = invstat.load_model(toml)
    a = invstat.solve("default", "spring", plan={"dtr": 3.0}).muscle_forces
    assert _max_rel(a, invstat.solve(m, "spring").muscle_forces) <= 1e-9
    assert Path(toml).read_text().startswith("# Imported by invstat from an OpenSim model.")
