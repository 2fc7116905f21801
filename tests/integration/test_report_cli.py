"""`feeding report` and `feeding render` as the user runs them, on partial, foreign and non-recordings:
exit 0 with notes where something was written, exit 2 with one line saying why where nothing could be,
never a traceback. Rendering is real (MUJOCO_GL=egl)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.writer import Writer

from tests.support import REPO
from tests.unit.test_report_inputs import foreign, recording

pytestmark = pytest.mark.integration


def feeding(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run(
        [sys.executable, "-m", "services.launcher", *args],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=REPO,
        env=env,
    )


def no_traceback(out: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in out.stderr and "Traceback" not in out.stdout, out.stderr


def test_report_of_joint_states_and_trips_without_the_rest_draws_the_trip(tmp_path: Path) -> None:
    """Joint states and safety status only: exit 0, the trip drawn, the missing keys noted in metrics.md."""
    path = recording(tmp_path / "run.mcap", frozenset({"joint_states", "safety_status"}))
    out = feeding("report", str(path), "--output", str(tmp_path / "report"))
    no_traceback(out)
    assert out.returncode == 0, out.stderr
    md = (tmp_path / "report" / "metrics.md").read_text()
    assert "no sim/truth/contacts in the recording" in md and "no sim/status in the recording" in md
    assert [p.name for p in (tmp_path / "report").glob("trip_*.png")] == ["trip_0003.000.png"]
    assert "notes on what the recording lacks" in out.stdout


def test_report_of_joint_states_without_safety_status_is_written(tmp_path: Path) -> None:
    """The reported ValueError: joint states but no safety status, trip drawing on, now exit 0 and a report."""
    path = recording(tmp_path / "run.mcap", frozenset({"joint_states"}))
    out = feeding("report", str(path), "--output", str(tmp_path / "report"))
    no_traceback(out)
    assert out.returncode == 0, out.stderr
    assert "no safety/status in the recording" in (tmp_path / "report" / "metrics.md").read_text()


def test_report_of_an_empty_and_a_foreign_mcap_exits_0_with_notes(tmp_path: Path) -> None:
    """A valid MCAP with no messages, and someone else's: exit 0, a report whose notes say what was there."""
    empty = tmp_path / "empty.mcap"
    with open(empty, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    for path, note in ((empty, "the recording holds no messages"), (foreign(tmp_path / "f.mcap"), "/pose (json)")):
        out = feeding("report", str(path), "--output", str(tmp_path / path.stem), "--no-render")
        no_traceback(out)
        assert out.returncode == 0, out.stderr
        assert note in (tmp_path / path.stem / "metrics.md").read_text()


@pytest.mark.parametrize(
    ("content", "reason"),
    [(b"", "is empty (0 bytes)"), (b"not a recording\n", "is not an MCAP file")],
    ids=["zero-bytes", "text"],
)
def test_no_mcap_at_all_exits_2_with_the_reason_and_writes_nothing(content: bytes, reason: str, tmp_path: Path) -> None:
    """Report and render of a path that is no MCAP: exit 2, one line naming the file and why, nothing written."""
    path = tmp_path / "run.mcap"
    path.write_bytes(content)
    runs = {
        "report": feeding("report", str(path), "--output", str(tmp_path / "out")),
        "render": feeding("render", str(path), "--at", "1", "--output", str(tmp_path / "out")),
    }
    for tool, out in runs.items():
        no_traceback(out)
        assert out.returncode == 2, (tool, out.stderr)
        assert out.stderr.startswith(f"feeding {tool}: {path}: {reason}") and out.stderr.count("\n") == 1, out.stderr
    assert not (tmp_path / "out").exists()


def test_render_of_a_partial_recording_draws_and_notes_the_missing_head(tmp_path: Path) -> None:
    """Joint states only: the frame asked for is drawn (exit 0), with a note that the head is at its rest."""
    path = recording(tmp_path / "run.mcap", frozenset({"joint_states"}))
    out = feeding(
        "render", str(path), "--at", "2.5", "--camera", "side", "--size", "160", "120", "--output", str(tmp_path)
    )
    no_traceback(out)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "scene_side_t0002.500.png").stat().st_size > 1000
    assert "note: no sim/truth/head in the recording: the head is drawn at its rest" in out.stderr


def test_render_of_a_recording_without_joint_states_exits_2_saying_so(tmp_path: Path) -> None:
    """A foreign MCAP (no joint states the stack can read): exit 2, the reason and what the file holds."""
    path = foreign(tmp_path / "f.mcap")
    out = feeding("render", str(path), "--at", "0", "--output", str(tmp_path / "out"))
    no_traceback(out)
    assert out.returncode == 2
    assert "holds no robot/joint_states to draw" in out.stderr and "/pose (json)" in out.stderr
    assert not (tmp_path / "out").exists()
