"""The sim as a process: follows trajectories, rejects bad ones without moving (SIGINT: test_shutdown.py)."""

from __future__ import annotations

import numpy as np
import pytest
import zenoh

from common.config import load_config
from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
    ErrorReport,
    JointState,
    JointTrajectory,
    SimStatus,
    StopRequest,
    TrajectoryPoint,
)
from common.trajectory import Limits, plan_trajectory
from tests.integration.conftest import wait_alive
from tests.support import Collector, ServiceProcess

pytestmark = pytest.mark.integration
KEYS = Keys()


@pytest.fixture(scope="module")
def streams(sim: ServiceProcess, bus: zenoh.Session) -> dict[str, Collector]:
    cols = {
        "js": Collector(bus, KEYS.joint_states),
        "status": Collector(bus, KEYS.sim_status),
        "errors": Collector(bus, KEYS.errors("sim")),
        "contacts": Collector(bus, KEYS.truth_contacts),
    }
    wait_alive(sim, lambda: cols["js"].count() > 10 and cols["status"].count() > 0, 30, "sim joint_states")
    return cols


def latest_state(col: Collector) -> JointState:
    msg = col.last()
    assert isinstance(msg, JointState)
    return msg


def send(bus: zenoh.Session, traj: JointTrajectory | bytes) -> None:
    bus.put(KEYS.trajectory, traj if isinstance(traj, bytes) else traj.encode())


def wait_sim_time(sim: ServiceProcess, col: Collector, seconds: float) -> None:
    """Let `seconds` of sim time pass (a condition on stamps, not a sleep)."""
    start = latest_state(col).stamp_ns
    wait_alive(sim, lambda: latest_state(col).stamp_ns >= start + seconds * 1e9, 30, f"{seconds} s of sim time")


def test_joint_states_are_stamped_in_sim_time(sim: ServiceProcess, streams: dict[str, Collector]) -> None:
    """Stamps advance by the publish period (4 ms at 250 Hz) and seq by one."""
    msgs = [m for m in streams["js"].snapshot()[-50:] if isinstance(m, JointState)]
    stamps = np.diff([m.stamp_ns for m in msgs])
    assert set(stamps.tolist()) == {4_000_000}
    assert np.all(np.diff([m.seq for m in msgs]) == 1)
    assert msgs[-1].name == JOINT_NAMES


def test_follows_a_trajectory_and_ends_at_goal(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Collector]
) -> None:
    """Joint states follow the interpolated reference within 2 mrad and end at the goal within 1 mrad."""
    cfg = load_config()
    start = latest_state(streams["js"])
    q0 = np.array(start.position)
    q1 = q0 + np.array([0.4, 0.3, -0.3, 0.2, 0.3, 0.5])
    q2 = q1 + np.array([0.2, -0.1, 0.2, 0.0, -0.2, 0.1])
    traj = JointTrajectory(
        id="follow",
        source="test",
        phase="transport",
        joint_names=JOINT_NAMES,
        points=[TrajectoryPoint(positions=q1, time_from_start=1.5), TrajectoryPoint(positions=q2, time_from_start=2.5)],
    )
    send(bus, traj)
    status = streams["status"]
    accepted = wait_alive(
        sim,
        lambda: next(
            (
                s
                for s in status.snapshot()
                if isinstance(s, SimStatus) and s.trajectory_id == "follow" and s.state == "executing"
            ),
            None,
        ),
        10,
        "executing status",
    )
    wait_alive(
        sim,
        lambda: any(
            isinstance(s, SimStatus) and s.trajectory_id == "follow" and s.state == "idle" for s in status.snapshot()
        ),
        20,
        "trajectory done",
    )
    wait_sim_time(sim, streams["js"], 0.2)
    states = [m for m in streams["js"].snapshot() if isinstance(m, JointState)]
    before = [m for m in states if m.stamp_ns <= accepted.stamp_ns][-1]
    limits = Limits(
        lower=np.full(6, -6.3),
        upper=np.full(6, 6.3),
        velocity=np.array(cfg.sim.velocity_limits),
        start_tolerance=cfg.sim.start_tolerance,
        samples_per_segment=4,
    )
    plan = plan_trajectory(traj, np.array(before.position), np.array(before.velocity), limits)
    during = [m for m in states if accepted.stamp_ns < m.stamp_ns <= accepted.stamp_ns + 2.5e9]
    assert len(during) > 500  # 2.5 s at 250 Hz
    errors = [
        np.abs(np.array(m.position) - plan.reference((m.stamp_ns - accepted.stamp_ns) * 1e-9)[0]).max() for m in during
    ]
    assert max(errors) < 2e-3
    assert np.abs(np.array(latest_state(streams["js"]).position) - q2).max() < 1e-3


def _assert_rejected_and_still(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Collector], payload: JointTrajectory | bytes, match: str
) -> None:
    errors = streams["errors"]
    n_err = errors.count()
    q_before = np.array(latest_state(streams["js"]).position)
    send(bus, payload)
    report = wait_alive(sim, lambda: errors.count() > n_err and errors.last(), 10, "error report")
    assert isinstance(report, ErrorReport) and report.key == KEYS.trajectory and match in report.reason

    def rejected_for_this() -> bool:
        last = streams["status"].last()
        return isinstance(last, SimStatus) and last.state == "rejected" and match in last.reason

    wait_alive(sim, rejected_for_this, 10, f"a rejected status saying {match!r}")
    wait_sim_time(sim, streams["js"], 0.5)
    assert np.abs(np.array(latest_state(streams["js"]).position) - q_before).max() < 1e-4


def test_malformed_trajectory_rejected_arm_still(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Collector]
) -> None:
    """Garbage on robot/trajectory gets an error report and a rejected status; the arm does not move."""
    _assert_rejected_and_still(sim, bus, streams, b"\x93not a trajectory", "malformed trajectory rejected")


def test_out_of_limit_trajectory_rejected_arm_still(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Collector]
) -> None:
    """An elbow target beyond its ±π range is refused with the joint named; the arm does not move."""
    q = np.array(latest_state(streams["js"]).position)
    q[2] = 3.5
    traj = JointTrajectory(
        id="bad",
        source="test",
        phase="transport",
        joint_names=JOINT_NAMES,
        points=[TrajectoryPoint(positions=q, time_from_start=3.0)],
    )
    _assert_rejected_and_still(sim, bus, streams, traj, "elbow_joint = 3.5000 rad is outside its limits")


def test_too_fast_trajectory_rejected(sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Collector]) -> None:
    """A move that needs more than the joint velocity limit is refused before any motion."""
    q = np.array(latest_state(streams["js"]).position) + 1.0
    traj = JointTrajectory(
        id="fast",
        source="test",
        phase="transport",
        joint_names=JOINT_NAMES,
        points=[TrajectoryPoint(positions=q, time_from_start=0.2)],
    )
    _assert_rejected_and_still(sim, bus, streams, traj, "give the points more time")


@pytest.mark.parametrize("payload", ["request", "garbage"])
def test_a_stop_on_robot_stop_holds_a_moving_arm_even_malformed(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Collector], payload: str
) -> None:
    """Mid-move, a StopRequest on robot/stop makes the sim stop the arm (trajectory 'stop:<source>', a controlled
    stop from its reference); so does one that does not decode, which is also reported on sim/errors. The arm then
    rests where that stop ends."""
    q = np.array(latest_state(streams["js"]).position)
    q[0] += 0.6 if q[0] < 0.0 else -0.6
    ident = f"to-be-stopped-{payload}"
    traj = JointTrajectory(
        id=ident,
        source="test",
        phase="transport",
        joint_names=JOINT_NAMES,
        points=[TrajectoryPoint(positions=q, time_from_start=3.0)],
    )
    status, errors = streams["status"], streams["errors"]
    n, n_err = status.count(), errors.count()
    send(bus, traj)
    wait_alive(
        sim,
        lambda: any(isinstance(s, SimStatus) and s.trajectory_id == ident for s in status.snapshot()[n:]),
        10,
        "the move executing",
    )
    wait_sim_time(sim, streams["js"], 0.5)
    data = StopRequest(source="test", reason="a test's stop").encode() if payload == "request" else b"\x01stop!"
    bus.put(KEYS.stop, data)
    by = "stop:test" if payload == "request" else "stop:unknown"
    held = wait_alive(
        sim,
        lambda: next(
            (
                s
                for s in status.snapshot()[n:]
                if isinstance(s, SimStatus) and s.state == "holding" and s.trajectory_id == by
            ),
            None,
        ),
        10,
        "the sim holding on the stop",
    )
    assert "stop requested by" in held.reason
    if payload == "garbage":
        report = wait_alive(sim, lambda: errors.count() > n_err and errors.last(), 10, "the stop's error report")
        assert isinstance(report, ErrorReport) and report.key == KEYS.stop and "holding anyway" in report.reason
    wait_sim_time(sim, streams["js"], 1.0)
    at_stop = [m for m in streams["js"].snapshot() if isinstance(m, JointState) and m.stamp_ns <= held.stamp_ns][-1]
    now = latest_state(streams["js"])
    # A controlled stop ([sim] stop_deceleration): at rest v T / 2 on from where it began, T = 1.5 |v| / decel.
    assert held.stopping_s > 0 and "stopping over" in held.reason
    v = float(np.abs(np.array(at_stop.velocity)).max())
    on = v * held.stopping_s / 2
    assert np.abs(np.array(now.position) - np.array(at_stop.position)).max() < on + 2e-3
    assert np.abs(np.array(now.velocity)).max() < 0.01
    assert np.abs(np.array(at_stop.position) - q).max() > 0.1  # stopped on the way, not at the goal
