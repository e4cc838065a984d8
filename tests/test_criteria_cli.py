"""Registration of every criterion file, `invstat criteria`, `--option`, `invstat compare`,
and the custom-criterion example."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import invstat
from invstat.cli.app import main

ROOT = Path(__file__).resolve().parents[1]
REQUIRED = ["spring", "min_force", "min_force_squared", "min_stress_cubed", "polynomial",
            "min_max_activation", "min_energy", "min_joint_reaction", "weighted"]


def test_every_criterion_file_is_registered_and_discoverable():
    files = sorted(p.stem for p in (ROOT / "criteria").glob("*.py") if p.stem != "__init__")
    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"][
        "invstat.criteria"]
    modules = {v.split(":")[0].rsplit(".", 1)[-1]: k for k, v in eps.items()}
    assert sorted(modules) == files  # one entry point per file, no file left out
    assert all(v.startswith("invstat.criteria.") for v in eps.values())
    installed = {ep.name: ep.value for ep in entry_points(group="invstat.criteria")}
    for name, value in eps.items():
        assert installed.get(name) == value, f"{name}: reinstall (pip install -e .)"
        cls = invstat.get_criterion(name)
        assert cls.name == name and cls.description
        assert Path(sys.modules[cls.__module__].__file__).resolve().parent == ROOT / "criteria"
    assert set(REQUIRED) <= set(invstat.available_criteria())


def test_invstat_criteria_lists_descriptions(capsys):
    assert main(["criteria", "--options"]) == 0
    out = capsys.readouterr().out
    for name in REQUIRED:
        assert name in out
        assert invstat.get_criterion(name).description[:30] in " ".join(out.split())
    assert "upper_bounds" in out and "friction" in out and "tie_break" in out


def test_solve_with_options_json(capsys):
    assert main(["solve", "default", "-c", "polynomial", "-o", "p=3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert list(data)[:5] == ["criterion", "status", "muscle_forces", "support_reactions",
                              "loads"]
    api = invstat.solve("default", "polynomial", options={"p": 3})
    np.testing.assert_allclose(list(data["muscle_forces"].values()), api.x, rtol=1e-12)
    assert data["solver"] == "dual_newton"  # the compiled solver of separable criteria


def test_solve_table_option(capsys):
    code = main(["solve", "default", "-c", "min_force_squared", "-o",
                 "friction={condyle_right = 0.2, condyle_left = 0.3}", "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    api = invstat.solve("default", "min_force_squared",
                        options={"friction": {"condyle_right": 0.2, "condyle_left": 0.3}})
    np.testing.assert_allclose(list(data["muscle_forces"].values()), api.x, rtol=1e-9)


@pytest.mark.parametrize("args, match", [
    (["-c", "min_force", "-o", "q=1"], "criterion 'min_force' has no option 'q'"),
    (["-c", "polynomial", "-o", "p=0.5"], "option 'p' must be a number >= 1, got 0.5"),
    (["-c", "min_force", "-o", "upper_bounds=yes"], "option 'upper_bounds' must be true or"),
])
def test_solve_bad_options_exit_2(capsys, args, match):
    assert main(["solve", "default", *args]) == 2
    assert match in capsys.readouterr().err


def test_compare_writes_table_csv_png(capsys, tmp_path):
    crit = ["spring", "min_force", "min_force_squared", "polynomial"]
    code = main(["compare", "default", "--criteria", ",".join(crit), "--out", str(tmp_path),
                 "-o", "polynomial.p=3", "-o", "upper_bounds=true"])
    out = capsys.readouterr().out
    assert code == 0
    for c in crit:
        assert c in out
    assert "superficial_masseter_right" in out and "non-unique" in out
    df = pd.read_csv(tmp_path / "compare.csv", index_col="muscle")
    assert list(df.columns) == crit
    model = invstat.load_model("default")
    assert list(df.index) == list(model.muscles)
    ref = invstat.solve("default", "polynomial", options={"p": 3, "upper_bounds": True})
    np.testing.assert_allclose(df["polynomial"], ref.x, rtol=1e-6)
    np.testing.assert_allclose(df["spring"], invstat.solve("default").x, rtol=1e-6)
    png = (tmp_path / "compare.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_compare_reports_infeasible(tmp_path):
    cmp = invstat.compare("default", ["spring", "min_force"],
                          params={"loads.bite_right_first_molar.magnitude": 5000.0},
                          options={"upper_bounds": True})
    assert cmp.results["min_force"].status == "infeasible"
    assert cmp.forces["min_force"].isna().all() and cmp.forces["spring"].notna().all()
    cmp.plot(tmp_path / "x.png")  # NaN columns plot as empty bars
    assert (tmp_path / "x.png").stat().st_size > 0


def test_compare_option_routing_errors():
    with pytest.raises(invstat.OptionError, match="no compared criterion has an option 'q'"):
        invstat.compare("default", ["spring", "min_force"], options={"q": 1})
    with pytest.raises(invstat.OptionError, match="criterion 'polynomial', which is not"):
        invstat.compare("default", ["min_force"], options={"polynomial.p": 3})


def test_custom_criterion_example_runs():
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "custom_criterion.py")],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    assert "k = 4: status optimal, solver ipopt" in out
    diff = float(out.split("largest difference")[1].split()[0])
    assert diff < 1e-6
    assert "stress_power" in out


def test_compare_skips_criteria_the_model_cannot_serve(capsys):
    # dynjaw has no stiffnesses: spring and min_energy are skipped with the reason
    assert main(["compare", "dynjaw", "--no-files"]) == 0
    err = capsys.readouterr().err
    assert "skipped spring" in err and "skipped min_energy" in err
    assert "criterion 'min_energy' needs a stiffness for every muscle" in err
    assert main(["compare", "dynjaw", "--criteria", "spring,min_force", "--no-files"]) == 2
    assert main(["compare", "dynjaw", "--criteria", "spring", "--no-files"]) == 2
    assert "cannot be solved under any of the criteria" in capsys.readouterr().err
    with pytest.raises(invstat.ModelFileError, match="stiffness"):
        invstat.compare("dynjaw", ["spring", "min_force"])
