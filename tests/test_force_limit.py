"""Every result whose force exceeds max_stress * pcsa says so."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import invstat
from invstat import tolerances as tol
from invstat.result import force_limit_warnings


def _over(res):
    return [w for w in res.warnings if w.startswith("force above its maximum")]


def test_min_joint_reaction_219_percent_is_warned():
    res = invstat.solve("default", "min_joint_reaction")
    assert res.status == "optimal"
    m = invstat.load_model("default")
    ratio = res.muscle_forces["superficial_masseter_right"] / \
        m.muscles["superficial_masseter_right"].fmax
    assert ratio == pytest.approx(2.188, abs=0.005)  # the 219 %
    (w,) = _over(res)
    assert "superficial_masseter_right 219 % (416.6 N > 190.4 N)" in w
    assert "-o upper_bounds=true" in w
    # every muscle above its maximum is named, no other
    over = {n for n, f in res.muscle_forces.items()
            if f > (1 + tol.FORCE_LIMIT_RTOL) * m.muscles[n].fmax}
    assert over == {"superficial_masseter_right", "posterior_temporalis_right",
                    "superficial_masseter_left", "posterior_temporalis_left"}
    assert all(f"{n} " in w for n in over)
    bounded = invstat.solve("default", "min_joint_reaction", options={"upper_bounds": True})
    assert bounded.status == "optimal" and _over(bounded) == []


def test_cli_table_json_and_stderr():
    base = [sys.executable, "-m", "invstat", "solve", "-c", "min_joint_reaction"]
    js = subprocess.run([*base, "--json"], capture_output=True, text=True, timeout=300)
    assert js.returncode == 0
    warnings = json.loads(js.stdout)["warnings"]
    assert any("superficial_masseter_right 219 %" in w for w in warnings)
    assert "invstat: warning: force above its maximum" in js.stderr
    table = subprocess.run(base, capture_output=True, text=True, timeout=300)
    assert "warning: force above its maximum" in table.stdout
    assert "superficial_masseter_right 219 %" in table.stderr


@pytest.mark.parametrize("finite", [False, True])
def test_spring_is_warned_too(finite):
    d = invstat.load_model("default").to_dict()
    d["muscles"]["superficial_masseter_right"]["pcsa"] = 1.0  # Fmax 40 N < 137 N
    res = invstat.solve(invstat.model_from_dict(d), "spring", options={"finite": finite})
    (w,) = _over(res)
    assert w.startswith("force above its maximum max_stress * pcsa: superficial_masseter_right")


def test_tolerance_and_nonfinite():
    names = ("a", "b", "c")
    fmax = np.array([100.0, 100.0, 100.0])
    assert force_limit_warnings(names, [100.0 * (1 + 1e-7), 50.0, np.nan], fmax) == []
    (w,) = force_limit_warnings(names, [150.0, 100.1, -5.0], fmax)
    assert "a 150 % (150.0 N > 100.0 N), b 100 % (100.1 N > 100.0 N)" in w
    assert "c " not in w
