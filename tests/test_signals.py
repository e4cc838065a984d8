"""SIGTERM (and SIGINT) while a command writes: exit 143 (130), nothing but the earlier outputs
left, temporary and JIT folders removed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

OLD = "old,content\n1,2\n"


def _env(tmp: Path) -> dict:
    env = dict(os.environ)
    env["TMPDIR"] = str(tmp)  # the JIT build folder and any Dask scratch go here
    env.pop("INVSTAT_DEBUG", None)
    return env


def _wait_for(proc, condition, timeout=240.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            return False
        try:
            if condition():
                return True
        except OSError:  # a file vanished while we looked
            pass
        time.sleep(0.01)
    return False


def _signal_when(proc, condition, sig=signal.SIGTERM) -> tuple[str, str]:
    """Send ``sig`` once ``condition()`` holds; return the process's (stdout, stderr)."""
    try:
        assert _wait_for(proc, condition), proc.communicate()
        proc.send_signal(sig)
        return proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()


def _run(args, cwd, tmp):
    return subprocess.Popen([sys.executable, "-m", "invstat", *args], cwd=cwd, env=_env(tmp),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_to_a_running_sweep_leaves_only_the_earlier_outputs(tmp_path, sig, code):
    work, tmp = tmp_path / "work", tmp_path / "tmp"
    work.mkdir()
    tmp.mkdir()
    (work / "sweep.csv").write_text(OLD)  # an earlier output of the same name
    (work / "other.csv").write_text(OLD)  # and another earlier output
    proc = _run(["sweep", "default", "-g", "dtr=-5:5:0.001", "-g", "drot=-5:5:0.01",
                 "--jit", "--out", "sweep.csv", "--no-progress"], work, tmp)

    def writing():  # the hidden temporary file has rows, and the JIT folder exists
        temps = [p for p in work.iterdir() if p.name.startswith(".sweep.csv.")]
        return (any(p.stat().st_size > 100_000 for p in temps)
                and any(p.name.startswith("invstat-jit-") for p in tmp.iterdir()))

    out, err = _signal_when(proc, writing, sig)
    assert proc.returncode == code, err
    assert out == ""
    what = "terminated (SIGTERM)" if sig == signal.SIGTERM else "interrupted"
    assert f"invstat: error: {what}; no output was written" in err
    assert sorted(p.name for p in work.iterdir()) == ["other.csv", "sweep.csv"]
    assert (work / "sweep.csv").read_text() == OLD and (work / "other.csv").read_text() == OLD
    assert list(tmp.iterdir()) == []  # the JIT build folder is gone


def _staging(out: Path) -> bool:
    """A staging folder of the new set, with files in it, is inside ``out``."""
    try:
        return any(p.name.startswith(".invstat-staging-") and any(p.rglob("*.csv"))
                   for p in out.iterdir() if p.is_dir())
    except OSError:  # it vanished while we looked (the set was committed)
        return False


def _interrupt_study(work: Path, tmp: Path, out: Path, reset, check) -> None:
    """SIGTERM a study while its staging folder fills; ``check(err)`` the outcome. The signal
    may land just after the commit (then every file must be complete and listed); ``reset()``
    and try again until it lands before, which is the case under test."""
    for _ in range(5):
        reset()
        proc = _run(["study", "bsso", "--out", str(out), "--n-random", "50", "-q"], work, tmp)
        t0 = time.monotonic()
        while proc.poll() is None and not _staging(out) and time.monotonic() - t0 < 240:
            time.sleep(0.005)
        if proc.poll() is not None:  # finished before we saw it: try again
            continue
        proc.send_signal(signal.SIGTERM)
        try:
            stdout, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 143, err
        assert stdout == ""
        assert list(tmp.iterdir()) == []
        if "no output was written" in err:
            check(err)
            return
        assert "only these complete files were written" in err, err
        assert f"{out}/table3.csv" in err and f"{out}/summary.txt" in err
    pytest.fail("the signal never arrived while the study was writing")


def test_sigterm_while_a_study_writes_leaves_the_folder_as_it_was(tmp_path):
    work, tmp = tmp_path / "work", tmp_path / "tmp"
    out = work / "study"
    out.mkdir(parents=True)
    tmp.mkdir()
    earlier = {"table3.csv": OLD, "forces.csv": OLD, "notes.txt": "mine\n"}

    def reset():
        for p in sorted(out.rglob("*"), reverse=True):
            p.unlink() if p.is_file() else p.rmdir()
        for name, text in earlier.items():
            (out / name).write_text(text)

    def check(err):
        assert "terminated (SIGTERM); no output was written" in err
        assert {p.name: p.read_text() for p in out.iterdir()} == earlier
        assert sorted(p.name for p in work.iterdir()) == ["study"]

    _interrupt_study(work, tmp, out, reset, check)


def test_a_new_study_folder_is_removed_again(tmp_path):
    """The study folder did not exist: an interrupted write removes it again."""
    import shutil

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "new" / "study"

    def check(err):
        assert sorted(p.name for p in tmp_path.iterdir()) == ["tmp"]

    _interrupt_study(tmp_path, tmp, out,
                     lambda: shutil.rmtree(tmp_path / "new", ignore_errors=True), check)
