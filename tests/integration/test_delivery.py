"""Feeding a person who moves (issue 13) over real processes: the spoon follows the mouth, waits, resumes, gives up.

The whole stack runs as processes at real time: the sim (imperfections on), the IK service, the
perception stand-in (the default camera: 30 Hz, 60 ms late, 3 mm / 1 deg noise, dropouts), the
safety monitor, the recorder and the planner (give_up_s shortened to 8 s). The person's head
moves by sim/scene commands sent when the planner reaches near_person. Judged on the sim's
ground truth (sim/truth/head: the true mouth; robot/joint_states by FK: the true spoon tip),
which neither the planner nor the monitor reads:

- a drifting head: the spoon is delivered at the moved mouth (tip within 1.5 cm of the mouth
  target and within 5 degrees of level for 0.5 s), where the fixed waypoint would have missed;
- a head that turns away and back: the planner waits (saying so on planner/status), resumes, delivers;
- a head that turns away for good: the planner gives up, says why, and the spoon goes home;
- the report's dashboard draws the mouth target as it moved (from planner/status) against the true mouth.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.config import load_config
from common.keys import Keys
from common.messages import (
    HeadPose,
    JointState,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    SafetyStatus,
    SceneCommand,
)
from common.model import build_robot_model
from services.planner.path import tilt
from services.planner.segments import waypoint_pose
from services.planner.task import load_planner_config
from tests.integration.conftest import wait_alive
from tests.integration.test_safety import Timed, reset
from tests.support import REPO, ServiceProcess, wait_for

pytestmark = pytest.mark.integration
KEYS = Keys()
CFG = load_planner_config("config/feeding.toml")
ROBOT = build_robot_model(load_config())
AT_MOUTH = waypoint_pose(CFG.waypoints[CFG.index_of("at_mouth")])
REST_MOUTH = np.array([0.57, 0.0, 0.26])
GIVE_UP_S = 8.0
DELIVERED_M, LEVEL_DEG, HOLD_S = 0.015, 5.0, 0.5  # issue 13's delivery success


def _config(tmp: Path) -> Path:
    text = (REPO / "config" / "feeding.toml").read_text()
    text, n = re.subn(r"(?m)^give_up_s = [0-9.]+", f"give_up_s = {GIVE_UP_S}", text)
    assert n == 1
    path = tmp / "feeding.toml"
    path.write_text(text)
    return path


@dataclass
class Stack:
    bus: zenoh.Session
    procs: dict[str, ServiceProcess]
    streams: dict[str, Timed]
    mcap: Path

    def ask(self, command: str) -> PlannerReply | None:
        replies = list(self.bus.get(KEYS.planner_control, payload=PlannerCommand(command=command).encode(), timeout=5))
        if not replies or replies[0].ok is None:
            return None
        return PlannerReply.decode(replies[0].ok.payload.to_bytes())

    def control(self, command: str) -> PlannerReply:
        reply = self.ask(command)
        assert reply is not None, f"no reply to {command}"
        return reply

    def scene(self, cmd: SceneCommand) -> None:
        self.bus.put(KEYS.scene_command, cmd.encode())

    def status_since(self, t0: float) -> list[PlannerStatus]:
        return [m for _, m in self.streams["planner"].since(t0) if isinstance(m, PlannerStatus)]

    def run_cycle(self, at_near_person: SceneCommand | None, timeout: float = 120.0) -> tuple[float, PlannerStatus]:
        """Start a cycle, send ``at_near_person`` when the planner heads for near_person; the final status."""
        planner = self.procs["planner"]
        t0 = time.monotonic()
        reply = self.control("start")
        assert reply.ok, reply
        if at_near_person is not None:
            wait_alive(
                planner,
                lambda: any(s.waypoint == "near_person" and s.state == "running" for s in self.status_since(t0)),
                60,
                "the planner heading for near_person",
            )
            self.scene(at_near_person)
        final = wait_alive(
            planner,
            lambda: next((s for s in self.status_since(t0) if s.state in ("done", "aborted")), None),
            timeout,
            "the cycle to end",
        )
        return t0, final

    def rest_head(self) -> None:
        self.scene(SceneCommand(head_offset=(0.0, 0.0, 0.0), head_speed=0.1, head_yaw=0.0, head_yaw_speed=1.0))


@pytest.fixture(scope="module")
def stack(hub: str, logdir: Path, bus: zenoh.Session, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    config = str(_config(tmp_path_factory.mktemp("config")))
    mcap = logdir / "delivery.mcap"
    common = ["--config", config, "--connect", hub]
    procs = {
        "sim": ServiceProcess(
            "services.sim", ["--config", config, "--listen", hub, "--speed", "1", "--imperfect"], logdir, name="sim"
        )
    }
    streams = {
        k: Timed(bus, key)
        for k, key in (
            ("js", KEYS.joint_states),
            ("head", KEYS.truth_head),
            ("planner", KEYS.planner_status),
            ("safety", KEYS.safety_status),
        )
    }
    try:
        wait_alive(procs["sim"], lambda: streams["js"].count() > 0, 60, "joint states")
        procs["recorder"] = ServiceProcess("services.recorder", [*common, "--output", str(mcap)], logdir)
        procs["ik"] = ServiceProcess("services.ik", common, logdir)
        procs["perception"] = ServiceProcess("services.perception", common, logdir)
        procs["safety"] = ServiceProcess("services.safety", common, logdir)
        procs["planner"] = ServiceProcess("services.planner", common, logdir)
        st = Stack(bus, procs, streams, mcap)
        wait_alive(procs["planner"], lambda: streams["planner"].count() > 0, 60, "planner/status")
        wait_alive(procs["planner"], lambda: st.ask("status") is not None, 30, "planner/control")
        wait_alive(procs["ik"], lambda: any(True for _ in bus.get(KEYS.ik_fk, payload=b"ping", timeout=1.0)), 60, "IK")
        wait_alive(
            procs["safety"],
            lambda: any(isinstance(m, SafetyStatus) and m.state == "ok" for m in streams["safety"].snapshot()),
            60,
            "safety ok",
        )
        yield st
    finally:
        for name in ("planner", "safety", "perception", "ik", "recorder", "sim"):
            if name in procs:
                procs[name].stop()
        for c in streams.values():
            c.close()


def _tip(js: JointState) -> tuple[np.ndarray, float]:
    pose = ROBOT.frame_pose(ROBOT.new_data(), np.array(js.position))
    return pose.translation.copy(), math.degrees(tilt(pose.rotation))


def _delivery(stack: Stack, t0: float) -> tuple[float, float]:
    """The longest time (s) the true tip stayed within 1.5 cm of the true mouth target and 5 deg of level, and the
    largest distance (m) the true mouth moved from rest, since wall time ``t0``."""
    heads = [(m.stamp_ns, m) for _, m in stack.streams["head"].since(t0) if isinstance(m, HeadPose) and m.mouth]
    states = [m for _, m in stack.streams["js"].since(t0) if isinstance(m, JointState)]
    stamps = np.array([s for s, _ in heads])
    offset = AT_MOUTH.translation - REST_MOUTH  # at_mouth from the resting mouth (2 cm out along -x)
    best = run = 0.0
    last = None
    moved = 0.0
    for js in states[::5]:  # 50 Hz
        i = int(np.searchsorted(stamps, js.stamp_ns, side="right")) - 1
        if i < 0:
            continue
        h = heads[i][1]
        f = np.array([h.facing[0], h.facing[1], 0.0])
        f /= np.linalg.norm(f)
        target = np.array(h.mouth) + f * abs(offset[0])  # out along the facing, as the planner carries it
        moved = max(moved, float(np.linalg.norm(np.array(h.mouth) - REST_MOUTH)))
        tip, tilt_deg = _tip(js)
        ok = float(np.linalg.norm(tip - target)) <= DELIVERED_M and tilt_deg <= LEVEL_DEG
        t = js.stamp_ns * 1e-9
        run = run + (t - last) if ok and last is not None else 0.0
        best = max(best, run)
        last = t if ok else None
    return best, moved


def _trips(stack: Stack, t0: float) -> list[str]:
    return [
        m.reason for _, m in stack.streams["safety"].since(t0) if isinstance(m, SafetyStatus) and m.state == "tripped"
    ]


def test_a_drifting_head_still_gets_the_spoon_at_its_mouth(stack: Stack) -> None:
    t0, final = stack.run_cycle(SceneCommand(head_motion="drift", head_motion_seed=4))
    try:
        assert final.state == "done", f"{final}\n{stack.procs['planner'].log()[-3000:]}"
        held, moved = _delivery(stack, t0)
        assert moved > DELIVERED_M, f"the mouth moved only {moved * 100:.1f} cm: this drift proves nothing"
        assert held >= HOLD_S, f"delivered for {held:.2f} s (the mouth moved {moved * 100:.1f} cm)"
        assert not _trips(stack, t0)
    finally:
        stack.rest_head()


def test_a_head_turned_away_makes_the_planner_wait_then_resume(stack: Stack) -> None:
    t0, final = stack.run_cycle(SceneCommand(head_motion="turn_away", head_motion_seed=2))
    try:
        waits = [s.waiting for s in stack.status_since(t0) if s.waiting]
        assert any("face the spoon" in w for w in waits), f"never waited for the face: {sorted(set(waits))[:5]}"
        assert final.state == "done", f"{final}\n{stack.procs['planner'].log()[-3000:]}"
        held, _ = _delivery(stack, t0)
        assert held >= HOLD_S, f"delivered for {held:.2f} s after the turn"
        assert not _trips(stack, t0)
    finally:
        stack.rest_head()


def test_a_head_that_turns_away_for_good_ends_in_a_safe_retreat_with_a_reason(stack: Stack) -> None:
    t0, final = stack.run_cycle(SceneCommand(head_yaw=1.3, head_yaw_speed=1.0))
    try:
        assert final.state == "aborted" and final.reason.startswith("gave up after waiting"), final
        assert "face the spoon" in final.reason and final.reason.endswith("the arm is home"), final.reason
        js = stack.streams["js"].last()
        assert isinstance(js, JointState)
        home = np.array(load_config().sim.initial_positions)
        assert np.max(np.abs(np.array(js.position) - home)) < 0.002  # the spoon went home
        assert not _trips(stack, t0)
    finally:
        stack.rest_head()
        if _trips(stack, t0):
            reset(stack.bus)


def test_the_dashboard_shows_the_mouth_target_as_it_moved(stack: Stack, tmp_path: Path) -> None:
    """The drift test's recording: planner/status carried the target along with the mouth, and the dashboard draws
    both (its last panel)."""
    from services.recorder.files import read_cut_messages
    from services.report import write_report

    wait_for(lambda: stack.mcap.exists() and stack.mcap.stat().st_size > 0, 10, "the recording")
    with open(stack.mcap, "rb") as f:
        msgs = read_cut_messages(f)
    targets = [m for m in msgs if m.topic == KEYS.planner_status]
    from common.messages import decode_any

    moved = [decode_any(m.data) for m in targets]
    ys = [s.mouth_target[1] for s in moved if isinstance(s, PlannerStatus) and s.mouth_target is not None]
    assert ys and max(ys) - min(ys) > 0.01, "the target never moved sideways with the drifting mouth"
    out, _ = write_report(stack.mcap, tmp_path / "report")
    png = out / "dashboard.png"
    assert png.exists() and png.stat().st_size > 50_000
