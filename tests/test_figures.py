"""Every figure the documentation shows is made by docs/make_figures.py, and each one it makes
is a sensible, non-blank image (size, dimensions, pixel content)."""

from __future__ import annotations

import re
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "docs" / "make_figures.py"


def _figures_module():
    return runpy.run_path(str(SCRIPT), run_name="make_figures")


def _shown_images() -> dict[str, Path]:
    """Every image README.md and docs/*.md show: markdown link -> file."""
    out = {}
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for link in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", md.read_text(encoding="utf-8")):
            out[f"{md.name}: {link}"] = (md.parent / link).resolve()
    return out


def assert_sensible_image(path: Path, *, min_px=(600, 300), max_px=(4000, 3000)):
    """A PNG of sensible dimensions, file size and content (not blank)."""
    from PIL import Image

    size = path.stat().st_size
    assert 20_000 < size < 3_000_000, f"{path.name}: {size} bytes"
    with Image.open(path) as im:
        assert im.format == "PNG"
        w, h = im.size
        rgb = np.asarray(im.convert("RGB"), float) / 255.0
    assert min_px[0] <= w <= max_px[0] and min_px[1] <= h <= max_px[1], (path.name, w, h)
    background = np.all(rgb > 0.97, axis=-1)  # white paper
    ink = 1.0 - background.mean()
    assert 0.03 < ink < 0.9, f"{path.name}: {ink:.1%} of the pixels are not background"
    assert rgb.std() > 0.08, f"{path.name}: pixel std {rgb.std():.3f}"
    # colour, not only black lines on white (every figure of the docs uses colour)
    chroma = rgb.max(axis=-1) - rgb.min(axis=-1)
    assert (chroma > 0.2).mean() > 0.002, f"{path.name}: almost no coloured pixels"
    # content spread over the image, not a speck in one corner
    rows = np.flatnonzero(~background.all(axis=1))
    cols = np.flatnonzero(~background.all(axis=0))
    assert np.ptp(rows) > 0.5 * h and np.ptp(cols) > 0.5 * w, path.name


def test_every_shown_image_is_made_by_the_script():
    figures = _figures_module()["FIGURES"]
    shown = _shown_images()
    assert shown, "the docs show no image?"
    made = {(ROOT / "docs" / "figures" / name).resolve() for name in figures}
    for where, path in shown.items():
        assert path in made, f"{where} is not made by docs/make_figures.py"
        assert path.is_file(), f"{where}: missing (run python docs/make_figures.py)"
    # and every figure the script makes is shown somewhere
    assert made <= set(shown.values())


@pytest.mark.parametrize("name", ["plan_conventions.png", "show_default_dtr5.png",
                                  "bsso_sweep.png", "compare_default.png",
                                  "gape_capacity.png", "show_dynjaw24_gape30.png"])
def test_committed_figure_is_sensible(name):
    assert_sensible_image(ROOT / "docs" / "figures" / name)


def test_the_script_regenerates_every_figure(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(SCRIPT), run_name="__main__")
    assert exc.value.code == 0
    printed = capsys.readouterr().out.split()
    names = list(_figures_module()["FIGURES"])
    assert sorted(Path(p).name for p in printed) == sorted(names)
    for name in names:
        assert_sensible_image(tmp_path / name)
    assert not list(tmp_path.glob(".*"))  # written atomically, no temporary files left


def test_blank_images_fail_the_check(tmp_path):
    """The check can fail: a white and a near-uniform image are refused."""
    from PIL import Image

    white = tmp_path / "white.png"
    Image.fromarray(np.full((600, 900, 3), 255, np.uint8)).save(white)
    rng = np.random.default_rng(0)
    noise = tmp_path / "grey.png"  # big enough file, but no structure or colour
    Image.fromarray((128 + rng.integers(-3, 3, (600, 900, 3))).astype(np.uint8)).save(noise)
    for path in (white, noise):
        with pytest.raises(AssertionError):
            assert_sensible_image(path)
