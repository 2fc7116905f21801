"""`feeding demo` as a user runs it: the feeding cycle, the recording, Ctrl-C, a dying child, nothing left behind.

The demo runs the secure deployment unless told --insecure. TestBesideTheDefaultDemo acts beside `feeding demo --app`
as a stranger with no credentials and with the app's credential (with test_secure.py's helpers: a forbidden act is
followed by an allowed motion, so "it never arrived" is read off the bus); the last test shows the same stranger
reading and moving the arm beside `--insecure`, so the check can fail.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import threading
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.messages import SafetyStatus
from common.recording.files import is_finished, recording_info
from services.app.web import OPEN_BUS_HIDDEN
from services.launcher.policy import APP, OBSERVER
from services.launcher.secure import Deployment, SecureSpec
from tests.integration.test_secure import (
    KEYS,
    STALE_AFTER_S,
    config_of,
    latest_q,
    move_allowed,
    statuses_since,
    trajectory,
)
from tests.support import REPO, Collector, config_with_stale_after, free_port, wait_for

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


def children(demo: DemoRun, endpoint: str) -> list[int]:
    """Pids of the demo's children still alive: in the secure deployment each names its credential under the run's
    secure/ folder on its command line, on the open bus each names the endpoint."""
    return processes_with(str(run_dir(demo) / "secure") if endpoint.startswith("tls/") else endpoint)


def test_demo_runs_the_job_and_records_it_in_the_secure_deployment(tmp_path: Path) -> None:
    """With no option: the secure deployment (TLS, a credential per service, the router's access control), the
    planner's whole cycle, every waypoint within 5 mm / 1°, the report, the MCAP finished, no child left."""
    demo = DemoRun(tmp_path, "--speed", "1")  # real time: the safety monitor checks every joint state
    endpoint = demo.endpoint()
    rc = demo.finish(timeout=240)
    out = demo.text()
    assert rc == 0, out
    assert endpoint.startswith("tls/") and "secure: each service has its own credential" in out, out
    assert "--insecure" not in out, out
    assert re.search(r"^  wall time +start-up [0-9.]+ s .* cycle [0-9.]+ s .* secure deployment$", out, flags=re.M)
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
    run = run_dir(demo)
    for name in ("sim", "recorder", "ik", "perception", "planner", "safety"):
        log = (run / "logs" / f"{name}.log").read_text()
        assert 'zenoh client session open (listen=[] connect=["tls/' in log, f"{name}: {log[-2000:]}"
    assert (run / "secure" / "router" / "users.txt").stat().st_mode & 0o077 == 0
    assert "services up:" in (run / "logs" / "demo.log").read_text()  # the demo's own words, stamped
    assert children(demo, endpoint) == []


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
    assert children(demo, endpoint) == []


def test_a_dying_child_stops_the_demo_with_its_error(tmp_path: Path) -> None:
    """When the sim is killed, the demo stops with the sim's failure and stops the others."""
    demo = DemoRun(tmp_path, "--speed", "1")
    endpoint = demo.endpoint()
    demo.wait_text("[1/", 60, "the first segment")
    sims = [p for p in children(demo, endpoint) if "services.sim" in Path(f"/proc/{p}/cmdline").read_text()]
    assert len(sims) == 1, f"expected one sim among the demo's children: {sims}"
    os.kill(sims[0], signal.SIGKILL)
    rc = demo.finish(timeout=30)
    assert rc == 1, demo.text()
    assert "sim exited with code -9" in demo.text(), demo.text()
    assert children(demo, endpoint) == [], demo.text()


def test_demo_through_an_open_router_says_that_anyone_can_move_the_arm(tmp_path: Path) -> None:
    """--insecure --router: a Python Zenoh router without credentials and every service as its client; the cycle
    runs the same, and the demo says at start, on stdout and in logs/demo.log, that anyone can move the arm."""
    demo = DemoRun(tmp_path, "--insecure", "--router", "--no-safety", "--speed", "max")
    endpoint = demo.endpoint()
    rc = demo.finish()
    out = demo.text()
    assert rc == 0, out
    assert endpoint.startswith("tcp/") and "clients of the router on" in out and "--no-safety" in out
    warning = f"WARNING: --insecure: the open bus on {endpoint}"
    assert warning in out.split("services up", 1)[0] and "any process that can reach the bus can" in out, out
    assert warning in (run_dir(demo) / "logs" / "demo.log").read_text()
    assert "open bus through a router (--insecure --router)" in out
    assert "demo finished: the arm is back home" in out
    assert len(re.findall(r"^\[\d/8\] .* reached", out, flags=re.M)) == 8
    assert "zenoh router listening" in (run_dir(demo) / "logs" / "router.log").read_text()
    assert "zenoh client session open" in (run_dir(demo) / "logs" / "sim.log").read_text()
    assert children(demo, endpoint) == []


@dataclass
class DemoBeside:
    """A running `feeding demo --app`: its printed endpoint, run directory and page, and the test's sessions."""

    demo: DemoRun
    endpoint: str
    run: Path
    page: str  # the app's URL
    sessions: dict[str, zenoh.Session]
    cols: dict[str, Collector]

    @property
    def port(self) -> int:
        return int(self.endpoint.rsplit(":", 1)[1])


class DemoAlive:
    """The demo as check_alive sees a process (cols["procs"])."""

    name = "feeding demo"

    def __init__(self, demo: DemoRun) -> None:
        self.demo = demo

    def alive(self) -> bool:
        return self.demo.proc.poll() is None

    def log(self) -> str:
        return self.demo.text()


def get_page(url: str) -> str:
    """The app's page, once it serves (the demo prints its URL as it starts the app)."""

    def fetch() -> str | None:
        try:
            with urllib.request.urlopen(url, timeout=2.0) as r:
                return r.read().decode()
        except OSError:
            return None

    return wait_for(fetch, 60, f"the app's page at {url} (see the run's logs/app.log)", interval=0.2)


def start_demo(tmp: Path, *flags: str) -> DemoBeside:
    """`feeding demo --app PORT FLAGS` (the monitor allowing 0.3 s stale, as above), once its services are up and it
    has started the app."""
    config = config_with_stale_after(tmp, STALE_AFTER_S)
    demo = DemoRun(tmp / "runs", "--app", str(free_port()), "--config", str(config), *flags)
    try:
        endpoint = demo.endpoint()
        demo.wait_text("feeding app: open ", 60, "the demo starting the app")
        page = re.search(r"feeding app: open (http://\S+/)", demo.text())
        assert page, demo.text()
        return DemoBeside(demo, endpoint, run_dir(demo), page.group(1), {}, {})
    except BaseException:
        stop_demo(demo)
        raise


def stop_demo(demo: DemoRun) -> None:
    """Ctrl-C, as a user stops `feeding demo --app`; it then writes its report."""
    if demo.proc.poll() is None:
        os.killpg(demo.proc.pid, signal.SIGINT)
    demo.finish(timeout=120)


def watch(b: DemoBeside, watcher: zenoh.Session) -> None:
    """Collectors of joint states, sim status and safety status on ``watcher``; once joint states and an ok arrive."""
    b.cols.update(
        js=Collector(watcher, KEYS.joint_states),
        status=Collector(watcher, KEYS.sim_status),
        safety=Collector(watcher, KEYS.safety_status),
    )
    b.cols["procs"] = [DemoAlive(b.demo)]  # type: ignore[assignment]
    wait_for(lambda: b.cols["js"].count() > 5, 30, "joint states at the test's watcher (see the run's logs/)")
    wait_for(
        lambda: any(getattr(m, "state", "") == "ok" for m in b.cols["safety"].snapshot()),
        30,
        "the safety monitor's ok (see the run's logs/safety.log)",
    )


def close(b: DemoBeside) -> None:
    for c in b.cols.values():
        if isinstance(c, Collector):
            c.close()
    for session in b.sessions.values():
        session.close()


def stranger_config(endpoint: str, mode: str) -> zenoh.Config:
    """A Zenoh session with no credentials, as anyone on the machine can open: the demo's printed endpoint, the same
    port over plain tcp, multicast scouting on."""
    port = endpoint.rsplit(":", 1)[1]
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint, f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "true")
    if mode == "peer":
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    return conf


@pytest.fixture(scope="class")
def default_demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoBeside]:
    """`feeding demo --app PORT` with no option about the bus, for one class's tests (stopped before the next demo
    starts: two stacks on two cores starve each other); the test watches with the observer credential the demo
    wrote into its run directory, and acts with the planner's (the allowed sentinel motion) and the app's."""
    b = start_demo(tmp_path_factory.mktemp("default_demo"))
    try:
        dep = Deployment(b.run / "secure", SecureSpec(port=b.port))
        for name in (OBSERVER, "planner", APP):
            b.sessions[name] = zenoh.open(config_of(dep, name))
        watch(b, b.sessions[OBSERVER])
        yield b
    finally:
        close(b)
        stop_demo(b.demo)
        assert children(b.demo, b.endpoint) == [], b.demo.text()


class TestBesideTheDefaultDemo:
    """`feeding demo --app` with no option: the secure deployment, and what a session beside it may do."""

    def test_it_runs_the_secure_deployment_and_its_page_warns_of_nothing(self, default_demo: DemoBeside) -> None:
        """No option: the demo prints a TLS endpoint and its credentials' folder, warns of no open bus, and the app's
        page keeps its open-bus banner hidden."""
        out = default_demo.demo.text()
        assert default_demo.endpoint.startswith("tls/"), out
        assert "secure: each service has its own credential" in out and "--insecure" not in out, out
        assert OPEN_BUS_HIDDEN in get_page(default_demo.page)
        assert "--insecure" not in (default_demo.run / "logs" / "demo.log").read_text()

    @pytest.mark.parametrize("mode", ["peer", "client"])
    def test_a_session_without_credentials_reads_nothing_and_moves_nothing(
        self, default_demo: DemoBeside, mode: str
    ) -> None:
        """A session with no credentials on the printed endpoint (and plain tcp on its port, and multicast scouting)
        fails to open (a client) or opens linked to nothing (a peer): its subscriber on every key gets none of the
        joint states and heartbeats the observer gets meanwhile, and its trajectories on robot/trajectory and
        safety/trajectory and its copy of the monitor's heartbeat with one reset more never reach the sim: the
        planner's motion sent after them runs to its end, the arm moves only as the planner said, the monitor stays
        the only one and counts no reset."""
        b = default_demo
        conf = stranger_config(b.endpoint, mode)
        if mode == "client":
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                zenoh.open(conf)
            return
        stranger = zenoh.open(conf)
        got: list[tuple[str, bytes]] = []
        try:
            tap = stranger.declare_subscriber(
                KEYS.everything, lambda sample: got.append((str(sample.key_expr), sample.payload.to_bytes()))
            )
            real = b.cols["safety"].last()
            assert isinstance(real, SafetyStatus) and real.instance
            n_status, n_js, n_safety = b.cols["status"].count(), b.cols["js"].count(), b.cols["safety"].count()
            q0 = latest_q(b.cols)
            forged = trajectory("forged-no-credentials", q0 + 0.6, 1.0).encode()  # the 0.6 rad on the open bus
            beat = dataclasses.replace(real, resets=real.resets + 1, seq=real.seq + 1).encode()  # one reset more
            sent = {(KEYS.trajectory, forged), (KEYS.safety_trajectory, forged), (KEYS.safety_status, beat)}
            for key, payload in sent:
                stranger.put(key, payload)
            move_allowed(b.cols, b.sessions["planner"], "after-no-credentials")
            links = [*stranger.info.routers_zid(), *stranger.info.peers_zid()]
            tap.undeclare()
        finally:
            stranger.close()
        assert b.cols["js"].count() - n_js > 100  # the observer got joint states all along (250 Hz, >= 0.6 s)
        # A session gets its own puts locally, without any link: only what came from elsewhere counts.
        received = sorted({key for key, payload in got if (key, payload) not in sent})
        assert received == [], f"the stranger received samples from the bus on {received[:5]}"
        assert links == [], f"the stranger's session is linked to {links}"
        assert not [s for s in statuses_since(b.cols, n_status) if s.trajectory_id.startswith("forged")]
        arm = np.abs(latest_q(b.cols)[1:] - q0[1:]).max()  # the planner's sentinel turns joint 0 only
        assert arm < 2e-3, f"joints 1-5 moved {arm:.4f} rad"
        beats = [m for m in b.cols["safety"].snapshot()[n_safety:] if isinstance(m, SafetyStatus)]
        assert beats and {m.instance for m in beats} == {real.instance}
        assert {m.resets for m in beats} == {real.resets}, "a reset was counted"

    def test_the_apps_credential_cannot_move_the_arm_or_reset(self, default_demo: DemoBeside) -> None:
        """The app credential the default demo generated: its trajectories on robot/trajectory and safety/trajectory
        never reach the sim (the planner's motion after them runs, the arm moves only as the planner said), and its
        get on safety/reset is granted by nobody and counts no reset."""
        b = default_demo
        app = b.sessions[APP]
        n_status, n_safety = b.cols["status"].count(), b.cols["safety"].count()
        before = b.cols["safety"].last()
        assert isinstance(before, SafetyStatus)
        q0 = latest_q(b.cols)
        forged = trajectory("forged-app", q0 + 0.3, 1.0)
        app.put(KEYS.trajectory, forged.encode())
        app.put(KEYS.safety_trajectory, forged.encode())
        replies = list(app.get(KEYS.safety_reset, timeout=2.0))
        move_allowed(b.cols, b.sessions["planner"], "after-the-apps-forgery")
        assert not [r for r in replies if r.ok is not None], "the app's credential got a reset granted"
        assert not [s for s in statuses_since(b.cols, n_status) if s.trajectory_id.startswith("forged")]
        arm = np.abs(latest_q(b.cols)[1:] - q0[1:]).max()
        assert arm < 2e-3, f"joints 1-5 moved {arm:.4f} rad"
        beats = [m for m in b.cols["safety"].snapshot()[n_safety:] if isinstance(m, SafetyStatus)]
        assert beats and {m.resets for m in beats} == {before.resets}, "a reset was counted"


def test_beside_the_insecure_demo_the_same_stranger_reads_and_moves_the_arm(tmp_path: Path) -> None:
    """The check above can fail: with --insecure the demo, its log and its page say that anyone on the bus can move
    the arm, and the same credential-less peer session reads the joint states and moves the arm by a put on
    robot/trajectory."""
    b = start_demo(tmp_path, "--insecure")
    try:
        out = b.demo.text()
        warning = f"WARNING: --insecure: the open bus on {b.endpoint}"
        assert b.endpoint.startswith("tcp/") and warning in out, out
        assert "any process that can reach the bus can read every key and move the arm" in out, out
        assert warning in (b.run / "logs" / "demo.log").read_text()
        page = get_page(b.page)
        assert OPEN_BUS_HIDDEN not in page and OPEN_BUS_HIDDEN.replace(" hidden>", ">") in page
        assert "Any process that can reach the bus can move the arm" in page
        assert "the open bus (--insecure)" in (b.run / "logs" / "app.log").read_text()
        b.sessions["stranger"] = zenoh.open(stranger_config(b.endpoint, "peer"))
        watch(b, b.sessions["stranger"])  # it reads the joint states and the monitor's heartbeat
        move_allowed(b.cols, b.sessions["stranger"], "stranger-on-the-open-bus")  # and the sim runs its motion
    finally:
        close(b)
        stop_demo(b.demo)
    assert children(b.demo, b.endpoint) == [], b.demo.text()
