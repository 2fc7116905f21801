"""The planner's supervision of a sent trajectory (services/planner/supervise.py): typed outcomes from
(joint state, sim status, time), no Zenoh."""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import JointState, SimStatus
from services.planner.supervise import (
    Active,
    Arrived,
    Failed,
    Input,
    Moving,
    Pending,
    Tolerances,
    sim_verdict,
    supervise,
)

TOL = Tolerances(goal=0.01, goal_time=1.0, stale=2.0)
GOAL = np.zeros(6)
NAMES = tuple(f"j{i}" for i in range(6))


def js(t: float, q: float = 0.0) -> JointState:
    return JointState(
        stamp_ns=round(t * 1e9), seq=0, name=NAMES, position=(q,) * 6, velocity=(0.0,) * 6, effort=(0.0,) * 6
    )


def status(tid: str, state: str = "executing", *, t: float = 0.0, started: float = 0.0, reason: str = "") -> SimStatus:
    return SimStatus(
        stamp_ns=round(t * 1e9),
        real_time_factor=1.0,
        speed=1.0,
        state=state,
        trajectory_id=tid,
        phase="transport",
        waypoint="home",
        progress=0.0,
        reason=reason,
        started_ns=round(started * 1e9),
    )


def active(tid: str = "t1", duration: float = 2.0) -> Active:
    return Active(tid, "plate", 1, "ptp", "transport", sent_wall=100.0, duration=duration)


def judge(a: Active, j: JointState, st: SimStatus | None, *, stale: bool = False, wall: float = 100.5) -> object:
    if st is not None:
        a.observe(st)
    return supervise(a, j, st, goal=GOAL, stale=stale, wall=wall, tol=TOL)


def test_sent_not_taken_is_pending_until_the_wall_deadline() -> None:
    a = active()
    assert judge(a, js(0.0, 0.5), status("other", "idle")) == Pending()
    late = judge(a, js(0.0, 0.5), status("other", "idle"), wall=102.5)
    assert isinstance(late, Failed) and late.on is Input.TRAJECTORY and "did not take t1" in late.reason


def test_progress_is_sim_time_since_the_sim_took_it() -> None:
    a = active()
    assert judge(a, js(10.0, 0.5), status("t1", t=10.0, started=9.0)) == Moving(0.5)
    assert a.started_ns == 9_000_000_000  # the status's own start, not the time it was seen


def test_arrived_needs_both_the_time_and_the_tolerance() -> None:
    a = active()
    judge(a, js(0.0), status("t1", started=0.0, t=0.0))
    assert isinstance(judge(a, js(1.0, 0.0), None), Moving)  # at the goal, but its time is not up
    assert isinstance(judge(a, js(2.5, 0.02), None), Moving)  # time up, outside the tolerance: still settling
    assert judge(a, js(2.5, 0.005), None) == Arrived(0.005)


def test_goal_not_reached_in_time_fails_on_joint_states() -> None:
    a = active()
    judge(a, js(0.0), status("t1", started=0.0))
    out = judge(a, js(3.1, 0.02), None)
    assert isinstance(out, Failed) and out.on is Input.JOINT_STATES and not out.preempted
    assert out.reason.startswith("plate: goal not reached 1 s after")


def test_rejected_by_the_sim() -> None:
    out = judge(active(), js(0.0), status("t1", "rejected", reason="segment 0 needs 3.9 rad/s"))
    assert isinstance(out, Failed) and out.on is Input.TRAJECTORY and "3.9 rad/s" in out.reason
    assert not out.preempted


@pytest.mark.parametrize("state", ["executing", "holding"])
def test_preempted_only_once_the_sim_had_named_ours(state: str) -> None:
    a = active()
    # Another sender's trajectory before ours was ever taken: the sim's previous one, not a preemption.
    assert judge(a, js(0.0), status("safety-hold-1", state)) == Pending()
    a.observe(status("t1", started=0.0))
    out = judge(a, js(0.1), status("safety-hold-1", state, reason="tripped"))
    assert isinstance(out, Failed) and out.preempted and "safety-hold-1" in out.reason


def test_a_failure_worded_like_a_preemption_is_not_one() -> None:
    out = judge(active(), js(0.0), status("t1", "rejected", reason="preempted by nobody"))
    assert isinstance(out, Failed) and not out.preempted


def test_stale_joint_states_fail_first() -> None:
    out = judge(active(), js(0.0), status("t1", "rejected"), stale=True)
    assert out == Failed(Input.JOINT_STATES, "no robot/joint_states for 2 s")


def test_sim_verdict_for_a_follower_that_sent_several() -> None:
    ours = {"m-r1", "m-r2"}
    assert sim_verdict(status("m-r1"), "m-r2", ours, seen=True) is None  # an earlier one of ours still runs
    assert sim_verdict(None, "m-r2", ours, seen=True) is None
    out = sim_verdict(status("hold", "holding"), "m-r2", ours, seen=True)
    assert out is not None and out.preempted
