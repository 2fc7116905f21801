"""`feeding render`: offscreen PNG views of the scene, also at recorded moments."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import REPO
from tests.unit.test_report import synthetic

pytestmark = pytest.mark.integration


def render(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run(
        [sys.executable, "-m", "services.launcher", "render", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        env=env,
    )


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_render_scene_views(tmp_path: Path) -> None:
    """Two cameras, two PNGs of the asked size, and the picture is not blank."""
    out = render("--output", str(tmp_path), "--size", "320", "240")
    assert out.returncode == 0, out.stderr
    paths = sorted(tmp_path.glob("scene_*.png"))
    assert [p.name for p in paths] == ["scene_overview.png", "scene_side.png"]
    assert all(png_size(p) == (320, 240) for p in paths)
    assert all(p.stat().st_size > 10_000 for p in paths)  # a blank frame compresses to a few hundred bytes


def test_render_at_recorded_moments(tmp_path: Path) -> None:
    """--at picks the nearest recorded joint state; --strip lays N frames side by side."""
    mcap = tmp_path / "run.mcap"
    synthetic(mcap)
    out = render(str(mcap), "--at", "2.0", "--camera", "side", "--size", "320", "240", "--output", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "scene_side_t0002.000.png").exists()
    out = render(str(mcap), "--strip", "3", "--camera", "side", "--size", "320", "240", "--output", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert png_size(tmp_path / "scene_side_strip.png") == (960, 240)
    out = render(str(mcap), "--at", "99", "--output", str(tmp_path))
    assert out.returncode == 2 and "span" in out.stderr


def test_report_draws_the_trip_moments(tmp_path: Path) -> None:
    """`feeding report` on a recording with a trip writes trip_<t>.png (both cameras side by side) and links it;
    --no-render writes none."""
    mcap = tmp_path / "run.mcap"
    synthetic(mcap)  # one trip, at 3.0 s
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cmd = [sys.executable, "-m", "services.launcher", "report", str(mcap)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=REPO, env=env)
    assert out.returncode == 0, out.stderr
    image = tmp_path / "trip_0003.000.png"
    assert png_size(image) == (1280, 480) and image.stat().st_size > 10_000
    assert "![trip_0003.000.png](trip_0003.000.png)" in (tmp_path / "metrics.md").read_text()
    image.unlink()
    out = subprocess.run([*cmd, "--no-render"], capture_output=True, text=True, timeout=180, cwd=REPO, env=env)
    assert out.returncode == 0, out.stderr
    assert not image.exists() and "![trip_" not in (tmp_path / "metrics.md").read_text()
