"""The planner as a process with the real sim (--speed 2) and IK service: the cycle, the strategies, safety, IK loss.

Everything asserted is seen on the bus: planner/status, robot/trajectory,
robot/joint_states (the *actual* poses, by FK), sim/status, sim/truth/contacts.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.config import load_config
from common.keys import Keys
from common.messages import (
    Contacts,
    ErrorReport,
    JointState,
    JointTrajectory,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    SafetyStatus,
    SimStatus,
    decode_any,
)
from common.model import build_robot_model
from common.session import ik_answers
from services.planner.path import line_deviation, tilt, waypoint_errors
from services.planner.segments import waypoint_pose
from services.planner.task import load_planner_config
from tests.integration.conftest import wait_alive
from tests.support import Collector, ServiceProcess, wait_for

pytestmark = pytest.mark.integration

KEYS = Keys()
CFG = load_planner_config("config/feeding.toml")
ROBOT = build_robot_model(load_config())
FEEDING = [i for i, w in enumerate(CFG.waypoints) if w.mode == "lin"]  # the hybrid's LIN (feeding) segments


@dataclass
class Stack:
    hub: str
    logdir: Path
    bus: zenoh.Session
    sim: ServiceProcess
    ik: ServiceProcess
    status: Collector
    trajectories: Collector
    joints: Collector
    contacts: Collector
    sim_status: Collector
    errors: Collector

    def planner(self, *extra: str, name: str = "planner") -> ServiceProcess:
        n = self.status.count()
        # No safety service runs here (FakeSafety stands in where one is needed).
        args = ["--connect", self.hub, "--no-require-safety", *extra]
        proc = ServiceProcess("services.planner", args, self.logdir, name=name)
        wait_alive(proc, lambda: self.control_reply("status") is not None, 30, "planner/control")
        # From now on the latest planner/status is this planner's (the previous one has exited).
        wait_alive(proc, lambda: self.status.count() > n and self.last_status(), 10, "its first status")
        return proc

    def joint_state_since(self, stamp_ns: int) -> JointState:
        """The newest joint state once this test has one from sim time ``stamp_ns`` on: a status from another
        service may be ahead of our own joint_states subscriber on a busy machine."""
        js = wait_for(
            lambda: (j := self.joints.last()) is not None and j.stamp_ns >= stamp_ns and j,  # type: ignore[attr-defined]
            10,
            f"a joint state from sim time {stamp_ns * 1e-9:.3f} s",
        )
        assert isinstance(js, JointState)
        return js

    def ik_answers(self) -> bool:
        """The IK queryable serves (any reply, even an error to a bad payload)."""
        return ik_answers(self.bus, KEYS.ik_fk, 1.0)

    def control_reply(self, command: str, cycles: int = 0) -> PlannerReply | None:
        payload = PlannerCommand(command=command, cycles=cycles).encode()
        for reply in self.bus.get(KEYS.planner_control, payload=payload, timeout=2.0):
            if reply.ok is not None:
                msg = decode_any(reply.ok.payload.to_bytes())
                assert isinstance(msg, PlannerReply)
                return msg
        return None

    def control(self, command: str, cycles: int = 0) -> PlannerReply:
        reply = self.control_reply(command, cycles)
        assert reply is not None, f"no reply to {command}"
        return reply

    def last_status(self) -> PlannerStatus | None:
        msg = self.status.last()
        return msg if isinstance(msg, PlannerStatus) else None

    def wait_state(self, proc: ServiceProcess, states: tuple[str, ...], timeout: float) -> PlannerStatus:
        def check() -> PlannerStatus | None:
            st = self.last_status()
            return st if st is not None and st.state in states else None

        return wait_alive(proc, check, timeout, f"planner state in {states}")  # type: ignore[no-any-return]

    def mark(self) -> tuple[int, int, int]:
        return self.trajectories.count(), self.joints.count(), self.contacts.count()


@pytest.fixture(scope="module")
def stack(hub: str, logdir: Path, bus: zenoh.Session) -> Iterator[Stack]:
    # At 2x: the mouth follower plans its motions as the sim goes (issue 13), and at 8x on two cores the planner
    # and the camera stand-in fell behind the sim (a motion took up to 2 s of sim time to plan).
    sim = ServiceProcess("services.sim", ["--listen", hub, "--speed", "2", "--no-require-safety"], logdir, name="sim")
    ik = ServiceProcess("services.ik", ["--connect", hub], logdir, name="ik")
    # The mouth-frame waypoints follow the perceived mouth: a perfect camera on a still head keeps them where
    # they are configured, which is what these tests measure against (issue 13's following: test_delivery.py).
    perception = ServiceProcess(
        "services.perception",
        ["--connect", hub, "--noise", "0", "--orientation-noise", "0", "--dropout", "0"],
        logdir,
        name="perception",
    )
    st = Stack(
        hub,
        logdir,
        bus,
        sim,
        ik,
        Collector(bus, KEYS.planner_status),
        Collector(bus, KEYS.trajectory),
        Collector(bus, KEYS.joint_states),
        Collector(bus, KEYS.truth_contacts),
        Collector(bus, KEYS.sim_status),
        Collector(bus, KEYS.errors("planner")),
    )
    try:
        wait_alive(sim, lambda: st.joints.count() > 0, 30, "joint states")
        yield st
    finally:
        for c in (st.status, st.trajectories, st.joints, st.contacts, st.sim_status, st.errors):
            c.close()
        ik.stop()
        st.ik.stop()  # the one restarted after the killed-IK test, if any
        perception.stop()
        sim.stop()


@dataclass
class CycleMeasure:
    errors: dict[str, tuple[float, float]]  # waypoint -> (position m, orientation rad) on the actual pose
    max_tilt: dict[str, float]  # feeding waypoint -> rad, actual poses during its segment
    deviation: dict[str, float]  # feeding waypoint -> m from the straight line, actual poses
    max_contact: float  # N
    sources: set[str]


def measure(stack: Stack, mark: tuple[int, int, int], final: PlannerStatus) -> CycleMeasure:
    """Per waypoint: the actual pose when the next segment was sent (or at the end), from joint_states by FK.

    Waits until this test has the joint states the planner judged ``final`` on: on a busy machine
    our subscriber may run behind the planner's, and the last pose would be one from before the end."""
    stack.joint_state_since(final.stamp_ns)
    trajs = [m for m in stack.trajectories.snapshot()[mark[0] :] if isinstance(m, JointTrajectory)]
    segs = [t for t in trajs if t.source == "planner" and t.phase != "hold"]
    joints = [m for m in stack.joints.snapshot()[mark[1] :] if isinstance(m, JointState)]
    contacts = [m for m in stack.contacts.snapshot()[mark[2] :] if isinstance(m, Contacts)]
    data = ROBOT.new_data()
    stamps = np.array([j.stamp_ns for j in joints])

    def poses(t0: int, t1: int) -> list:  # type: ignore[type-arg]
        sel = [j for j, s in zip(joints, stamps, strict=True) if t0 <= s < t1]
        return [ROBOT.frame_pose(data, np.array(j.position)).copy() for j in sel]

    errors, tilts, deviation = {}, {}, {}
    for k, seg in enumerate(segs):
        end = segs[k + 1].stamp_ns if k + 1 < len(segs) else int(stamps[-1]) + 1
        actual = poses(seg.stamp_ns, end)
        target = waypoint_pose(CFG.waypoints[CFG.index_of(seg.waypoint)])
        errors[seg.waypoint] = waypoint_errors(actual[-1], target)
        index = CFG.index_of(seg.waypoint)
        if index in FEEDING:
            start = waypoint_pose(CFG.waypoints[index - 1]).translation
            tilts[seg.waypoint] = max(tilt(p.rotation) for p in actual)
            pts = np.array([p.translation for p in actual])
            deviation[seg.waypoint] = line_deviation(pts, start, target.translation)
    return CycleMeasure(
        errors, tilts, deviation, max((c.max_n for c in contacts), default=0.0), {t.source for t in trajs}
    )


@pytest.fixture(scope="module")
def hybrid(stack: Stack) -> Iterator[CycleMeasure]:
    """One hybrid cycle, started on planner/control."""
    planner = stack.planner()
    try:
        mark = stack.mark()
        reply = stack.control("start", cycles=1)
        assert reply.ok and reply.state == "running", reply
        final = stack.wait_state(planner, ("done", "aborted", "fault"), 60)
        assert final.state == "done", f"{final}\n{planner.log()[-3000:]}"
        assert final.reached == len(CFG.waypoints)
        result = measure(stack, mark, final)
    finally:
        planner.stop()  # before the other tests start their own planner
    yield result


def test_hybrid_cycle_reaches_every_waypoint(hybrid: CycleMeasure) -> None:
    """Every one of the eight waypoints is reached within 5 mm and 1° on the actual pose, without any contact."""
    assert list(hybrid.errors) == [w.name for w in CFG.waypoints]
    for name, (perr, rerr) in hybrid.errors.items():
        assert perr < 0.005, f"{name}: {perr * 1e3:.2f} mm"
        assert np.degrees(rerr) < 1.0, f"{name}: {np.degrees(rerr):.3f} deg"
    assert hybrid.max_contact == 0.0
    assert hybrid.sources == {"planner"}  # nothing else moved the arm: no safety hold, no trip


def test_hybrid_keeps_the_spoon_level_on_lin_segments(hybrid: CycleMeasure) -> None:
    """During every LIN (feeding) segment the actual spoon stays within 2° of level and 2 mm of the line."""
    assert set(hybrid.max_tilt) == {CFG.waypoints[i].name for i in FEEDING}
    for name, t in hybrid.max_tilt.items():
        assert np.degrees(t) < 2.0, f"{name}: tilt {np.degrees(t):.3f} deg"
    for name, d in hybrid.deviation.items():
        assert d < 0.002, f"{name}: {d * 1e3:.2f} mm off the straight line"


def test_joint_strategy_curves_the_feeding_paths(stack: Stack, hybrid: CycleMeasure) -> None:
    """Pure joint space reaches every waypoint but leaves the straight line more than hybrid does (paper §3.4)."""
    planner = stack.planner("--strategy", "joint", name="planner-joint")
    try:
        mark = stack.mark()
        assert stack.control("start").ok
        final = stack.wait_state(planner, ("done", "aborted", "fault"), 60)
        assert final.state == "done", f"{final}\n{planner.log()[-3000:]}"
        joint = measure(stack, mark, final)
    finally:
        planner.stop()
    for name, (perr, _) in joint.errors.items():
        assert perr < 0.005, name
    assert max(joint.deviation.values()) > max(hybrid.deviation.values()) + 0.005
    assert max(joint.max_tilt.values()) >= max(hybrid.max_tilt.values())


def test_pause_resume_and_abort_return_home(stack: Stack, hybrid: CycleMeasure) -> None:
    """Pause holds the arm, resume goes on from where it is, abort returns home slowly and reports it."""
    planner = stack.planner(name="planner-abort")
    try:
        assert stack.control("pause").ok is False  # nothing to pause yet
        assert stack.control("start").ok
        wait_alive(planner, lambda: (s := stack.last_status()) and s.index >= 1, 30, "second segment")
        paused = stack.control("pause")
        assert paused.ok and paused.state == "paused", paused
        wait_for(
            lambda: (
                (s := stack.sim_status.last())
                and isinstance(s, SimStatus)
                and s.trajectory_id.startswith("planner-hold")
            ),
            10,
            "the sim holding for the pause",
        )
        assert stack.control("resume").state == "running"
        wait_alive(planner, lambda: (s := stack.last_status()) and s.index >= 3, 30, "fourth segment")
        assert stack.control("abort").state == "returning"
        aborted = wait_alive(
            planner,
            lambda: (s := stack.last_status()) and s.state == "aborted" and "home" in s.reason and s,
            60,
            "aborted, back home",
        )
        js = stack.joint_state_since(aborted.stamp_ns)
        home = np.array(load_config().sim.initial_positions)
        assert np.max(np.abs(np.array(js.position) - home)) < 0.002
    finally:
        planner.stop()


def test_killed_ik_stops_the_cycle_and_the_arm_holds(stack: Stack, hybrid: CycleMeasure) -> None:
    """With the IK service killed mid-cycle the planner aborts with the reason and the arm holds still."""
    planner = stack.planner(name="planner-noik")
    try:
        assert stack.control("start").ok
        wait_alive(planner, lambda: (s := stack.last_status()) and s.index >= 2, 30, "third segment")
        stack.ik.signal(signal.SIGKILL)
        st = stack.wait_state(planner, ("aborted",), 60)
        assert "ik/query" in st.reason, st
        wait_for(
            lambda: any(isinstance(m, ErrorReport) and m.reason == st.reason for m in stack.errors.snapshot()),
            5,
            "the reason on planner/errors too",
        )
        held = wait_for(
            lambda: (s := stack.sim_status.last()) and isinstance(s, SimStatus) and s.state == "holding" and s,
            10,
            "the sim holding",
        )
        assert held.trajectory_id.startswith("planner-hold")
        js = stack.joint_state_since(held.stamp_ns)
        assert max(abs(v) for v in js.velocity) < 1e-3
    finally:
        planner.stop()


def test_an_unanswered_ik_query_times_out_and_nothing_moves(stack: Stack, hybrid: CycleMeasure) -> None:
    """An ik/query that never answers (a hung IK service) times out: the segment is not sent, the reason is given."""
    assert not stack.ik.alive()  # killed by the previous test
    pending: list[zenoh.Query] = []
    hung = stack.bus.declare_queryable(KEYS.ik_query, pending.append)  # takes queries, never replies
    planner = stack.planner(name="planner-hung-ik")
    try:
        sent = [m for m in stack.trajectories.snapshot() if isinstance(m, JointTrajectory)]
        assert stack.control("start").ok
        st = stack.wait_state(planner, ("aborted",), 15)
        assert pending, "the planner asked"
        assert f"did not answer within {CFG.ik_timeout + CFG.ik_reply_margin:g} s" in st.reason, st
        assert "not executed" in st.reason
        after = [m for m in stack.trajectories.snapshot() if isinstance(m, JointTrajectory)][len(sent) :]
        assert all(t.phase == "hold" for t in after), [t.id for t in after]
    finally:
        planner.stop()
        hung.undeclare()
        pending.clear()
        stack.ik = ServiceProcess("services.ik", ["--connect", stack.hub], stack.logdir, name="ik-restarted")


class FakeSafety:
    """A stand-in safety service: SafetyStatus heartbeats at 50 Hz on the bus, with the state the test sets."""

    def __init__(self, bus: zenoh.Session, state: str) -> None:
        self.state = state
        self._pub = bus.declare_publisher(KEYS.safety_status)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq = 0
        while not self._stop.wait(0.02):  # the heartbeat's period, not a synchronisation
            msg = SafetyStatus(
                stamp_ns=0,
                seq=seq,
                state=self.state,
                estimator="test",
                force_n=0.0,
                filtered_n=0.0,
                threshold_n=8.0,
                phase="transport",
                gain=1.0,
                reason="" if self.state == "ok" else "fake trip from the test",
            )
            self._pub.put(msg.encode())
            seq += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self._pub.undeclare()


def test_safety_trip_aborts_and_needs_reset_and_start(stack: Stack, hybrid: CycleMeasure) -> None:
    """A tripped safety/status aborts the cycle ('safety'), nothing more is sent, start is refused until ok.

    Runs last: once a heartbeat has been seen the sim's safety gate is armed for good.
    """
    wait_alive(stack.ik, lambda: stack.ik_answers(), 30, "the IK service")
    planner = stack.planner(name="planner-safety")
    heartbeat: FakeSafety | None = None
    try:
        assert stack.control("start").ok  # no safety service yet: --no-require-safety lets it run
        wait_alive(planner, lambda: (s := stack.last_status()) and s.index >= 2, 30, "third segment")
        heartbeat = FakeSafety(stack.bus, "tripped")
        st = stack.wait_state(planner, ("aborted",), 10)
        assert st.reason.startswith("safety"), st
        sent = stack.trajectories.count()
        refused = stack.control("start")
        assert not refused.ok and "reset" in refused.message, refused
        # Nothing is sent while tripped: the sim's next statuses (20 Hz) come with no new trajectory.
        n = stack.sim_status.count()
        wait_for(lambda: stack.sim_status.count() > n + 5, 10, "more sim status")
        assert stack.trajectories.count() == sent
        heartbeat.state = "ok"
        wait_for(lambda: stack.control("start").ok, 10, "start accepted after the reset")
        assert stack.control("abort").ok
    finally:
        if heartbeat is not None:
            heartbeat.close()
        planner.stop()
