"""Per-entity plausibility of a model as a human jaw in mm."""

from __future__ import annotations

import copy
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import invstat
from invstat import ModelFileError
from invstat.model.plausibility import RANGES, plausibility_problems

DEFAULT = invstat.load_model("default").to_dict()
MUSCLES = list(DEFAULT["muscles"])

#: Jaw-opening and lateral pterygoid muscles of the ArtiSynth dynjaw model (Hannam et al. 2008;
#: points in mm, left side; PCSA = Fmax / 40 N/cm^2 where ArtiSynth gives Fmax, else the
#: literature values of van Eijden et al. 1997 quoted in docs/model-format.md).
OPENERS = {
    "superior_lateral_pterygoid_left": ([48.228, 30.935, 79.786], [44.13, 12.79, 89.748], 0.72),
    "inferior_lateral_pterygoid_left": ([48.595, 30.883, 77.556], [23.216, 10.927, 79.843],
                                        1.67),
    "anterior_digastric_left": ([7.734, -34.889, 11.656], [14.73, 4.476, 8.067], 1.0),
    "posterior_digastric_left": ([14.694, 4.43, 8.414], [51.389, 50.802, 72.159], 1.0),
    "geniohyoid_left": ([1.995, -33.161, 14.742], [0.993, 1.688, 7.12], 0.8),
    "anterior_mylohyoid_left": ([1.133, -0.908, 5.959], [21.621, -18.45, 17.434], 3.0),
    "posterior_mylohyoid_left": ([8.253, 0.331, 5.946], [27.981, 1.07, 32.356], 1.0),
}


def _with_slip(name: str, slip: str) -> dict:
    d = copy.deepcopy(DEFAULT)
    m = d["muscles"][name]
    if slip in ("metres", "cm", "micrometres"):
        f = {"metres": 1e-3, "cm": 0.1, "micrometres": 1e3}[slip]
        m["origin"] = [v * f for v in m["origin"]]
        m["insertion"] = [v * f for v in m["insertion"]]
    elif slip == "pcsa_mm2":
        m["pcsa"] *= 100.0
    elif slip == "pcsa_m2":
        m["pcsa"] *= 1e-4
    elif slip == "stiffness_N_per_m":
        m["stiffness"] *= 1000.0
    elif slip == "max_stress_MPa":
        m["max_stress"] /= 100.0
    elif slip == "max_stress_Pa":
        m["max_stress"] *= 1e4
    return d


def test_one_muscle_in_metres_is_refused_naming_it():
    d = _with_slip("superficial_masseter_right", "metres")
    with pytest.raises(ModelFileError, match=r"\[muscles\.superficial_masseter_right\] key "
                       r"'insertion': line length .* is 0\.0492 mm, outside the plausible range "
                       r"10-200 mm .* looks like metres \(x1000 gives 49\.2 mm\)") as ei:
        invstat.model_from_dict(d, file="smw.toml")
    assert "[checks] plausibility = false" in str(ei.value)
    assert ei.value.table == "muscles.superficial_masseter_right"


def test_one_muscle_in_metres_cli_exit_2(tmp_path):
    import tomli_w

    f = tmp_path / "smw.toml"
    f.write_text(tomli_w.dumps(_with_slip("superficial_masseter_right", "metres")))
    proc = subprocess.run([sys.executable, "-m", "invstat", "solve", str(f)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and proc.stdout == ""
    assert "superficial_masseter_right" in proc.stderr and "metres" in proc.stderr


@given(name=st.sampled_from(MUSCLES),
       slip=st.sampled_from(["metres", "cm", "micrometres", "pcsa_mm2", "pcsa_m2",
                             "stiffness_N_per_m", "max_stress_MPa", "max_stress_Pa"]))
def test_any_single_unit_slip_is_refused_naming_the_muscle(name, slip):
    with pytest.raises(ModelFileError) as ei:
        invstat.model_from_dict(_with_slip(name, slip))
    assert ei.value.table == f"muscles.{name}"
    unit = {"metres": "metres", "cm": "centimetres", "micrometres": "micrometres",
            "pcsa_mm2": "mm^2", "pcsa_m2": "m^2", "stiffness_N_per_m": "N/m",
            "max_stress_MPa": "MPa", "max_stress_Pa": "Pa"}[slip]
    assert f"looks like {unit}" in str(ei.value) or slip == "micrometres"


@pytest.mark.parametrize(("table", "edit", "pattern"), [
    ("loads", lambda d: d["loads"]["bite_right_first_molar"].update(magnitude=439289.0),
     r"\[loads\.bite_right_first_molar\] key 'magnitude': magnitude is 4\.39e\+05 N.*mN"),
    ("loads", lambda d: d["loads"]["bite_right_first_molar"].update(
        point=[-24800.0, -20400.0, 47000.0]),
     r"\[loads\.bite_right_first_molar\] key 'point': distance from the nearest support"),
    ("segments", lambda d: d["segments"]["distal"].update(pivot=[0.0, -2040.0, 4700.0]),
     r"\[segments\.distal\] key 'pivot'"),
    ("muscles", lambda d: d["muscles"]["deep_masseter_left"].update(length=3.106),
     r"\[muscles\.deep_masseter_left\] key 'length': belly length is 3\.11 mm.*centimetres"),
])
def test_other_entities_are_named(table, edit, pattern):
    d = copy.deepcopy(DEFAULT)
    edit(d)
    with pytest.raises(ModelFileError, match=pattern):
        invstat.model_from_dict(d)


def test_every_bundled_model_is_plausible():
    for name in invstat.model.BUNDLED_MODELS:
        m = invstat.load_model(name)
        assert m.plausibility_checked and plausibility_problems(m) == []


def _scaled_about_condyles(d: dict, f: float) -> dict:
    d = copy.deepcopy(d)
    c = np.mean([s["point"] for s in d["supports"].values()], axis=0)

    def sc(v):
        return (c + f * (np.asarray(v) - c)).tolist()

    for s in d["supports"].values():
        s["point"] = sc(s["point"])
    for m in d["muscles"].values():
        m["origin"], m["insertion"] = sc(m["origin"]), sc(m["insertion"])
    for ld in d["loads"].values():
        ld["point"] = sc(ld["point"])
    for s in d["segments"].values():
        if "pivot" in s:
            s["pivot"] = sc(s["pivot"])
    return d


@pytest.mark.parametrize("factor", [0.8, 1.15, 1.3])
def test_real_human_variation_is_accepted(factor):
    """Smaller and larger mandibles, with the opening muscles and lateral pterygoids added."""
    d = copy.deepcopy(DEFAULT)
    for name, (ins, org, pcsa) in OPENERS.items():
        d["muscles"][name] = {"segment": "distal", "origin": org, "insertion": ins,
                              "pcsa": pcsa, "stiffness": 2.0}
    d["loads"]["bite_right_first_molar"]["magnitude"] = 1200.0  # a strong bite
    m = invstat.model_from_dict(_scaled_about_condyles(d, factor))
    assert plausibility_problems(m) == []
    longest = max(mu.line_length for mu in m.muscles.values())
    assert longest < RANGES["line_length"].high


def test_switch_turns_the_checks_off_and_round_trips(tmp_path):
    d = _with_slip("superficial_masseter_right", "metres")
    d["checks"] = {"plausibility": False}
    m = invstat.model_from_dict(d)
    assert not m.plausibility_checked
    text = m.to_toml()
    assert "[checks]\nplausibility = false" in text
    path = m.save(tmp_path / "scaled.toml")
    assert invstat.load_model(path) == invstat.model_from_toml(text, file=str(path))
    assert not invstat.load_model(path).plausibility_checked
    # the parameters path (with_parameters) keeps the switch
    assert not m.with_parameters({"muscles.superficial_masseter_right.pcsa": 5.0}) \
        .plausibility_checked


@pytest.mark.parametrize(("checks", "pattern"), [
    ({"plausibility": "no"}, r"\[checks\] key 'plausibility': expected true or false"),
    ({"plausability": False}, r"\[checks\] key 'plausability': unknown key"),
])
def test_bad_checks_table(checks, pattern):
    d = copy.deepcopy(DEFAULT)
    d["checks"] = checks
    with pytest.raises(ModelFileError, match=pattern):
        invstat.model_from_dict(d)


@pytest.mark.parametrize(("table", "name", "key"), [
    ("muscles", "superficial_masseter_right", "insertion"),
    ("muscles", "medial_pterygoid_left", "origin"),
    ("supports", "condyle_right", "point"),
    ("loads", "bite_right_first_molar", "point"),
    ("segments", "proximal_left", "pivot"),
])
def test_one_point_in_metres_is_refused(table, name, key):
    """One point in metres: the muscle's line stays long, so the position gives it away."""
    d = copy.deepcopy(DEFAULT)
    d[table][name][key] = [v / 1000 for v in d[table][name][key]]
    with pytest.raises(ModelFileError, match=rf"\[{table}\.{name}\] key '{key}': .*looks like "
                       r"metres \(x1000 gives"):
        invstat.model_from_dict(d)


def test_points_near_the_origin_are_fine_when_they_are_real():
    d = copy.deepcopy(DEFAULT)
    d["loads"]["bite_right_first_molar"]["point"] = [0.3, 0.2, 0.1]  # x1000: far outside
    d["segments"]["distal"]["pivot"] = [0.0, 0.0, 0.0]  # exactly the origin
    assert plausibility_problems(invstat.model_from_dict(d)) == []
