"""What the arm is commanded to do, mirrored from robot/trajectory and sim/status (pure).

The sim's executor plans a trajectory from the arm's state at the step it accepts it
and publishes ``sim/status`` at once with that step's stamp. The monitor keeps the
trajectories it has seen by id and, when the status says one is executing, plans it
the same way (the same interpolator, common.trajectory) from the joint state at
that stamp. Holding, rejected: the reference is the position the arm had then.
"""

from __future__ import annotations

from collections import OrderedDict, deque

import numpy as np
import numpy.typing as npt

from common.errors import TrajectoryRejected
from common.messages import JointTrajectory
from common.trajectory import Limits, Plan, hold_plan, plan_trajectory, start_velocity, stop_plan

Array = npt.NDArray[np.float64]

_KEEP_TRAJECTORIES = 16
_KEEP_STATES = 64
_KEEP_PLANS = 4
_MEMO_TIMES = 16  # reference evaluations kept per plan change (a joint state asks for 3-5 times, near one another)
HOLD_EXTRAPOLATE_S = 0.0045
"""s of sim time: the sim's at-once hold at t is drawn from the newest joint state at most this much before t (one
250 Hz period and slack), moved on by its velocity to t."""


class ReferenceTracker:
    """The commanded joint reference q_ref(t) and the active segment's goal."""

    def __init__(self, limits: Limits, q_initial: Array) -> None:
        self.limits = limits
        self.version = 0  # +1 whenever the plans change: what was evaluated of them before is no longer the reference
        self._memo: dict[int, tuple[Array, Array]] = {}  # sim time (ns) -> (q_ref, q̇_ref) of the current plans
        # The plans by the sim time each began, oldest first (the last is the active one): a joint state stamped
        # before the newest began is judged on the plan it was commanded by (a status can overtake joint states).
        self.plans = [(0.0, hold_plan(q_initial))]
        self.phase = "none"
        self.active_id = ""
        self.pending: OrderedDict[str, JointTrajectory] = OrderedDict()
        self.states: deque[tuple[float, Array, Array]] = deque(maxlen=_KEEP_STATES)
        self.initialised = False
        self.hold_from: float | None = None  # a hold at this sim time waits for its joint state
        self.awaiting: tuple[float, str] | None = None  # executing before the first joint state / trajectory
        self.unmirrored = ""  # why the trajectory the sim executes has no plan here ("": it has one)

    def on_joint_state(self, t: float, q: Array, v: Array) -> None:
        if not self.initialised:
            self.plans, self.initialised = [(t, hold_plan(q))], True
        self.states.append((t, q, v))
        if self.hold_from is not None and t >= self.hold_from - 1e-9:
            self._begin(hold_plan(q), self.hold_from)
            self.hold_from = None
        if self.awaiting is not None:
            t_start, tid = self.awaiting
            self.awaiting = None
            self.on_sim_status(t_start, "executing", tid, "")

    def on_trajectory(self, traj: JointTrajectory) -> None:
        older = self.pending.get(traj.id)
        self.pending[traj.id] = traj
        if traj.id == self.active_id and older is not None and older != traj and self.plan.segments:
            # An id used again, and the sim's status for the new one came first: the plan was made from
            # the older trajectory of that id. Plan the new one from the same start instead.
            self.active_id = ""
            self.on_sim_status(self.t_start, "executing", traj.id, "")
            return
        if self.awaiting is not None and self.awaiting[1] == traj.id and self.states:
            t_start, tid = self.awaiting
            self.awaiting = None
            self.on_sim_status(t_start, "executing", tid, "")
        while len(self.pending) > _KEEP_TRAJECTORIES:
            self.pending.popitem(last=False)

    def _state_at(self, t: float) -> tuple[Array, Array] | None:
        best = None
        for ts, q, v in self.states:
            if ts <= t + 1e-9:
                best = (q, v)
        if best is None and self.states:
            _, q, v = self.states[0]
            best = (q, v)
        return best

    def on_sim_status(self, t: float, state: str, trajectory_id: str, phase: str, stopping_s: float = 0.0) -> None:
        """Follow the sim's executor: ``state`` idle|executing|holding|rejected at sim time ``t`` s; a hold with
        ``stopping_s`` > 0 is the sim's controlled stop from the commanded reference at ``t``, drawn here the same."""
        if state == "executing":
            if trajectory_id == self.active_id:
                return
            if self.awaiting is not None and self.awaiting[1] == trajectory_id:
                # The sim started it at its first 'executing' status. A later one (the 20 Hz repeat, or two at
                # once after the sim caught up with its pace) that finds the trajectory first must not move the
                # start: the mirror would lag the arm by the difference (18 ms read 6 N of tracking force).
                t = min(t, self.awaiting[0])
            traj = self.pending.get(trajectory_id)
            at = self._state_at(t)
            if traj is None or at is None:
                self.awaiting = (t, trajectory_id)
                return
            # A resting arm's measured velocity is sensor noise: planned from it, a cubic over
            # seconds would drift millimetres from the sim's plan (which uses the true state).
            v0 = start_velocity(at[1])  # the sim's own rule: the same path from a resting arm
            try:
                plan = plan_trajectory(traj, at[0], v0, self.limits)
            except TrajectoryRejected as exc:
                # The sim moves along a path this mirror cannot draw: the reference is unknown.
                self.unmirrored = f"cannot mirror trajectory {trajectory_id!r} the sim executes: {exc}"
                return
            self._begin(plan, t)
            self.phase, self.active_id = traj.phase, trajectory_id
            self.hold_from, self.unmirrored = None, ""
        elif state in ("holding", "rejected"):
            self.awaiting = None  # the sim moved on: an awaited trajectory is no longer what it executes
            if self.active_id == trajectory_id and self.phase in ("hold", "none") and not self.plan.segments:
                return
            if state == "holding" and stopping_s > 0 and not self.unmirrored and self.hold_from is None:
                if self.phase == "hold" and self.plan.segments and abs(self.t_start - t) < 1e-9:
                    self.active_id = trajectory_id  # the same stop, under another name (a later hold's)
                    return
                t0, plan = self._at(t)
                q, v, _ = plan.reference(t - t0)
                self._begin(stop_plan(q, v, 1.0, duration=stopping_s), t)
                self.phase, self.active_id = "hold", trajectory_id
                return
            # The sim holds where the arm is at the step it takes the hold, t: the arm until then, not after. A hold
            # taken between two joint states (the sim steps at 2 ms, publishes at 4) was drawn from the next one,
            # where the arm had gone on (decelerating, or pushed by what it hit): 0.34 mm after a cough, read as
            # 3.0-3.3 N of tracking force for as long as the arm was held, with no contact (docs/safety.md).
            # So: the newest joint state up to t moved on by its velocity; else the first after t (it may not have
            # arrived yet, e.g. after this process was stopped and its inbox dropped).
            held = self._position_at(t)
            after = next(((ts, q) for ts, q, _ in self.states if ts >= t - 1e-9), None)
            if held is not None:
                self._begin(hold_plan(held), t)
            elif after is not None:
                self._begin(hold_plan(after[1]), t)
            else:
                self.hold_from = t
            self.phase = "hold" if state == "holding" else "none"
            self.active_id, self.unmirrored = trajectory_id, ""
        elif state == "idle":
            self.awaiting = None
            self.phase = "none"
            self.active_id = ""  # done: the same id executing again later is a new trajectory
            if self.unmirrored:  # it ended where we cannot say: the arm rests where it is now
                self.hold_from, self.unmirrored = t, ""

    def _position_at(self, t: float) -> Array | None:
        """Joint positions at sim time ``t``: the newest joint state at or before ``t``, at most
        ``HOLD_EXTRAPOLATE_S`` older, moved on by its measured velocity (rad (6,)); None when there is none."""
        before = None
        for ts, q, v in self.states:
            if ts <= t + 1e-9:
                before = (ts, q, v)
        if before is None or t - before[0] > HOLD_EXTRAPOLATE_S:
            return None
        ts, q, v = before
        return np.asarray(q + v * max(t - ts, 0.0), dtype=np.float64)

    def hold_now(self, t: float, q: Array) -> None:
        """The monitor commanded a hold at ``q``: follow it at once (before the sim's status arrives)."""
        self._begin(hold_plan(q), t)
        self.phase, self.active_id = "hold", ""
        self.hold_from, self.unmirrored = None, ""

    @property
    def plans(self) -> list[tuple[float, Plan]]:
        return self._plans

    @plans.setter
    def plans(self, value: list[tuple[float, Plan]]) -> None:
        self._plans = value
        self.version += 1
        self._memo.clear()

    @property
    def plan(self) -> Plan:
        """The active plan (the one begun last)."""
        return self.plans[-1][1]

    @property
    def t_start(self) -> float:
        """Sim time the active plan began, s."""
        return self.plans[-1][0]

    def _begin(self, plan: Plan, t_start: float) -> None:
        """``plan`` is commanded from sim time ``t_start`` on; it replaces any plan begun at or after that time."""
        kept = [(t0, p) for t0, p in self.plans if t0 < t_start - 1e-9]
        self.plans = [*kept[-(_KEEP_PLANS - 1) :], (t_start, plan)]

    def _at(self, t: float) -> tuple[float, Plan]:
        """The plan commanding sim time t, and when it began: the last begun by then (the oldest kept, before)."""
        for t0, plan in reversed(self.plans):
            if t0 <= t + 1e-9:
                return t0, plan
        return self.plans[0]

    def reference(self, t: float) -> Array:
        """Commanded joint positions at sim time t, rad (6,), read-only."""
        return self._eval(t)[0]

    def velocity(self, t: float) -> Array:
        """Commanded joint velocities at sim time t, rad/s (6,), read-only."""
        return self._eval(t)[1]

    def _eval(self, t: float) -> tuple[Array, Array]:
        """The reference at ``t``, evaluated once per plan change: each joint state asks for a few times, some
        twice (the speed check and the still test, the tracking estimator's slack around the next state's time)."""
        key = round(t * 1e9)  # ns: t - slack of one state and t + slack of the one before differ in their last bits
        hit = self._memo.get(key)
        if hit is None:
            t0, plan = self._at(t)
            q, qd, _ = plan.reference(max(t - t0, 0.0))
            q.flags.writeable = qd.flags.writeable = False  # shared by every caller of this time
            if len(self._memo) >= _MEMO_TIMES:
                self._memo.clear()
            hit = self._memo[key] = (q, qd)
        return hit

    def goal(self) -> Array:
        """The active segment's target waypoint (the trajectory's last point), rad (6,)."""
        return self.plan.final
