"""The planner's worker thread: an unexpected exception in a segment ends in a hold and a fault, not a dead worker.

The planner runs in this process on the real robot model and an in-process IK (tools/local_ik.py); what it says
goes to a recording stand-in for the node's outputs. Waits are on conditions, with deadlines.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from common.config import load_config
from common.keys import Keys
from common.messages import JOINT_NAMES, JointState, JointTrajectory, PlannerCommand, PlannerStatus, StopRequest
from common.model import build_robot_model
from services.ik.seeds import load_ik_config
from services.ik.solver import IkSolver
from services.planner import execute
from services.planner.core import Planner
from services.planner.task import load_planner_config
from tools.local_ik import LocalIk

CONFIG = "config/feeding.toml"
CFG = dataclasses.replace(load_planner_config(CONFIG), require_safety=False)
FEEDING = load_config(CONFIG)
ROBOT = build_robot_model(FEEDING)


class Recorded:
    """What the planner puts on the bus (ports.Outputs), kept in order; ``wait`` blocks until a condition holds."""

    def __init__(self) -> None:
        self.changed = threading.Condition()
        self.trajectories: list[JointTrajectory] = []
        self.statuses: list[PlannerStatus] = []
        self.stops: list[StopRequest] = []
        self.errors: list[tuple[str, str]] = []

    def _add(self, into: list[Any], item: object) -> None:
        with self.changed:
            into.append(item)
            self.changed.notify_all()

    def trajectory(self, traj: JointTrajectory, attachment: bytes | None = None) -> None:
        self._add(self.trajectories, traj)

    def status(self, status: PlannerStatus) -> None:
        self._add(self.statuses, status)

    def stop(self, request: StopRequest) -> None:
        self._add(self.stops, request)

    def error(self, key: str, reason: str) -> None:
        self._add(self.errors, (key, reason))

    def wait(self, check: Callable[[], object], timeout: float, what: str) -> None:
        with self.changed:
            assert self.changed.wait_for(check, timeout), f"{what} not seen within {timeout:g} s"


def joint_state(q: tuple[float, ...], stamp_ns: int, seq: int = 0) -> JointState:
    return JointState(stamp_ns=stamp_ns, seq=seq, name=JOINT_NAMES, position=q, velocity=(0.0,) * 6, effort=(0.0,) * 6)


@pytest.fixture
def planner() -> Iterator[tuple[Planner, Recorded]]:
    out = Recorded()
    ikc = load_ik_config(CONFIG)
    ik = LocalIk(IkSolver(ROBOT, ikc.solver, clock=time.monotonic), ikc)
    p = Planner(out, Keys(), CFG, ROBOT, ik, checker=None, impact=None, cycles=1)
    try:
        yield p, out
    finally:
        p.close()


def test_an_unexpected_exception_in_a_segment_holds_and_reports_a_fault_with_its_traceback(
    planner: tuple[Planner, Recorded], monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """A bug while a segment's trajectory runs: the sim is asked for its own hold (robot/stop), the planner sends
    its hold after the trajectory, planner/status says fault with the exception, the log has the traceback, and
    the worker lives on (a start, the caregiver's reset, is taken)."""
    p, out = planner

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("injected: the supervision failed")

    monkeypatch.setattr(execute, "supervise", broken)  # raised once the segment's trajectory is sent
    p.take_joint_state(joint_state(FEEDING.sim.initial_positions, 1_000_000_000))
    assert p.command(PlannerCommand(command="start", cycles=1)).ok
    out.wait(lambda: any(s.state == "fault" for s in out.statuses), 30, "a fault on planner/status")
    fault = next(s for s in out.statuses if s.state == "fault")
    assert fault.reason.startswith("planner fault: RuntimeError: injected: the supervision failed")
    out.wait(lambda: len(out.trajectories) >= 2, 5, "the hold after the segment")
    segment, hold = out.trajectories[0], out.trajectories[-1]
    assert segment.phase == "transport" and hold.phase == "hold" and len(out.trajectories) == 2
    assert [r.source for r in out.stops] == ["planner"] and out.stops[0].reason == fault.reason[:256]
    logged = [r for r in caplog.records if r.name == "services.planner.core" and r.levelno == logging.ERROR]
    assert logged and logged[0].exc_info is not None and logged[0].exc_info[0] is RuntimeError
    assert "injected: the supervision failed" in logged[0].getMessage()
    assert p.command(PlannerCommand(command="status")).state == "fault"
    assert p.command(PlannerCommand(command="start", cycles=1)).ok  # the worker still serves
