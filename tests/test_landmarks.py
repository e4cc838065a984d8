"""The [landmarks] table, the vocabulary, the CSV format, `invstat landmarks`, landmarks under
a plan."""

from __future__ import annotations

import numpy as np
import pytest
from problems import hinge_dict, vertical_muscle

import invstat
from invstat.cli.app import main
from invstat.errors import ModelFileError
from invstat.model.landmarks import (
    LANDMARKS,
    MIDLINE_LANDMARKS,
    format_landmarks_csv,
    read_landmarks_csv,
)
from invstat.statics.segments import landmark_segments, transform_landmarks

REQUIRED = ("condylion_right", "condylion_left", "condyle_centre_right", "condyle_centre_left",
            "coronoid_right", "coronoid_left", "gonion_right", "gonion_left", "pogonion",
            "menton", "infradentale", "first_molar_right", "first_molar_left")


def test_vocabulary_has_every_required_name_with_a_description():
    assert set(REQUIRED) <= set(LANDMARKS)
    assert all(isinstance(d, str) and len(d) > 10 for d in LANDMARKS.values())
    assert set(MIDLINE_LANDMARKS) <= set(LANDMARKS)


@pytest.mark.parametrize("name", ["default", "pachnicz2021", "dynjaw"])
def test_bundled_models_carry_the_landmarks(name):
    m = invstat.load_model(name)
    assert tuple(m.landmarks) == REQUIRED
    lm = {k: np.asarray(v) for k, v in m.landmarks.items()}
    # stored with the model's own points
    np.testing.assert_array_equal(lm["condyle_centre_right"], m.supports["condyle_right"].point)
    np.testing.assert_array_equal(lm["first_molar_right"],
                                  m.loads["bite_right_first_molar"].point)
    np.testing.assert_allclose(lm["condylion_left"], [51.778, 31.45, 83.637])
    np.testing.assert_allclose(lm["infradentale"], [0.0, -47.96, 41.76])
    for n in MIDLINE_LANDMARKS:
        assert lm[n][0] == 0.0
    for base in ("condylion", "coronoid", "gonion", "first_molar"):
        np.testing.assert_array_equal(lm[f"{base}_right"] * [-1, 1, 1], lm[f"{base}_left"])
    # anatomy: the condylion 4 mm above the centre, the coronoid tip in front of the condyle,
    # the gonion low and behind, menton the lowest and pogonion in front of it
    assert lm["condylion_left"][2] - lm["condyle_centre_left"][2] == pytest.approx(4.0, abs=0.01)
    assert lm["coronoid_left"][1] < lm["condyle_centre_left"][1] - 25
    assert lm["gonion_left"][2] < 30 and lm["gonion_left"][1] > 20
    assert lm["menton"][2] == min(p[2] for p in lm.values())
    assert lm["pogonion"][1] < lm["menton"][1]


def test_landmarks_are_read_only_and_round_trip():
    m = invstat.load_model("default")
    with pytest.raises(TypeError):
        m.landmarks["x"] = (0.0, 0.0, 0.0)  # type: ignore[index]
    back = invstat.model_from_toml(m.to_toml())
    assert back == m and dict(back.landmarks) == dict(m.landmarks)
    assert "landmarks" not in "".join(m.parameters())  # not model parameters
    changed = m.with_parameters({"muscles.deep_masseter_left.pcsa": 2.5})
    assert dict(changed.landmarks) == dict(m.landmarks)


@pytest.mark.parametrize(("table", "match"), [
    ({"pogonion": [1.0, 2.0]}, r"\[landmarks\] key 'pogonion': expected a list of 3 finite "
                               r"numbers, got a list of length 2"),
    ({"pogonion": [1.0, 2.0, float("nan")]}, r"key 'pogonion': .*non-finite"),
    ({"pogonion": "chin"}, r"key 'pogonion': expected a list of 3 finite numbers, got a string"),
    ({"chin.tip": [0.0, 0.0, 0.0]}, r"invalid name 'chin.tip'"),
])
def test_bad_landmarks_table_names_table_and_key(table, match):
    data = hinge_dict([vertical_muscle(30.0, name="m")])
    data["landmarks"] = table
    with pytest.raises(ModelFileError, match=match):
        invstat.model_from_dict(data, file="bad.toml")
    data["landmarks"] = 3
    with pytest.raises(ModelFileError, match=r"key 'landmarks': expected a table"):
        invstat.model_from_dict(data, file="bad.toml")


def test_csv_round_trip_scale_and_errors(tmp_path):
    lm = {"pogonion": (0.0, -44.071, 16.102), "menton": (0.0, -39.93, 7.267)}
    text = format_landmarks_csv(lm)
    assert text.splitlines()[0] == "name,x,y,z"
    p = tmp_path / "lm.csv"
    p.write_text("# from Slicer\n" + text)
    assert read_landmarks_csv(p) == lm
    cm = read_landmarks_csv(p, scale=10.0)
    assert cm["menton"] == pytest.approx((0.0, -399.3, 72.67))
    for bad, match in [("x,y,z\n", "header row 'name,x,y,z'"),
                       ("name,x,y,z\n", "no landmark rows"),
                       ("name,x,y,z\na,1,2,zz\n", r"line 2: the coordinates of 'a' are not"),
                       ("name,x,y,z\na,1,2,3\na,1,2,3\n", r"line 3: landmark 'a' is given"),
                       ("name,x,y,z\na,1,2,inf\n", "not finite")]:
        p.write_text(bad)
        with pytest.raises(ModelFileError, match=match):
            read_landmarks_csv(p)
    with pytest.raises(ModelFileError, match="cannot read the landmarks file"):
        read_landmarks_csv(tmp_path / "none.csv")


def test_cli_landmarks_prints_csv(capsys):
    assert main(["landmarks", "default"]) == 0
    out = capsys.readouterr().out
    got = read_landmarks_csv("<stdout>", text=out)
    assert got == dict(invstat.load_model("default").landmarks)
    assert main(["landmarks", "nope"]) == 2


def test_cli_landmarks_without_table_is_an_error(tmp_path, capsys):
    model = invstat.model_from_dict(hinge_dict([vertical_muscle(30.0, name="m")]))
    model.save(tmp_path / "m.toml")
    assert main(["landmarks", str(tmp_path / "m.toml")]) == 2
    assert "has no [landmarks] table" in capsys.readouterr().err


def test_landmarks_move_with_their_segment_under_a_plan(capsys):
    m = invstat.load_model("default")
    segs = landmark_segments(m)
    assert segs["pogonion"] == segs["menton"] == segs["infradentale"] == "distal"
    assert segs["first_molar_right"] == "distal"
    for side in ("right", "left"):
        for base in ("condylion", "condyle_centre", "coronoid"):
            assert segs[f"{base}_{side}"] == f"proximal_{side}"
        assert segs[f"gonion_{side}"] == "distal"  # the angle goes with the tooth-bearing part
    moved = transform_landmarks(m, {"dtr": 5.0})
    A = np.asarray(m.frame.anterior)
    np.testing.assert_allclose(moved["pogonion"] - m.landmarks["pogonion"], 5.0 * A, atol=1e-12)
    np.testing.assert_array_equal(moved["condylion_left"], m.landmarks["condylion_left"])
    assert main(["landmarks", "default", "--plan", "dtr=5"]) == 0
    out = read_landmarks_csv("<stdout>", text=capsys.readouterr().out)
    np.testing.assert_allclose(out["pogonion"], moved["pogonion"], atol=1e-9)


def test_landmark_segment_rules_for_other_models():
    one = hinge_dict([vertical_muscle(30.0, name="m")])
    one["landmarks"] = {"tip": [0.0, 60.0, 0.0]}
    assert landmark_segments(invstat.model_from_dict(one)) == {"tip": "body"}
    two = hinge_dict([vertical_muscle(30.0, name="m")])
    two["segments"]["front"] = {}
    two["loads"]["bite"]["segment"] = "front"
    two["landmarks"] = {"near_bite": [0.0, 58.0, 0.0], "near_joint": [49.0, 0.0, 0.0]}
    got = landmark_segments(invstat.model_from_dict(two))
    assert got == {"near_bite": "front", "near_joint": "body"}  # the nearest model point's
