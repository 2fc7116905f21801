"""Lockstep co-simulation over real processes (issue 14 req. 4): the sim waits for its consumers, deterministically.

- Two `feeding demo --lockstep` runs with one head-motion seed record the same joint states and the
  same trajectories, bit for bit (the whole stack in lockstep: perception, safety, planner, recorder).
- A consumer (this test, on the bus as the planner's consumer name) that stops acknowledging
  makes the sim stand still in sim time, and after [sim.lockstep] timeout_s of wall time hold the
  arm, saying why; acknowledging again lets it go on (held); a consumer that leaves is not waited for.
- A malformed acknowledgement is reported on sim/errors, and the sim goes on.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.keys import Keys
from common.lockstep_link import Participant
from common.messages import (
    JOINT_NAMES,
    ErrorReport,
    JointState,
    JointTrajectory,
    PlannerStatus,
    SimStatus,
    TrajectoryPoint,
)
from common.recording.files import read_messages
from tests.integration.test_demo import DemoRun
from tests.support import REPO, Collector, ServiceProcess, free_port, open_test_session, wait_for

pytestmark = pytest.mark.integration
KEYS = Keys()
TIMEOUT_S = 0.5  # [sim.lockstep] timeout_s in this module's config


def _recorded(mcap: Path) -> tuple[list[tuple[int, tuple[float, ...], tuple[float, ...]]], list[JointTrajectory]]:
    """The joint states up to the cycle's end (planner/status first says done) and the planner's trajectories.

    After the end the demo stops the services one by one, at wall times: from then on the runs may part.
    """
    done = min(
        s.stamp_ns
        for s in (PlannerStatus.decode(m.data) for m in read_messages(mcap, [KEYS.planner_status]))
        if s.state == "done"
    )
    states = sorted(
        (js.stamp_ns, js.position, js.velocity)
        for js in (JointState.decode(m.data) for m in read_messages(mcap, [KEYS.joint_states]))
        if js.stamp_ns <= done
    )
    trajectories = [JointTrajectory.decode(m.data) for m in read_messages(mcap, [KEYS.trajectory])]
    return states, trajectories


@pytest.mark.xdist_group("lockstep")
def test_two_lockstep_runs_with_one_seed_record_the_same_joint_states(tmp_path: Path) -> None:
    """The whole stack in lockstep, a drifting head (seed 3) followed by the planner: identical runs."""
    runs = []
    for i in range(2):
        demo = DemoRun(tmp_path / f"run{i}", "--lockstep", "--head-motion", "drift", "--head-seed", "3")
        assert demo.finish(timeout=400) == 0, demo.text()
        assert "demo finished: the arm is back home" in demo.text()
        (mcap,) = (tmp_path / f"run{i}").glob("*/run.mcap")
        runs.append(_recorded(mcap))
    (a, ta), (b, tb) = runs
    n = min(len(a), len(b))
    assert n > 25 * 250, f"only {n} joint states in common"
    assert a[:n] == b[:n], f"the runs part at sim time {next(x[0] for x, y in zip(a, b, strict=False) if x != y)} ns"
    assert ta == tb and len(ta) >= 8
    moved = max(float(np.max(np.abs(np.array(s[1]) - a[0][1]))) for s in a[:n])
    assert moved > 1.0  # the arm went through the cycle


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    text = (REPO / "config" / "feeding.toml").read_text()
    new, n = re.subn(r"(?m)^timeout_s = 3\.0 ", f"timeout_s = {TIMEOUT_S} ", text)
    assert n == 1, "config/feeding.toml has no [sim.lockstep] timeout_s = 3.0 line"
    path = tmp_path_factory.mktemp("config") / "feeding.toml"
    path.write_text(new)
    return path


class Stepper:
    """This test as the lockstep consumer 'planner': acknowledges each grid time's joint state while ``on``."""

    def __init__(self, session: zenoh.Session) -> None:
        self.on = True
        self.latest = -1
        self.participant = Participant(session, KEYS, "planner")
        self.sub = session.declare_subscriber(KEYS.joint_states, self._on_js)

    def _on_js(self, sample: zenoh.Sample) -> None:
        js = JointState.decode(sample.payload.to_bytes())
        self.latest = js.stamp_ns
        if self.on and js.stamp_ns % 20_000_000 == 0:
            self.participant.ack(js.stamp_ns)

    def close(self) -> None:
        self.sub.undeclare()
        self.participant.close()


@pytest.fixture(scope="module")
def rig(config: Path, logdir: Path) -> Iterator[tuple[ServiceProcess, zenoh.Session, Stepper]]:
    hub = f"tcp/127.0.0.1:{free_port()}"
    sim = ServiceProcess(
        "services.sim",
        ["--config", str(config), "--listen", hub, "--no-require-safety", "--lockstep", "--lockstep-wait", "planner"],
        logdir,
        name="sim-lockstep",
    )
    bus = open_test_session(hub)
    stepper = Stepper(bus)
    try:
        wait_for(lambda: stepper.latest > 1_000_000_000, 60, "the sim stepping past 1 s with our acknowledgements")
        yield sim, bus, stepper
    finally:
        stepper.close()
        bus.close()
        sim.stop()


def _move(bus: zenoh.Session, q0: tuple[float, ...]) -> None:
    """A 10 s move of the shoulder pan, so that a hold is seen on sim/status."""
    goal = (q0[0] + 0.5, *q0[1:])
    traj = JointTrajectory(
        id="lockstep-move",
        source="test",
        phase="transport",
        waypoint="",
        stamp_ns=0,
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=goal, velocities=(0.0,) * 6, time_from_start=10.0),),
    )
    bus.put(KEYS.trajectory, traj.encode())


def test_a_consumer_that_stops_acknowledging_freezes_sim_time_then_holds_the_arm(
    rig: tuple[ServiceProcess, zenoh.Session, Stepper],
) -> None:
    """Silent: sim time stands still; after timeout_s of wall time the arm holds with the reason; back: time goes on."""
    sim, bus, stepper = rig
    status = Collector(bus, KEYS.sim_status)
    joints = Collector(bus, KEYS.joint_states)
    try:
        wait_for(lambda: joints.last() is not None, 10, "a joint state")
        last = joints.last()
        assert isinstance(last, JointState)
        _move(bus, last.position)
        wait_for(
            lambda: any(isinstance(m, SimStatus) and m.trajectory_id == "lockstep-move" for m in status.snapshot()),
            10,
            "the move executing",
        )
        stepper.on = False
        held = wait_for(
            lambda: next(
                (m for m in status.snapshot() if isinstance(m, SimStatus) and m.reason.startswith("lockstep:")), None
            ),
            10 + TIMEOUT_S,
            "the hold for the silent consumer",
        )
        assert held.state == "holding"
        assert "planner did not judge sim time" in held.reason, held.reason
        frozen = stepper.latest
        assert frozen % 20_000_000 == 0  # it stopped at a grid time: the one not acknowledged
        assert held.stamp_ns == frozen
        stepper.on = True
        stepper.participant.ack(frozen)
        wait_for(lambda: stepper.latest > frozen + 500_000_000, 10, "sim time going on once acknowledged")
        latest = status.last()
        assert isinstance(latest, SimStatus) and latest.state == "holding"  # the hold stays: no motion resumes
    finally:
        status.close()
        joints.close()


def test_a_malformed_ack_is_reported_and_a_consumer_that_leaves_is_not_waited_for(
    rig: tuple[ServiceProcess, zenoh.Session, Stepper],
) -> None:
    """Garbage on sim/lockstep/ack/planner reaches sim/errors; without our token the sim steps on unacknowledged."""
    sim, bus, stepper = rig
    errors = Collector(bus, KEYS.errors("sim"))
    try:
        bus.put(KEYS.lockstep_ack("planner"), b"\x00not msgpack")
        report = wait_for(
            lambda: next(
                (m for m in errors.snapshot() if isinstance(m, ErrorReport) and "lockstep ack" in m.reason), None
            ),
            10,
            "the sim's error report",
        )
        assert report.key == KEYS.lockstep_ack("planner")
        assert sim.alive()
        stepper.on = False
        stepper.participant.close()  # the token goes: nobody to wait for
        before = stepper.latest
        wait_for(lambda: stepper.latest > before + 2_000_000_000, 20, "the sim stepping on without us")
    finally:
        errors.close()
