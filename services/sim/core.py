"""Trajectory execution as an explicit state machine (pure: time passed in).

States: ``idle`` (no trajectory, or the last one finished: holding its end),
``executing``, ``holding`` (a hold was commanded: the arm keeps the position it
had when the hold came) and ``rejected`` (the last trajectory was refused: the
arm holds where it was). A new trajectory replaces the active one from the
current state (preemption). A hold wins over everything and is never refused.

A trajectory with ``start_ns`` (its first point at ``time_from_start`` 0) takes over at that
sim time from the state it gives, as ROS's JTC does with a header stamp: sent ahead, it waits
(queued) while the active one runs on; arrived late (at most ``MAX_LATE_S``), it starts where
it would be by now. It must not move the commanded reference where it takes over (within
``HANDOVER_POSITION`` and ``HANDOVER_VELOCITY``): an online generator hands a moving arm over from
one motion to the next without a jump, and a hand-over that would jump is refused while the arm
goes on with the motion it has.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.errors import TrajectoryRejected
from common.messages import JOINT_NAMES, JointTrajectory
from common.trajectory import Limits, Plan, hold_plan, plan_trajectory, start_velocity, stop_plan

Array = npt.NDArray[np.float64]


class ExecState(enum.Enum):
    IDLE = "idle"
    EXECUTING = "executing"
    HOLDING = "holding"
    REJECTED = "rejected"


@dataclass(frozen=True, slots=True)
class Outcome:
    """What the executor did with a command."""

    accepted: bool
    state: ExecState
    reason: str = ""


def is_hold(traj: JointTrajectory, q_now: Array, tolerance: float) -> bool:
    """The paper's stop(): one zero-velocity point at (about) the current position, or phase 'hold'."""
    if traj.phase == "hold":
        return True
    if not traj.is_hold:
        return False
    names = list(traj.joint_names)
    if sorted(names) != sorted(JOINT_NAMES):
        return False
    pos = np.array(traj.points[0].positions)[[names.index(n) for n in JOINT_NAMES]]
    return bool(np.max(np.abs(pos - q_now)) <= tolerance)


MAX_AHEAD_S = 2.0  # s of sim time: a start further ahead is refused (nothing plans that far ahead)
MAX_LATE_S = 2.0  # s of sim time: a start further behind is refused
# A hand-over may step the commanded reference by at most this, any joint: near the face the monitor's tracking
# estimator reads a 2 mrad step (a motion taken over 130 ms late from rest) as 12 N (measured), so in effect only
# a start a few tens of ms late is caught up; a later one is refused and the arm goes on with its motion.
HANDOVER_POSITION = 0.001  # rad
HANDOVER_VELOCITY = 0.03  # rad/s


class Executor:
    """Holds the active plan and answers 'where should the arm be at time t'."""

    def __init__(self, limits: Limits, q_initial: Array) -> None:
        self.limits = limits
        self.state = ExecState.IDLE
        self.plan: Plan = hold_plan(q_initial)
        self.t_start = 0.0
        self.trajectory_id = ""
        self.phase = "none"
        self.waypoint = ""
        self.reason = ""
        self.queued: tuple[JointTrajectory, Plan, float] | None = None  # waits for its start (sim s)

    def command(
        self, traj: JointTrajectory, t: float, q_now: Array, v_now: Array, *, stop_deceleration: float = 0.0
    ) -> Outcome:
        """Apply a trajectory received at sim time ``t`` s with the arm at ``q_now``/``v_now``; a hold is a
        controlled stop at ``stop_deceleration`` (rad/s², peak; 0: at once)."""
        if is_hold(traj, q_now, self.limits.start_tolerance):
            self.queued = None
            reason = f"hold commanded by {traj.source or 'unknown'}"
            if stop_deceleration > 0:
                self.stop(t, reason=reason, deceleration=stop_deceleration)
            else:
                self.hold(t, q_now, reason=reason)
            self.trajectory_id, self.phase, self.waypoint = traj.id, "hold", traj.waypoint
            return Outcome(True, self.state, self.reason)
        if traj.start_ns > 0:
            return self._command_at(traj, t, q_now)
        try:
            plan = plan_trajectory(traj, q_now, start_velocity(v_now), self.limits)  # as the monitor's mirror
        except TrajectoryRejected as exc:
            self.reject(t, q_now, str(exc), traj.id)
            return Outcome(False, self.state, self.reason)
        self.queued = None
        self._start(traj, plan, t)
        return Outcome(True, self.state)

    def _start(self, traj: JointTrajectory, plan: Plan, t_start: float) -> None:
        self.plan, self.t_start = plan, t_start
        self.state = ExecState.EXECUTING
        self.trajectory_id, self.phase, self.waypoint, self.reason = traj.id, traj.phase, traj.waypoint, ""

    def _command_at(self, traj: JointTrajectory, t: float, q_now: Array) -> Outcome:
        """A trajectory that takes over at its ``start_ns`` from the state its first point gives.

        Refused (it would jump the reference, or it is too far ahead or behind), the arm goes on with
        what it does: stopping a moving arm dead because a hand-over came wrong is no safer.
        """
        start = traj.start_ns * 1e-9
        why = ""
        plan: Plan | None = None
        if traj.points[0].time_from_start != 0.0:
            why = "a trajectory with start_ns must give its first point at time_from_start 0 (the hand-over state)"
        elif start - t > MAX_AHEAD_S:
            why = f"start_ns is {start - t:.3f} s ahead of the sim (at most {MAX_AHEAD_S:g} s)"
        elif t - start > MAX_LATE_S:
            why = f"start_ns is {t - start:.3f} s behind the sim (at most {MAX_LATE_S:g} s)"
        else:
            at = max(start, t)  # the step it takes over at: its start, or now when it is late
            q_old, v_old, _ = self.plan.reference(at - self.t_start)
            first = np.array(traj.points[0].positions)[[list(traj.joint_names).index(n) for n in JOINT_NAMES]]
            try:
                plan = plan_trajectory(traj, first, np.zeros(6), self.limits)  # limits; the jump is checked below
            except TrajectoryRejected as exc:
                why = str(exc)
            else:
                q_new, v_new, _ = plan.reference(at - start)
                dq, dv = float(np.max(np.abs(q_new - q_old))), float(np.max(np.abs(v_new - v_old)))
                if dq > HANDOVER_POSITION or dv > HANDOVER_VELOCITY:
                    why = (
                        f"taking over at {at:.3f} s ({max(t - start, 0.0):.3f} s late) it would move the commanded "
                        f"reference by {dq:.4f} rad and {dv:.3f} rad/s (at most {HANDOVER_POSITION:g} rad, "
                        f"{HANDOVER_VELOCITY:g} rad/s)"
                    )
        if why or plan is None:
            self.reason = f"hand-over of {traj.id!r} refused, the arm goes on with {self.trajectory_id!r}: {why}"
            return Outcome(False, self.state, self.reason)
        if start <= t:
            self.queued = None
            self._start(traj, plan, start)
            return Outcome(True, self.state)
        self.queued = (traj, plan, start)
        return Outcome(True, self.state, f"queued until {start:.3f} s")

    def hold(self, t: float, q_now: Array, *, reason: str) -> None:
        """Stop at once: hold the current position."""
        self.queued = None
        self.plan, self.t_start = hold_plan(q_now), t
        self.state = ExecState.HOLDING
        self.reason = reason

    @property
    def stopping_s(self) -> float:
        """The duration of the controlled stop the arm is in or came to rest by (0: none, or a hold at once)."""
        return self.plan.duration if self.state is ExecState.HOLDING else 0.0

    def halt(self, t: float, q: Array, *, reason: str, deceleration: float) -> None:
        """A controlled stop at ``deceleration`` rad/s² (:meth:`stop`), or with 0 a hold at once where the arm is."""
        if deceleration > 0:
            self.stop(t, reason=reason, deceleration=deceleration)
        else:
            self.hold(t, q, reason=reason)

    def stop(self, t: float, *, reason: str, deceleration: float) -> None:
        """A controlled stop from the commanded reference at ``t`` (common.trajectory.stop_plan): no jump in the
        reference's position, velocity or acceleration, so the servo brakes with no transient. One already under
        way goes on as it is."""
        if self.state is ExecState.HOLDING and self.plan.segments:
            return  # a controlled stop is under way (or done): a second stops no sooner
        q, v, _ = self.plan.reference(t - self.t_start)
        self.queued = None
        self.plan, self.t_start = stop_plan(q, v, deceleration), t
        self.state = ExecState.HOLDING
        stopping = f"stopping over {self.plan.duration * 1e3:.0f} ms: " if self.plan.segments else ""
        self.reason = stopping + reason

    def reject(self, t: float, q_now: Array, reason: str, trajectory_id: str = "") -> None:
        """Refuse an input: the arm holds where it is, and says why."""
        self.queued = None
        self.plan, self.t_start = hold_plan(q_now), t
        self.state = ExecState.REJECTED
        self.trajectory_id, self.phase, self.waypoint = trajectory_id, "none", ""
        self.reason = reason

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """Reference (q rad, qd rad/s, qdd rad/s²) at sim time t; ends executing when done."""
        if self.queued is not None and t >= self.queued[2] - 1e-9:
            traj, plan, start = self.queued
            self.queued = None
            self._start(traj, plan, start)
        tau = t - self.t_start
        if self.state is ExecState.EXECUTING and tau >= self.plan.duration:
            self.state = ExecState.IDLE
        return self.plan.reference(tau)

    def progress(self, t: float) -> float:
        if self.state is not ExecState.EXECUTING or self.plan.duration <= 0:
            return 1.0 if self.state is ExecState.IDLE and self.trajectory_id else 0.0
        return float(min(max((t - self.t_start) / self.plan.duration, 0.0), 1.0))
