"""`feeding demo` as a user runs it: the feeding cycle, the recording, Ctrl-C, a dying child, nothing left behind."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from common.recording.files import is_finished, recording_info
from tests.support import REPO, wait_for

pytestmark = pytest.mark.integration


class DemoRun:
    """The demo CLI as a subprocess, its output collected line by line."""

    def __init__(self, runs: Path, *extra: str) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services.launcher", "demo", "--runs", str(runs), *extra],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def text(self) -> str:
        return "\n".join(self.lines)

    def wait_text(self, needle: str, timeout: float, what: str) -> None:
        """Wait for ``needle`` in the output; fail at once, with the output, if the demo exits first."""

        def seen() -> bool:
            if needle in self.text():
                return True
            if self.proc.poll() is not None:
                self._reader.join(5)
                if needle in self.text():
                    return True
                raise AssertionError(f"the demo exited ({self.proc.returncode}) before {what}:\n{self.text()}")
            return False

        try:
            wait_for(seen, timeout, what)
        except AssertionError as exc:
            if "timed out" in str(exc):
                raise AssertionError(f"{exc}; the demo printed:\n{self.text()}") from None
            raise

    def endpoint(self) -> str:
        m = wait_for(
            lambda: re.search(r"(?:Zenoh peers|clients of the router) on ((?:tcp|tls)/\S+)\)", self.text()),
            60,
            "services up",
        )
        return m.group(1)

    def finish(self, timeout: float = 120) -> int:
        try:
            return self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
            self._reader.join(5)


def processes_with(needle: str) -> list[int]:
    """Pids of live processes whose command line contains ``needle``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if needle in cmd and state != "Z":
            pids.append(int(entry.name))
    return pids


def run_dir(demo: DemoRun) -> Path:
    m = re.search(r"run directory (\S+)", demo.text())
    assert m, demo.text()
    return Path(m.group(1))


def test_demo_runs_the_job_and_records_it(tmp_path: Path) -> None:
    """The planner's whole cycle runs, every waypoint within 5 mm / 1°, the MCAP is finished, no child is left."""
    demo = DemoRun(tmp_path, "--speed", "1")  # real time: the safety monitor checks every joint state
    endpoint = demo.endpoint()
    rc = demo.finish()
    out = demo.text()
    assert rc == 0, out
    assert "demo finished: the arm is back home" in out
    segments = re.findall(r"^\[(\d)/(\d)\] .* reached, error ([0-9.]+) mm ([0-9.]+)°$", out, flags=re.M)
    assert len(segments) == int(segments[0][1]) == 8
    assert all(float(mm) < 5.0 and float(deg) < 1.0 for _, _, mm, deg in segments)
    assert re.search(r"^  contacts +0 samples with contact", out, flags=re.M), out
    assert re.search(r"^  safety trips +0 ", out, flags=re.M), out
    assert "| Safety violations (trips) | 0 | 0 | = 0 | pass |" in out  # the report's table, printed at the end
    assert (run_dir(demo) / "dashboard.png").exists() and (run_dir(demo) / "metrics.json").exists()
    mcap = run_dir(demo) / "run.mcap"
    assert is_finished(mcap)
    topics = set(recording_info(mcap).raw_topics)
    assert {
        "robot/joint_states",
        "robot/trajectory",
        "sim/truth/contacts",
        "sim/truth/head",
        "perception/person",  # the stand-in ran, and the monitor had its frames
        "sim/status",
        "planner/status",
        "safety/status",
        "ik/status",  # the IK service's counters: the report's IK calls and failures
    } <= topics
    assert processes_with(endpoint) == []


def test_ctrl_c_stops_every_child_cleanly(tmp_path: Path) -> None:
    """SIGINT mid-job: the demo exits 130, the recording is finished, no process is left behind."""
    demo = DemoRun(tmp_path, "--speed", "1")
    endpoint = demo.endpoint()
    demo.wait_text("[1/", 60, "the first segment")
    os.killpg(demo.proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    rc = demo.finish(timeout=30)
    assert rc == 130, demo.text()
    assert "interrupted: stopping every service" in demo.text()
    assert is_finished(run_dir(demo) / "run.mcap")
    assert processes_with(endpoint) == []


def test_a_dying_child_stops_the_demo_with_its_error(tmp_path: Path) -> None:
    """When the sim is killed, the demo stops with the sim's failure and stops the others."""
    demo = DemoRun(tmp_path, "--speed", "1")
    endpoint = demo.endpoint()
    demo.wait_text("[1/", 60, "the first segment")
    sims = [p for p in processes_with(endpoint) if "services.sim" in Path(f"/proc/{p}/cmdline").read_text()]
    assert len(sims) == 1
    os.kill(sims[0], signal.SIGKILL)
    rc = demo.finish(timeout=30)
    assert rc == 1, demo.text()
    assert "sim exited with code -9" in demo.text(), demo.text()
    assert processes_with(endpoint) == [], demo.text()


def test_demo_through_a_router(tmp_path: Path) -> None:
    """--router: a Python Zenoh router and every service as its client; the cycle runs the same."""
    demo = DemoRun(tmp_path, "--router", "--no-safety", "--speed", "max")
    endpoint = demo.endpoint()
    rc = demo.finish()
    out = demo.text()
    assert rc == 0, out
    assert "clients of the router on" in out and "--no-safety" in out
    assert "demo finished: the arm is back home" in out
    assert len(re.findall(r"^\[\d/8\] .* reached", out, flags=re.M)) == 8
    assert "zenoh router listening" in (run_dir(demo) / "logs" / "router.log").read_text()
    assert "zenoh client session open" in (run_dir(demo) / "logs" / "sim.log").read_text()
    assert processes_with(endpoint) == []


def test_demo_secure(tmp_path: Path) -> None:
    """--secure: TLS, a credential per service and the router's access control; the whole cycle runs with the
    safety monitor at real time, recorded and reported as usual, and every service was a client of the router."""
    demo = DemoRun(tmp_path, "--secure", "--speed", "1")
    endpoint = demo.endpoint()
    rc = demo.finish(timeout=240)
    out = demo.text()
    assert rc == 0, out
    assert endpoint.startswith("tls/") and "secure: each service has its own credential" in out
    assert "demo finished: the arm is back home" in out
    assert len(re.findall(r"^\[\d/8\] .* reached", out, flags=re.M)) == 8
    assert re.search(r"^  safety trips +0 ", out, flags=re.M), out
    assert "| Safety violations (trips) | 0 | 0 | = 0 | pass |" in out
    run = run_dir(demo)
    assert is_finished(run / "run.mcap")
    assert {"robot/trajectory", "safety/status", "sim/status", "perception/person"} <= set(
        recording_info(run / "run.mcap").raw_topics
    )
    for name in ("sim", "recorder", "ik", "perception", "planner", "safety"):
        log = (run / "logs" / f"{name}.log").read_text()
        assert 'zenoh client session open (listen=[] connect=["tls/' in log, f"{name}: {log[-2000:]}"
    secure = run / "secure"
    assert (secure / "router" / "users.txt").stat().st_mode & 0o077 == 0
    assert processes_with(str(secure)) == []
