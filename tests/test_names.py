"""Names and free text from model files cannot reach sinks that interpret them; bundled names
are not shadowed by files."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

import invstat
from invstat import InvstatWarning, ModelFileError
from invstat.cli.app import main
from invstat.model.model import NAME_PATTERN
from invstat.text import for_csv, for_figure, printable

DEFAULT = invstat.load_model("default").to_dict()


def _renamed(table: str, old: str, new: str) -> dict:
    d = copy.deepcopy(DEFAULT)
    d[table] = {(new if k == old else k): v for k, v in d[table].items()}
    if table == "segments":
        for t in ("supports", "muscles", "loads"):
            for e in d[t].values():
                if e["segment"] == old:
                    e["segment"] = new
    return d


BAD = ["=1+2*cmd|calc!A0", "\x1b[31mred", "$\\frac{1}{0}$", "a,b", "a=b", "a.b", "-x",
       "two words", "", "m\u00e4ssig", "x" * 101, "tab\there", "[bold]x", "\u202eevil", "a/b"]


@pytest.mark.parametrize("table,old", [("muscles", "superficial_masseter_right"),
                                       ("supports", "condyle_left"),
                                       ("loads", "bite_right_first_molar"),
                                       ("segments", "distal")])
@pytest.mark.parametrize("name", BAD, ids=range(len(BAD)))
def test_unsafe_names_are_refused(table, old, name):
    with pytest.raises(ModelFileError, match=rf"\[{table}\]: invalid name .*ASCII letters, "
                       r"digits, '_' and '-'") as ei:
        invstat.model_from_dict(_renamed(table, old, name), file="m.toml")
    assert "\x1b" not in str(ei.value) and "\u202e" not in str(ei.value)


@given(st.text(min_size=0, max_size=120))
def test_any_name_is_accepted_exactly_when_safe(name):
    d = _renamed("muscles", "deep_masseter_left", name)
    if NAME_PATTERN.fullmatch(name) and name not in DEFAULT["muscles"]:
        m = invstat.model_from_dict(d)
        assert name in m.muscles and f"muscles.{name}.pcsa" in m.parameters()
    else:
        with pytest.raises(ModelFileError):
            invstat.model_from_dict(d)


def test_safe_names_are_addressable_and_round_trip():
    d = _renamed("muscles", "deep_masseter_left", "DM-left_2")
    m = invstat.model_from_dict(d)
    assert invstat.model_from_toml(m.to_toml()) == m
    res = invstat.solve(m, "spring", params={"muscles.DM-left_2.stiffness": 8.0})
    assert res.status == "optimal"


HOSTILE = "jaw\x1b[2J\x1b[31m [bold red]x[/] $\\frac{1}{0}$ =1+2*cmd|calc!A0\u202e"


@pytest.fixture
def hostile_model(tmp_path):
    d = copy.deepcopy(DEFAULT)
    d["name"] = HOSTILE
    d["source"] = HOSTILE
    return invstat.model_from_dict(d).save(tmp_path / "hostile.toml")


def test_free_text_is_escaped_on_the_terminal(hostile_model):
    proc = subprocess.run([sys.executable, "-m", "invstat", "solve", str(hostile_model)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "\x1b" not in proc.stdout and "\u202e" not in proc.stdout
    assert "\\x1b[2J" in proc.stdout  # visible, not interpreted
    assert "[bold red]x[/]" in proc.stdout  # rich markup shown as text
    js = subprocess.run([sys.executable, "-m", "invstat", "solve", str(hostile_model),
                         "--json"], capture_output=True, text=True, timeout=300)
    assert "\x1b" not in js.stdout and json.loads(js.stdout)["status"] == "optimal"


def test_free_text_in_figures_and_study_files(hostile_model, tmp_path, capsys):
    """compare and study write their CSVs and figures (math markup in the name crashed them)."""
    out = tmp_path / "cmp"
    assert main(["compare", str(hostile_model), "--criteria", "spring,min_force_squared",
                 "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["compare.csv", "compare.png",
                                                     "compare_activation.csv",
                                                     "compare_condylar_loads.csv",
                                                     "compare_reactions.csv"]
    assert main(["study", "bsso", str(hostile_model), "--n-random", "0", "-q", "--out",
                 str(tmp_path / "st")]) == 0
    summary = (tmp_path / "st" / "summary.txt").read_text()
    assert "\x1b" not in summary and "\\x1b[2J" in summary
    assert "\x1b" not in capsys.readouterr().out


def test_error_messages_escape_control_characters(tmp_path, capsys):
    assert main(["solve", str(tmp_path / "no\x1b[2Jsuch.toml")]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\\x1b[2J" in err


def test_sink_helpers():
    assert printable("a\x1b[1mb\nc\u202e") == "a\\x1b[1mb\\nc\\u202e"
    assert for_figure("$x$") == r"\$x\$"
    assert for_csv("=1+2") == "'=1+2" and for_csv("-2") == "'-2" and for_csv("jaw") == "jaw"


# -- item 14 -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["default", "dynjaw", "pachnicz2021"])
def test_a_file_named_like_a_bundled_model_does_not_shadow_it(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    d = copy.deepcopy(DEFAULT)
    d["name"] = "my own file"
    invstat.model_from_dict(d).save(tmp_path / name)
    with pytest.warns(InvstatWarning, match=rf"'{name}' is the bundled model .* write it as a "
                      rf"path, e\.g\. \./{name}"):
        m = invstat.load_model(name)
    assert m.name != "my own file" and m.path is None
    assert invstat.load_model(f"./{name}").name == "my own file"
    from pathlib import Path

    assert invstat.load_model(Path(name)).name == "my own file"


def test_cli_says_which_model_was_loaded(tmp_path):
    d = copy.deepcopy(DEFAULT)
    d["loads"]["bite_right_first_molar"]["magnitude"] = 300.0
    invstat.model_from_dict(d).save(tmp_path / "default")
    run = [sys.executable, "-m", "invstat", "solve", "--json"]
    bundled = subprocess.run([*run, "default"], capture_output=True, text=True, cwd=tmp_path,
                             timeout=300)
    assert bundled.returncode == 0
    assert "invstat: warning: 'default' is the bundled model" in bundled.stderr
    mine = subprocess.run([*run, "./default"], capture_output=True, text=True, cwd=tmp_path,
                          timeout=300)
    f_b = json.loads(bundled.stdout)["muscle_forces"]["superficial_masseter_right"]
    f_m = json.loads(mine.stdout)["muscle_forces"]["superficial_masseter_right"]
    assert f_b == pytest.approx(137.1) and f_m == pytest.approx(137.1 * 300 / 439.2889697518603)
    assert "bundled" not in mine.stderr


@pytest.mark.parametrize("args", [["params"], ["mesh"], ["calibrate"], ["sensitivity"],
                                  ["compare", "--no-files"], ["sweep", "-g", "dtr=0:1:1"]],
                         ids=lambda a: a[0])
def test_no_command_prints_raw_control_characters(hostile_model, capsys, args):
    assert main([args[0], str(hostile_model), *args[1:]]) == 0
    out, err = capsys.readouterr()
    assert "\x1b" not in out + err and "\u202e" not in out + err
