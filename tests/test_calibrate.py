"""Calibration (the paper's Steps I and II) against the worked numbers and Table 1."""

from __future__ import annotations

import numpy as np
import pytest
from problems import TABLE1, WORKED_BITE_N, WORKED_ROTATION_DEG, WORKED_STIFFNESS, several_model

import invstat
from invstat.errors import ModelFileError, OptionError


@pytest.fixture(scope="module")
def cal():
    return invstat.calibrate("dynjaw", "table1", reference="superficial_masseter_right",
                             reference_stiffness=11.0)


def test_step1_bite_force_and_rotation(cal):
    assert cal.bite_force == pytest.approx(WORKED_BITE_N, abs=0.05)
    assert cal.rotation_deg == pytest.approx(WORKED_ROTATION_DEG, abs=0.05)
    assert cal.load == "bite_right_first_molar"


def test_stiffness_matches_the_worked_numbers(cal):
    for base, (right, left) in WORKED_STIFFNESS.items():
        assert cal.stiffness[f"{base}_right"] == pytest.approx(right, abs=0.005)
        assert cal.stiffness[f"{base}_left"] == pytest.approx(left, abs=0.005)
    assert cal.stiffness["superficial_masseter_right"] == 11.0


def test_calibrated_model_reproduces_table1(cal):
    res = invstat.solve(cal.model)
    for base, (w, b) in TABLE1.items():
        assert res.muscle_forces[f"{base}_right"] == pytest.approx(w, abs=0.01)
        assert res.muscle_forces[f"{base}_left"] == pytest.approx(b, abs=0.01)
    assert cal.check_max_error_N < 1e-9


def test_symmetric_geometry_gives_equal_elongations_on_both_sides(cal):
    # F/c = m theta and the bundled geometry is mirror-symmetric: the paper's Tables 1-2 pattern
    for base in TABLE1:
        assert cal.elongation_mm[f"{base}_right"] == pytest.approx(
            cal.elongation_mm[f"{base}_left"], rel=1e-9)
    e = np.array(list(cal.elongation_mm.values()))
    assert 5.0 < e.min() and e.max() < 13.0  # ~ the paper's 5-12 mm (ours: 5.4-12.5 mm)


def test_bundled_pachnicz2021_equals_a_fresh_calibration(cal):
    m = invstat.load_model("pachnicz2021")
    for name, c in cal.stiffness.items():
        assert m.muscles[name].stiffness == pytest.approx(c, rel=1e-12)
    assert m.loads["bite_right_first_molar"].magnitude == pytest.approx(cal.bite_force,
                                                                         rel=1e-12)


def test_table2_layout(cal):
    rows = {r["muscle"]: r for r in cal.table()}
    assert rows["medial_pterygoid"]["working_N_per_mm"] == pytest.approx(20.84, abs=0.005)
    assert rows["medial_pterygoid"]["balancing_N_per_mm"] == pytest.approx(14.89, abs=0.005)


def test_youngs_modulus_reference():
    m = invstat.load_model("dynjaw")
    ref = m.muscles["superficial_masseter_right"]
    E = 0.5  # MPa
    cal = invstat.calibrate(m, "table1", youngs_modulus=E)
    assert cal.reference_stiffness == pytest.approx(E * 100 * ref.pcsa / ref.belly_length)
    # the ratios do not depend on the reference value
    base = invstat.calibrate(m, "table1", reference_stiffness=11.0)
    k = cal.reference_stiffness / 11.0
    for n in m.muscles:
        assert cal.stiffness[n] == pytest.approx(k * base.stiffness[n], rel=1e-10)


def test_calibration_on_a_hinge_is_exact():
    model = several_model()
    targets = {"a": 50.0, "b": 20.0, "c": 80.0, "d": 10.0}
    cal = invstat.calibrate(model, targets, reference="a", reference_stiffness=5.0)
    res = invstat.solve(cal.model)
    np.testing.assert_allclose(res.x, list(targets.values()), rtol=1e-10)


def test_full_name_csv_and_errors(tmp_path):
    model = several_model()
    good = tmp_path / "t.csv"
    good.write_text("# comment\nmuscle,force_N\na,50\nb,20\nc,80\nd,10\n")
    assert invstat.calibrate(model, good, reference_stiffness=5.0).targets["c"] == 80.0
    bad = tmp_path / "bad.csv"
    bad.write_text("muscle,force_N\na,50\nb,20\nc,80\n")
    with pytest.raises(ModelFileError, match=r"bad\.csv: no target force for d"):
        invstat.calibrate(model, bad)
    bad.write_text("muscle,force_N\na,50\nb,20\nc,80\nzz,1\n")
    with pytest.raises(ModelFileError, match="unknown muscle 'zz'"):
        invstat.calibrate(model, bad)
    bad.write_text("muscle,force_N\na,fifty\nb,20\nc,80\nd,1\n")
    with pytest.raises(ModelFileError, match="not a number"):
        invstat.calibrate(model, bad)
    with pytest.raises(OptionError, match="not both"):
        invstat.calibrate(model, good, reference_stiffness=1.0, youngs_modulus=1.0)
    with pytest.raises(OptionError, match="unknown reference muscle"):
        invstat.calibrate(model, good, reference="zz")
