"""Bad input is exit 2 with a message naming it, never an internal error, through the command
line and the Python API."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest
import tomli_w
from hypothesis import given
from hypothesis import strategies as st

import invstat
from invstat import InputError, ModelFileError, OptionError, PlanError
from invstat.cli.app import main

DEFAULT = invstat.load_model("default").to_dict()


def _write(tmp_path, name: str, data) -> str:
    path = tmp_path / name
    if isinstance(data, bytes):
        path.write_bytes(data)
    elif isinstance(data, str):
        path.write_text(data)
    else:
        path.write_text(tomli_w.dumps(data))
    return str(path)


def _with(edit) -> dict:
    d = copy.deepcopy(DEFAULT)
    edit(d)
    return d


def _bad_mesh(tmp_path) -> str:
    """A closed mandible-sized sphere with every third triangle wound the other way."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=60.0)
    m.apply_translation([0.0, 10.0, 60.0])
    faces = m.faces.copy()
    faces[::3] = faces[::3, ::-1]
    trimesh.Trimesh(m.vertices, faces, process=False).export(tmp_path / "wind.stl")
    return _write(tmp_path, "wind.toml", {**DEFAULT, "mesh": {"path": "wind.stl"}})


def _non_utf8_stl(tmp_path) -> str:
    text = "solid caf\xe9\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n" \
           "vertex 0 1 0\nendloop\nendfacet\nendsolid\n"
    (tmp_path / "latin1.stl").write_bytes(text.encode("latin-1"))
    return _write(tmp_path, "latin1.toml", {**DEFAULT, "mesh": {"path": "latin1.stl"}})


def _pcsa_10_400(tmp_path) -> str:
    text = tomli_w.dumps(DEFAULT).replace("pcsa = 4.76", "pcsa = 1" + "0" * 400, 1)
    return _write(tmp_path, "huge.toml", text)


NESTED = "x = " + "[" * 100_000 + "]" * 100_000 + "\n"

CLI = [
    ("pcsa 10^400", lambda t: ["solve", _pcsa_10_400(t)],
     r"key 'pcsa': .*got ~1e\+400, implausibly large"),
    ("integer of 5000 digits", lambda t: ["solve", _write(t, "i.toml", "x = 1" + "0" * 5000)],
     r"integer of more than 4300 digits"),
    ("plan 10^400", lambda t: ["solve", "--plan", "dtr=1" + "0" * 400],
     r"plan key 'dtr' is implausibly large \(~1e\+400 mm"),
    ("100k-deep nesting", lambda t: ["solve", _write(t, "deep.toml", NESTED)],
     r"deep\.toml: .*nested too deeply"),
    ("nesting in an option", lambda t: ["solve", "-o", "x=" + "[" * 5000],
     r"nested too deeply to read"),
    ("UTF-8 BOM", lambda t: ["solve", _write(t, "bom.toml", b"\xef\xbb\xbf"
                                            + tomli_w.dumps(DEFAULT).encode())],
     r"bom\.toml: the file starts with a UTF-8 byte-order mark \(BOM\)"),
    ("not UTF-8", lambda t: ["solve", _write(t, "latin.toml", b"name = \"caf\xe9\"\n")],
     r"latin\.toml: not UTF-8 text"),
    ("nearly parallel directions", lambda t: ["solve", _write(t, "dirs.toml", _with(
        lambda d: d["supports"]["condyle_right"].update(
            directions=[[1, 0, 0], [1, 1e-8, 0], [0, 0, 1]])))],
     r"\[supports\.condyle_right\] key 'directions': .*not nearly parallel"),
    ("inconsistent winding", lambda t: ["mesh", _bad_mesh(t)],
     r"wind\.stl is closed but its faces are not consistently oriented"),
    ("non-UTF-8 STL", lambda t: ["mesh", _non_utf8_stl(t)],
     r"latin1\.stl: it is not a binary mesh and not UTF-8 text"),
    ("grid step 1e-320", lambda t: ["sweep", "default", "-g", "dtr=0:1:1e-320"],
     r"--grid dtr: .*gives more than 10000000 values"),
    ("grid size overflow", lambda t: ["sweep", "default", "-g", "dtr=0:8388607:1", "-g",
                                      "drot=0:8388607:1", "-g", "yaw_left=0:8388607:1"],
     r"590,295,810,358,705,651,712 cases .* more than the limit of 100,000,000 "
     r"\(--max-cases\)"),
    ("grid above --max-cases", lambda t: ["sweep", "default", "-g", "dtr=0:10:1",
                                          "--max-cases", "5"],
     r"11 = 11 cases \(dtr\), more than the limit of 5"),
    ("--scheduler foo", lambda t: ["sweep", "default", "-g", "dtr=0:1:1", "--scheduler", "foo"],
     r"scheduler 'foo': expected 'local:N'"),
    ("--threads 0", lambda t: ["sweep", "default", "-g", "dtr=0:1:1", "--threads", "0"],
     r"--threads must be a positive integer, got 0"),
    ("--chunk-size 0", lambda t: ["sweep", "default", "-g", "dtr=0:1:1", "--chunk-size", "0"],
     r"--chunk-size must be a positive integer, got 0"),
    ("--seed -1", lambda t: ["study", "bsso", "--seed", "-1", "-q"],
     r"the seed \(seed, --seed\) must be a whole number >= 0, got -1"),
    ("--n-random 1e9", lambda t: ["study", "bsso", "--n-random", "1000000000", "-q"],
     r"must be a whole number from 0 to 1,000,000, got 1000000000"),
    ("--dpi 100000", lambda t: ["show", "--out", str(t / "x.png"), "--dpi", "100000"],
     r"--dpi must be a whole number from 10 to 1200, got 100000"),
    ("repeated --plan key", lambda t: ["solve", "--plan", "dtr=1", "--plan", "dtr=2"],
     r"--plan dtr is given more than once"),
    ("repeated --option key", lambda t: ["solve", "-c", "min_force", "-o", "upper_bounds=true",
                                         "-o", "upper_bounds=false"],
     r"--option upper_bounds is given more than once"),
    ("repeated --param key", lambda t: ["sweep", "default", "-g", "dtr=0:1:1", "--param",
                                        "loads.bite_right_first_molar.magnitude=1",
                                        "--param", "loads.bite_right_first_molar.magnitude=2"],
     r"is given more than once"),
    ("10,000 muscles", lambda t: ["solve", _write(t, "many.toml", _with(lambda d: d.update(
        muscles={f"m{i}": dict(DEFAULT["muscles"]["superficial_masseter_right"])
                 for i in range(10_000)})))],
     r"10000 entries is more than the 1000 muscles a model may have"),
    ("a folder as the model", lambda t: ["solve", str(t)], r"not a regular file"),
]


@pytest.mark.parametrize("make,pattern", [c[1:] for c in CLI], ids=[c[0] for c in CLI])
def test_cli_refuses_with_exit_2(tmp_path, capsys, make, pattern):
    code = main(make(tmp_path))
    out, err = capsys.readouterr()
    assert code == 2, err
    assert out == ""
    assert err.startswith("invstat: error: ") and "internal error" not in err
    import re

    assert re.search(pattern, err), err


def test_own_three_segment_mesh_loads_back(tmp_path, capsys):
    """`invstat mesh --out` writes three bodies; a [mesh] table reads them back as one."""
    for ext in ("stl", "ply", "obj"):
        out = tmp_path / f"segments.{ext}"
        assert main(["mesh", "--out", str(out), "--plan", "dtr=2"]) == 0
        model = _write(tmp_path, f"m_{ext}.toml", {**DEFAULT, "mesh": {"path": out.name}})
        assert main(["mesh", model]) == 0, capsys.readouterr().err
        assert "watertight True" in capsys.readouterr().out


# -- the Python API ----------------------------------------------------------------------------
PLANS = pd.DataFrame({"dtr": [0.0, 1.0]})


@pytest.mark.parametrize(("call", "exc", "pattern"), [
    (lambda: invstat.solve("default", plan={"dtr": 10**400}), PlanError,
     r"plan key 'dtr' is implausibly large \(~1e\+400 mm"),
    (lambda: invstat.solve_batch("default", "min_force", PLANS, options="upper_bounds=true"),
     OptionError, r"options must be a mapping of option names to values"),
    (lambda: invstat.solve("default", "min_force", options="upper_bounds=true"),
     OptionError, r"options must be a mapping"),
    (lambda: invstat.sensitivity("default", "spring", options=["finite"]), OptionError,
     r"options must be a mapping"),
    (lambda: invstat.solve_batch("default", "spring", PLANS, chunk_size=0), OptionError,
     r"chunk_size must be a positive integer, got 0"),
    (lambda: invstat.solve_batch("default", "spring", PLANS, chunk_size="10"), OptionError,
     r"chunk_size must be a positive integer, got '10'"),
    (lambda: invstat.solve_batch("default", "spring", PLANS, chunk_size=True), OptionError,
     r"chunk_size must be a positive integer, got True"),
    (lambda: invstat.solve_batch("default", "spring", PLANS, threads=0), OptionError,
     r"threads must be a positive integer, got 0"),
    (lambda: invstat.solve_batch("default", "spring", pd.DataFrame({"dtr": [True, False]})),
     PlanError, r"plan column 'dtr' holds booleans"),
    (lambda: invstat.solve_batch("default", "spring",
                                 pd.DataFrame({"dtr": pd.Series([1.0, True], dtype=object)})),
     PlanError, r"plan column 'dtr' holds booleans"),
    (lambda: invstat.solve_batch("default", "spring", np.array([[True], [False]]),
                                 keys=["dtr"]), PlanError, r"array plans hold booleans"),
    (lambda: invstat.solve_batch("default", "spring", PLANS, scheduler="foo"), OptionError,
     r"scheduler 'foo'"),
    (lambda: invstat.load_model(123), ModelFileError,
     r"expected a model file path, a bundled model name .* or a Model, got int 123"),
    (lambda: invstat.load_model(None), ModelFileError, r"got NoneType"),
    (lambda: invstat.load_model("no\x00such"), ModelFileError, r"no such model file"),
    (lambda: invstat.model_from_toml("\ufeffname = 'x'"), ModelFileError, r"byte-order mark"),
])
def test_python_api_refuses_clearly(call, exc, pattern):
    with pytest.raises(exc, match=pattern):
        call()


@given(st.one_of(st.integers(), st.floats(allow_nan=True), st.booleans(), st.text(max_size=5),
                 st.none(), st.lists(st.integers(), max_size=2)))
def test_any_chunk_size_is_used_or_refused(value):
    try:
        F = invstat.solve_batch("default", "spring", PLANS, chunk_size=value)
    except OptionError as e:
        assert "chunk_size" in str(e)
    else:
        assert value is None or (isinstance(value, int) and value >= 1)
        assert F.shape == (2, 12)


@given(st.recursive(st.one_of(st.integers(), st.floats(), st.text(max_size=3), st.booleans()),
                    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c,
                                                                        max_size=3),
                    max_leaves=8),
       st.sampled_from(["pcsa", "origin", "directions", "segment", "unilateral", "magnitude",
                        "mesh", "checks", "name"]))
def test_fuzzed_values_are_input_errors(value, where):
    d = copy.deepcopy(DEFAULT)
    if where in ("pcsa", "origin", "segment"):
        d["muscles"]["deep_masseter_left"][where] = value
    elif where in ("directions", "unilateral"):
        d["supports"]["condyle_left"][where] = value
    elif where == "magnitude":
        d["loads"]["bite_right_first_molar"][where] = value
    else:
        d[where] = value
    try:
        invstat.model_from_dict(d)
    except InputError:
        pass
