"""Output files: errors name the target, devices and FIFOs are written directly, study folders
are written as one set, compression by suffix."""

from __future__ import annotations

import errno
import os
import stat
import subprocess
import sys
import tempfile
import textwrap
import threading
from pathlib import Path

import pandas as pd
import pytest

import invstat
from invstat.cli.app import main
from invstat.io import output_folder, written_files

OLD = "old\n"
SWEEP = ["sweep", "default", "-g", "dtr=-1:1:0.5", "--no-progress"]


def _entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# -- item 7: errors name the target and the fix ----------------------------------------------
@pytest.mark.parametrize(("code", "fix"), [
    (errno.EACCES, "the folder is not writable; write somewhere else or change the folder's"),
    (errno.EROFS, "the file system is read-only; write somewhere else"),
])
def test_unwritable_folder_names_the_target(tmp_path, monkeypatch, capsys, code, fix):
    target = tmp_path / "ro" / "model.toml"
    target.parent.mkdir()

    def refuse(*a, dir=None, prefix="", **kw):
        raise OSError(code, os.strerror(code), str(Path(dir) / f"{prefix}xyz.toml"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    assert main(["calibrate", "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert f"cannot read or write '{target}'" in err and fix in err
    assert ".model.toml." not in err  # never the hidden temporary file


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_really_read_only_folder(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["calibrate", "--out", str(ro / "m.toml")]) == 2
    finally:
        ro.chmod(0o755)
    err = capsys.readouterr().err
    assert "m.toml" in err and "not writable" in err


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_disk_full_names_the_file(capsys):
    """/dev/full (a character device, written directly) answers every write with ENOSPC."""
    assert main(["calibrate", "--out", "/dev/full"]) == 2
    err = capsys.readouterr().err
    assert "cannot read or write '/dev/full': no space left on the device" in err
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_disk_full_regular_file_keeps_the_old_one(tmp_path, monkeypatch, capsys):
    out = tmp_path / "cases.csv"
    out.write_text(OLD)
    real = pd.DataFrame.to_csv

    def full(self, *a, **kw):
        real(self, *a, **kw)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_csv", full)
    assert main([*SWEEP, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"cannot read or write '{out}': no space left on the device" in err
    assert out.read_text() == OLD and _entries(tmp_path) == ["cases.csv"]


def test_file_too_large_names_the_file(tmp_path):
    out = tmp_path / "cases.csv"
    out.write_text(OLD)
    script = textwrap.dedent(f"""
        import resource, sys
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
        from invstat.cli.app import main
        sys.exit(main(["sweep", "default", "-g", "dtr=-5:5:0.01", "--no-progress",
                       "--out", {str(out)!r}]))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert f"cannot read or write '{out}': file too large" in proc.stderr
    assert out.read_text() == OLD and _entries(tmp_path) == ["cases.csv"]


def test_folder_as_output_file_is_refused(tmp_path, capsys):
    (tmp_path / "x.csv").mkdir()
    assert main([*SWEEP, "--out", str(tmp_path / "x.csv")]) == 2
    assert "it is a folder, not a file" in capsys.readouterr().err


# -- item 8: character devices and FIFOs ----------------------------------------------------
def _reader(path: Path, sink: list):
    def run():
        with open(path, "rb") as fh:
            sink.append(fh.read())

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


@pytest.mark.parametrize("args", [
    [*SWEEP, "--out", "{p}.csv"],
    ["calibrate", "--out", "{p}.toml"],
])
def test_fifo_is_written_directly(tmp_path, capsys, args):
    name = args[-1].format(p=tmp_path / "pipe")
    os.mkfifo(name)
    got: list = []
    t = _reader(Path(name), got)
    assert main([a.format(p=tmp_path / "pipe") for a in args]) == 0
    t.join(60)
    assert stat.S_ISFIFO(os.stat(name).st_mode)  # still the FIFO, never replaced
    assert got and len(got[0]) > 100
    assert _entries(tmp_path) == [Path(name).name]  # no temporary file beside it


def _mknod_null(path: Path) -> None:
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a copy of /dev/null
    except (PermissionError, OSError) as exc:
        pytest.skip(f"mknod not permitted here ({exc})")


@pytest.mark.parametrize("args", [
    ["calibrate", "dynjaw", "--out", "{d}"],
    [*SWEEP, "--out", "{d}"],
    ["mesh", "--out", "{d}"],
    ["show", "--out", "{d}", "--dpi", "20"],
    ["export", "default", "--out", "{d}"],
], ids=["calibrate", "sweep", "mesh", "show", "export"])
def test_character_device_is_written_not_replaced(tmp_path, capsys, args):
    ext = {"calibrate": ".toml", "sweep": ".csv", "mesh": ".stl", "show": ".png",
           "export": ".osim"}[args[0]]
    dev = tmp_path / f"null{ext}"
    _mknod_null(dev)
    assert main([a.format(d=dev) for a in args]) == 0
    st = os.stat(dev)
    assert stat.S_ISCHR(st.st_mode) and st.st_rdev == os.makedev(1, 3)
    assert _entries(tmp_path) == [dev.name]


# -- item 9: a study's folder as one set -----------------------------------------------------
def test_failed_study_write_changes_nothing(tmp_path, monkeypatch):
    from invstat.studies import bsso
    from invstat.studies.bsso import run_bsso

    study = run_bsso("default", "spring", n_random=0, progress=False)
    out = tmp_path / "study"
    first = study.write(out)
    assert {p.name for p in first} >= {"table3.csv", "sweep.png", "summary.txt"}
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    (out / "table3.csv").write_text(OLD)  # mark one old file
    before["table3.csv"] = OLD.encode()

    def boom(*a, **kw):  # the last figure fails after every CSV was written
        raise RuntimeError("figure failed")

    monkeypatch.setattr(bsso, "plot_superposition", boom)
    n = len(written_files())
    with pytest.raises(RuntimeError, match="figure failed"):
        study.write(out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # not one file replaced
    assert written_files()[n:] == []


def test_output_folder_commits_every_file_together(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with output_folder(out) as stage:
        (stage / "a.csv").write_text("a")
        (stage / "sub").mkdir()
        (stage / "sub" / "b.csv").write_text("b")
        assert _entries(out) == sorted(["keep.txt", stage.name])  # nothing in place yet
    assert _entries(out) == ["a.csv", "keep.txt", "sub"]
    assert (out / "sub" / "b.csv").read_text() == "b"
    assert written_files()[-2:] == [out / "a.csv", out / "sub" / "b.csv"]


# -- item 10: compression by suffix -----------------------------------------------------------
@pytest.mark.parametrize("suffix", [".csv.gz", ".csv.bz2", ".csv.xz", ".csv.zip"])
def test_sweep_compresses_by_suffix(tmp_path, capsys, suffix):
    plain, packed = tmp_path / "plain.csv", tmp_path / f"packed{suffix}"
    assert main([*SWEEP, "--out", str(plain), "--chunk-size", "2"]) == 0
    assert main([*SWEEP, "--out", str(packed), "--chunk-size", "2"]) == 0
    assert packed.read_bytes()[:2] != plain.read_bytes()[:2]  # really compressed
    pd.testing.assert_frame_equal(pd.read_csv(packed), pd.read_csv(plain))


@pytest.mark.parametrize(("args", "pattern"), [
    ([*SWEEP, "--out", "x.parquet.gz"], "Parquet files are compressed inside"),
    ([*SWEEP, "--out", "x.csv.zst"], ".zst is not supported"),
    ([*SWEEP, "--out", "x.txt.gz"], "use a .csv"),
    (["calibrate", "--out", "x.toml.gz"], r"cannot write 'x.toml.gz' compressed"),
    (["mesh", "--out", "x.stl.gz"], "the mesh format is chosen by the extension"),
    (["show", "--out", "x.png.gz"], "the figure format is chosen by the extension"),
    (["export", "default", "--out", "x.osim.gz"], r"cannot write 'x.osim.gz' compressed"),
    (["import", "x.osim", "--out", "y.toml.gz"], r"cannot write 'y.toml.gz' compressed"),
])
def test_uncompressible_outputs_are_refused(tmp_path, monkeypatch, capsys, args, pattern):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    assert pattern in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_model_save_refuses_compression(tmp_path):
    with pytest.raises(invstat.InputError, match=r"drop the \.bz2 suffix"):
        invstat.load_model("default").save(tmp_path / "m.toml.bz2")


# -- item 3: the size and the estimates before a long sweep ----------------------------------
def test_long_sweep_prints_size_and_estimates_first(tmp_path, monkeypatch, capsys):
    from invstat.cli.commands import sweep

    monkeypatch.setattr(sweep, "LONG_RUN_CASES", 10)  # "long" from 10 cases on, for the test
    out = tmp_path / "s.csv.gz"
    assert main(["sweep", "default", "-g", "dtr=-2:2:0.5", "-g", "drot=-1:1:1", "--chunk-size",
                 "9", "--out", str(out), "--no-progress"]) == 0
    first, second = capsys.readouterr().err.splitlines()[:2]
    assert first.startswith("invstat: sweep of 9 x 3 = 27 cases (dtr x drot); output about ")
    assert first.endswith("before compression; the time is estimated after the first chunk")
    assert second.startswith("invstat: sweep: 9 of 27 cases in ")
    assert "estimated total" in second and "output about" in second
    assert len(pd.read_csv(out)) == 27
