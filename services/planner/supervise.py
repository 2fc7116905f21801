"""Supervising a trajectory the planner sent (pure: the joint state, the sim's status and the time are passed in).

The planner's worker asks :func:`supervise` on every joint state it decides on while a planned
segment runs, and :func:`sim_verdict` while the mouth follower's motions run; each answer is a
typed outcome, so no caller decides on a message's wording:

* :class:`Pending` -- sent, not yet taken by the sim;
* :class:`Moving` -- under way, with its progress;
* :class:`Arrived` -- its time is up and the arm is within the goal tolerance;
* :class:`Failed` -- rejected by the sim, preempted by another sender (``preempted``), not taken
  in time, no joint states, or the goal not reached in time; ``on`` names the input the error
  report goes to.
"""

from __future__ import annotations

import enum
from collections.abc import Container
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from common.messages import JointState, SimStatus

Array = npt.NDArray[np.float64]

PREEMPTING_STATES = ("executing", "holding")
"""sim/status states that, naming another trajectory than ours, mean ours was preempted."""


class Input(enum.Enum):
    """The input a failure is reported against (its key: planner/errors names it)."""

    JOINT_STATES = "joint_states"
    TRAJECTORY = "trajectory"
    IK = "ik"


@dataclass(slots=True)
class Active:
    """The trajectory in flight, as the sim's statuses report it."""

    trajectory_id: str
    waypoint: str
    index: int
    mode: str
    phase: str
    sent_wall: float  # s, monotonic clock when sent (only to notice a sim that never takes it)
    duration: float  # s of sim time planned
    started_ns: int | None = None  # sim time the sim took it (its first sim/status naming it)
    seen: bool = False  # a sim/status has named it
    tilts: list[float] = field(default_factory=list)  # rad, the spoon's tilt sampled while it runs (LIN)

    def observe(self, st: SimStatus) -> None:
        """Take a sim status: the first one naming this trajectory says when it began."""
        if st.trajectory_id != self.trajectory_id:
            return
        self.seen = True
        if self.started_ns is None:
            self.started_ns = st.started_ns if st.started_ns > 0 else st.stamp_ns


@dataclass(slots=True)
class Reached:
    """What one finished segment achieved, on the actual joint state."""

    waypoint: str
    mode: str
    duration: float  # s of sim time planned
    position_error: float  # m, tool to the waypoint's position
    orientation_error: float  # rad, tool to the waypoint's orientation
    max_tilt: float  # rad, largest spoon tilt seen on joint_states during the segment


@dataclass(frozen=True, slots=True)
class Tolerances:
    goal: float  # rad, largest joint error at the goal
    goal_time: float  # s of sim time past the planned end the goal may still be reached in
    stale: float  # s of wall time: no joint state (the sim is gone), or a trajectory the sim never takes


@dataclass(frozen=True, slots=True)
class Pending:
    """Sent; the sim has not taken it yet."""


@dataclass(frozen=True, slots=True)
class Moving:
    progress: float  # 0..1 of the planned duration


@dataclass(frozen=True, slots=True)
class Arrived:
    error: float  # rad, largest joint error at the goal


@dataclass(frozen=True, slots=True)
class Failed:
    on: Input
    reason: str
    preempted: bool = False  # another sender's trajectory took over (a hold, say): not the planner's fault


Outcome = Pending | Moving | Arrived | Failed


def stale_failure(tol: Tolerances) -> Failed:
    return Failed(Input.JOINT_STATES, f"no robot/joint_states for {tol.stale:g} s")


def sim_verdict(st: SimStatus | None, current: str, ours: Container[str], *, seen: bool) -> Failed | None:
    """What the sim's status says of the trajectory ``current`` (``ours``: every id this segment sent; ``seen``:
    the sim has named one of them): rejected, preempted by another sender, or nothing to say."""
    if st is None:
        return None
    if st.trajectory_id == current and st.state == "rejected":
        return Failed(Input.TRAJECTORY, f"the sim rejected {current}: {st.reason}")
    if seen and st.trajectory_id not in ours and st.state in PREEMPTING_STATES:
        reason = f"preempted by {st.trajectory_id or 'another sender'} ({st.reason or st.state})"
        return Failed(Input.TRAJECTORY, reason, preempted=True)
    return None


def supervise(
    active: Active, js: JointState, st: SimStatus | None, *, goal: Array, stale: bool, wall: float, tol: Tolerances
) -> Outcome:
    """One judgement of the planned segment ``active`` on the joint state ``js`` (sim time) and the latest sim
    status ``st``; ``stale``: no joint state for too long; ``wall``: monotonic s now (only for a sim that never
    takes the trajectory)."""
    if stale:
        return stale_failure(tol)
    verdict = sim_verdict(st, active.trajectory_id, (active.trajectory_id,), seen=active.seen)
    if verdict is not None:
        return verdict
    if active.started_ns is None:
        if wall - active.sent_wall > tol.stale:
            return Failed(Input.TRAJECTORY, f"the sim did not take {active.trajectory_id} within {tol.stale:g} s")
        return Pending()
    # Sim time since the sim took it: the sim may run in bursts (catching up with --speed), so the time the
    # planner sent it says little.
    elapsed = (js.stamp_ns - active.started_ns) * 1e-9
    error = float(np.max(np.abs(np.asarray(js.position) - goal)))
    if elapsed >= active.duration and error <= tol.goal:
        return Arrived(error)
    if elapsed > active.duration + tol.goal_time:
        return Failed(
            Input.JOINT_STATES,
            f"{active.waypoint}: goal not reached {tol.goal_time:g} s after the segment's end "
            f"(joint error {error:.4f} rad > {tol.goal:g})",
        )
    return Moving(min(max(elapsed / active.duration, 0.0), 1.0) if active.duration > 0 else 1.0)
