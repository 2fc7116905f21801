"""The safety monitor: estimators in, a latched verdict and hold commands out (pure: time passed in).

The state machine is :func:`transition`: one function from (state, event) to (next
state, commands). Hold wins: ``tripped`` and ``fault`` are latched and only an
explicit, granted reset leaves them. ``starting`` (no joint_states yet) is
reported as ``fault`` on the bus but clears by itself on the first fresh joint
state, because nothing has moved and nothing can be held yet.

:class:`Monitor` turns measurements into events: it runs the estimators, the
person guard and the body-model speed check (:mod:`services.safety.speed`) on each
joint state, checks input freshness on each heartbeat tick (wall time), and
builds the hold (and retract) trajectories the node publishes.
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.collision import SceneChecker
from common.messages import (
    HOLDER_RELEASED,
    JOINT_NAMES,
    HolderState,
    JointState,
    JointTrajectory,
    PersonPercept,
    SafetyStatus,
    TrajectoryPoint,
)
from common.model import RobotModel
from common.trajectory import Limits, hold_trajectory
from services.safety import reaction
from services.safety.config import SafetyConfig
from services.safety.estimators import (
    Estimate,
    Kinematics,
    MomentumObserver,
    PaperEstimator,
    Sample,
    TrackingEstimator,
)
from services.safety.holder import HolderWatch
from services.safety.proximity import Alert, PersonGuard, Spoon, TrackEstimate, closest_points
from services.safety.reference import ReferenceTracker
from services.safety.speed import SpeedCheck, SpeedVerdict

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

RETRACT_JOINT_STEP = 0.3  # rad, largest change of a joint in one Gauss-Newton step of a retract's solve
UR5E_JOINT_VELOCITY = 3.14  # rad/s, every joint (UR5e datasheet; the sim's sim.velocity_limits)


class MonitorState(enum.Enum):
    STARTING = "starting"  # no joint_states yet (published as fault)
    OK = "ok"
    TRIPPED = "tripped"
    FAULT = "fault"

    @property
    def wire(self) -> str:
        """The SafetyStatus.state this state is published as."""
        return "fault" if self is MonitorState.STARTING else self.value


# ---- events (facts the Monitor established)


@dataclass(frozen=True, slots=True)
class Fresh:
    """A fresh joint state arrived and every estimator is below its threshold."""


@dataclass(frozen=True, slots=True)
class Trip:
    reason: str
    head: bool = False  # the guard's head rule tripped (else a contact or a hand): sets the retract's floor pace


@dataclass(frozen=True, slots=True)
class InputFault:
    """Inputs stale, or the monitor itself was stalled."""

    reason: str


@dataclass(frozen=True, slots=True)
class ResetRequest:
    still: bool  # every joint slower than still_velocity
    clear: bool  # every estimate below reset_fraction of its threshold
    fresh: bool  # joint_states are fresh
    detail: str  # why not, for the reply


Event = Fresh | Trip | InputFault | ResetRequest


# ---- commands


@dataclass(frozen=True, slots=True)
class Hold:
    reason: str
    retract: bool = False  # follow the hold with a retract (reaction = retract, inside the sphere)
    head: bool = False  # caused by a head closing in (the retract's floor pace is head_speed, else contact_speed)


@dataclass(frozen=True, slots=True)
class ResetReply:
    ok: bool
    reason: str


Command = Hold | ResetReply


def transition(state: MonitorState, event: Event, *, retract: bool = False) -> tuple[MonitorState, list[Command]]:
    """The monitor's state machine: next state and the commands to send."""
    S = MonitorState  # noqa: N806 - a short alias keeps the table readable
    if isinstance(event, Fresh):
        return (S.OK, []) if state is S.STARTING else (state, [])
    if isinstance(event, Trip):
        if state in (S.OK, S.STARTING):
            return S.TRIPPED, [Hold(event.reason, retract=retract, head=event.head)]
        return state, []  # already latched and holding
    if isinstance(event, InputFault):
        if state is S.STARTING:
            return state, []  # nothing measured, nothing to hold
        if state is S.FAULT:
            return state, []
        return S.FAULT, [Hold(event.reason)]
    # ResetRequest
    if state is S.OK:
        # Nothing latched here, but the sim's gate may be (it held on a heartbeat gap, or this monitor is new
        # to it): the grant counts, and the gate reopens on the next heartbeat.
        return state, [ResetReply(True, "not tripped: reset granted (a sim's gate that held reopens)")]
    if state is S.STARTING:
        return state, [ResetReply(False, "no joint_states yet: start the sim, then reset")]
    if event.still and event.clear and event.fresh:
        return S.OK, [ResetReply(True, f"reset from {state.value}")]
    return state, [ResetReply(False, f"reset refused, still {state.value}: {event.detail}")]


@dataclass(frozen=True, slots=True)
class Outgoing:
    """What the node publishes after an input: trajectories (hold first) and a reply, if any."""

    trajectories: tuple[JointTrajectory, ...] = ()
    reply: ResetReply | None = None
    changed: bool = False  # the state changed, or a reset was granted: publish a status at once


class Monitor:
    """Estimators, reference, freshness checks and the latched state of the safety service."""

    def __init__(
        self,
        cfg: SafetyConfig,
        robot: RobotModel,
        *,
        head_center: Array,
        limits: Limits,
        guard: PersonGuard | None = None,
        scene: SceneChecker | None = None,
        joint_velocity: float = UR5E_JOINT_VELOCITY,
        speed: SpeedCheck | None = None,
        holder: HolderWatch | None = None,
        instance: str = "",
    ) -> None:
        self.cfg = cfg
        self.instance = instance  # this monitor's id in its heartbeats (its liveliness token's last chunk)
        self.resets = 0  # resets granted: the sim's gate reopens after a block only when this grows
        self.judged = 0  # joint states given to on_joint_state: the heartbeat reports it (the rate judged)
        self.guard = guard  # None: no person tracking (contact estimators only)
        self.scene = scene  # the way back of a retract is checked in it (None: every line counts as clear)
        self.joint_velocity = joint_velocity  # rad/s, the arm's joint speed limit a retract stays under
        self.reaction = reaction.State()
        self.threat: Array | None = None  # m (3,), the hand a reaction backs away from (None: the head)
        self._steps: dict[tuple[bytes, bytes], Array | None] = {}  # retract joint steps tried on this state
        self.speed = speed  # None: no body-model speed check
        self.holder = holder or HolderWatch(expected=False, stale_after_s=cfg.holder_stale_s)
        self._tips: dict[tuple[int, int], Array] = {}  # (reference version, sim time ns) -> commanded tool position
        self.speed_verdict: SpeedVerdict | None = None  # the last state's (None: at rest, or cleared by the bound)
        self.alert: Alert | None = None
        self.kin = Kinematics(robot)
        self.limits = limits
        self.estimators: list[PaperEstimator | TrackingEstimator | MomentumObserver] = []
        for name in cfg.estimators:
            if name == "paper":
                self.estimators.append(PaperEstimator(cfg.paper))
            elif name == "tracking":
                self.estimators.append(TrackingEstimator(cfg.tracking))
            else:
                self.estimators.append(MomentumObserver(cfg.momentum, self.kin))
        # Only what an active estimator reads is computed (each is an FK per joint state).
        self.needs_reference = any(isinstance(e, TrackingEstimator) for e in self.estimators)
        self.needs_goal = any(isinstance(e, PaperEstimator) for e in self.estimators)
        self.reference = ReferenceTracker(limits, np.zeros(6))
        self.head_center = np.asarray(head_center, dtype=np.float64)
        self.state = MonitorState.STARTING
        self.reason = "no joint_states yet"
        self.last_js: JointState | None = None
        self.last_js_wall: float | None = None
        self.last_tick_wall: float | None = None
        self.first_wall: float | None = None
        self.estimates: dict[str, Estimate] = {}
        self.deciding: Estimate | None = None
        self.phase = "none"
        self.x_actual = np.zeros(3)
        self.holds = 0
        self.refusal = ""  # the last reset refused for a force at rest, shown in the status until a grant or a hold

    # -- inputs

    def on_trajectory(self, traj: JointTrajectory) -> None:
        self.reference.on_trajectory(traj)

    def on_sim_status(self, t: float, state: str, trajectory_id: str, stopping_s: float = 0.0) -> None:
        self.reference.on_sim_status(t, state, trajectory_id, "", stopping_s)

    def on_person(self, percept: PersonPercept) -> None:
        """One perceived frame (perception/person), stamped with its capture time: the person's only input.

        The guard filters it; the safety sphere follows the head's latest estimate (the raw frame
        without a guard). A frame without the face leaves the sphere where the head was last seen.
        """
        t = percept.stamp_ns * 1e-9
        head = None if percept.head_center is None else np.array(percept.head_center, dtype=np.float64)
        hand = None if percept.hand_center is None else np.array(percept.hand_center, dtype=np.float64)
        if self.guard is not None:
            self.guard.on_person(t, head, hand)
            est = self.guard.head_estimate(t)
            if est is not None:
                self.head_center = est.position
        elif head is not None:
            self.head_center = head

    def on_holder(self, hs: HolderState, wall: float) -> Outgoing:
        """The spoon holder's sensors: a spoon that came off is a latched hold with the caregiver's message; a push
        on the spoon past ``holder_trip_n`` is a contact (the holder's spring is the one force sensor at the tip)."""
        t = hs.stamp_ns * 1e-9
        if self.holder.take(hs):
            return self._apply(Trip(f"{HOLDER_RELEASED} (holder: coupling open, t {t:.3f} s)"), wall)
        if hs.force > self.cfg.holder_trip_n and self.state in (MonitorState.OK, MonitorState.STARTING):
            inside = float(np.linalg.norm(self.x_actual - self.head_center)) < self.cfg.safety_radius
            why = f"holder: {hs.force:.1f} N > {self.cfg.holder_trip_n:.1f} N pushing the spoon back (t {t:.3f} s)"
            self.deciding = None
            return self._apply(Trip(why), wall, retract=inside and self.cfg.reaction == "retract")
        return Outgoing()

    def head_estimate(self, t: float) -> TrackEstimate | None:
        """The perceived head's filtered centre and velocity at sim time ``t`` s (None: no guard, or no track)."""
        return None if self.guard is None else self.guard.head_estimate(t)

    def mirror_joint_state(self, js: JointState) -> None:
        """A joint state not judged (a newer one waits behind it): the reference mirror alone takes it, as where the
        arm was then (the sim's holds and plans begin at such states)."""
        if self.last_js is not None and js.stamp_ns <= self.last_js.stamp_ns:
            return
        self.reference.on_joint_state(js.stamp_ns * 1e-9, np.array(js.position), np.array(js.velocity))

    def on_joint_state(self, js: JointState, wall: float) -> Outgoing:
        """Run every estimator on one joint state received at wall time ``wall`` s."""
        self.judged += 1
        previous = self.last_js
        self.last_js, self.last_js_wall = js, wall
        if previous is not None and js.stamp_ns < previous.stamp_ns:
            return self._clock_went_back(previous, js, wall)
        stalled = self._stalled(wall)
        if stalled is not None:
            # Woken from a stop (SIGSTOP, a long GC pause): the reference and the person track are as old as
            # the stop, so judging this state would blame a contact on our own pause. Say what happened.
            return self._apply(stalled, wall)
        t = js.stamp_ns * 1e-9
        silent = self.holder.silent(t)
        if silent is not None:  # the spoon's force limit unseen: judge nothing else, hold
            if self.state is MonitorState.STARTING:
                self.reason = silent
            return self._apply(InputFault(silent), wall)
        q, v, tau = (np.array(x, dtype=np.float64) for x in (js.position, js.velocity, js.effort))
        self.reference.on_joint_state(t, q, v)
        if self.reference.unmirrored:
            return self._apply(InputFault(self.reference.unmirrored), wall)  # no reference: judge nothing, hold
        x = self.kin.tool_position(q)
        self.x_actual = x
        if self.guard is not None:
            head = self.guard.head_estimate(t)  # predicted to now: the frames are a latency old
            if head is not None:
                self.head_center = head.position
        inside = float(np.linalg.norm(x - self.head_center)) < self.cfg.safety_radius
        self.phase = "contact" if inside else self.reference.phase
        sample = Sample(
            t=t,
            q=q,
            v=v,
            effort=tau,
            x_actual=x,
            x_reference=self._nearest_reference(t, x) if self.needs_reference else x,
            x_goal=self.kin.tool_position(self.reference.goal()) if self.needs_goal else x,
            phase=self.phase,
        )
        tripped: list[Estimate] = []
        for est in self.estimators:
            e = est.update(sample)
            self.estimates[e.name] = e
            if e.over:
                tripped.append(e)
        self.alert = self._guard(t, q, v, x, inside, moving=self._moving(t, v))
        if self.state is MonitorState.TRIPPED and self.reaction.phase is not reaction.Phase.NONE:
            return self._react(t, q, x)  # latched: the reaction goes on, judged on this state
        too_fast = self._speed_check(t, q, v)
        retract = inside and self.cfg.reaction == "retract"
        if self.alert is not None and not tripped:
            event: Event = Trip(f"person: {self.alert.reason} (phase {self.phase}, t {t:.3f} s)", self.alert.head)
            if self.state in (MonitorState.OK, MonitorState.STARTING):
                self.deciding = None
            # A head closing in near the face, or a hand that itself comes at the spoon (anywhere): back away
            # from it. A hand the spoon is moving into, while the hand is still: the hold is the answer.
            moving_hand = self.alert.hand is not None and self.alert.hand_speed > self.cfg.proximity.closing_speed
            if moving_hand and self.state in (MonitorState.OK, MonitorState.STARTING):
                self.threat = self.alert.hand
            away = (retract and self.alert.head) or (moving_hand and self.cfg.reaction == "retract")
            return self._apply(event, wall, retract=away)
        if tripped:
            worst = max(tripped, key=lambda e: e.filtered_n / e.threshold_n)
            names = "+".join(e.name for e in tripped)
            reason = (
                f"{names}: {worst.filtered_n:.1f} N > {worst.threshold_n:.1f} N "
                f"(phase {self.phase}, gain {worst.gain:g}, t {t:.3f} s)"
            )
            event = Trip(reason)  # a head closing in at the same time sets the retract's pace (reaction.start)
            if self.state in (MonitorState.OK, MonitorState.STARTING):
                self.deciding = worst
                # What the estimators saw, for the log: a false trip is found from this (the mirror's motion and
                # when it began, the tool's offset from its reference, every estimator's reading).
                off = (sample.x_reference - x) * 1e3
                readings = ", ".join(f"{n} {e.filtered_n:.1f} N" for n, e in self.estimates.items())
                logger.warning(
                    "trip at t %.3f s: %s; reference: %r from t %.3f s (%s), tool %.2f mm off it (%.2f, %.2f, "
                    "%.2f); speeds %s rad/s",
                    t,
                    readings,
                    self.reference.active_id,
                    self.reference.t_start,
                    self.reference.phase,
                    float(np.linalg.norm(off)),
                    *off,
                    np.round(v, 3).tolist(),
                )
        elif too_fast is not None:
            if self.state in (MonitorState.OK, MonitorState.STARTING):
                self.deciding = None
            # Too fast for the body model: hold where it is (a retract would be one more motion near the person).
            return self._apply(Trip(f"speed: {too_fast} (phase {self.phase}, t {t:.3f} s)"), wall)
        else:
            if self.first_wall is None:
                self.first_wall = wall
            if self.state is MonitorState.STARTING and wall - self.first_wall < self.cfg.startup_s:
                return Outgoing()  # start-up: report fault a little longer, so the sim's gate sees fault -> ok
            event = Fresh()
        return self._apply(event, wall, retract=retract)

    def _guard(self, t: float, q: Array, v: Array, tip: Array, inside: bool, *, moving: bool) -> Alert | None:
        if self.guard is None:
            return None
        flange, twist = self.kin.flange_and_twist(q, v)
        spoon = Spoon(tip=tip, flange=flange, velocity=twist[:3], omega=twist[3:])
        # Within reach of the person: the spoon (flange to tip) within `reach` of the head as last perceived (the
        # scene's rest position before any frame), by the arm's own FK: what the monitor knows, never the truth.
        near, _ = closest_points(flange, tip, self.head_center, self.head_center)
        in_reach = float(np.linalg.norm(near - self.head_center)) < self.cfg.proximity.reach
        return self.guard.check(spoon, t=t, near_face=inside, moving_in_reach=moving and in_reach)

    def _moving(self, t: float, v: Array) -> bool:
        """The arm moves: a joint measured, or commanded by the mirrored reference, at ``still_velocity`` or faster
        (the speed below which a reset counts the arm as still)."""
        commanded = self.reference.velocity(t)
        return max(float(np.max(np.abs(v))), float(np.max(np.abs(commanded)))) >= self.cfg.still_velocity

    def _speed_check(self, t: float, q: Array, v: Array) -> str | None:
        """Why the measured or commanded approach speeds exceed the body-model limit, or None."""
        if self.speed is None:
            return None
        commanded = self.reference.velocity(t)
        if self.speed.at_rest(v, commanded):  # nothing can be over the floor: spare the 250 Hz loop the work
            self.speed_verdict = None
            return None
        # The head as perceived: the guard's filtered track (self.head_center follows it). None: the bound showed
        # every probe below monitor_exact_above of every threshold (services/safety/speed.py).
        self.speed_verdict = verdict = self.speed.judge(q, v, commanded=commanded, head_center=self.head_center)
        return (verdict.reason or None) if verdict is not None else None

    def _clock_went_back(self, previous: JointState, js: JointState, wall: float) -> Outgoing:
        """The sim's clock went back: a restarted sim (its arm where it starts), or a recording played
        into the bus. Nothing mirrored or filtered so far belongs to it: start the reference and the
        estimators afresh from this state, and fault, so that only a reset (arm still, estimates low)
        lets the arm move again."""
        self.reference = ReferenceTracker(self.limits, np.zeros(6))
        self._tips.clear()  # the new tracker's versions start again
        self.reference.on_joint_state(js.stamp_ns * 1e-9, np.array(js.position), np.array(js.velocity))
        for est in self.estimators:
            est.reset()
        self.estimates = {}
        why = f"joint_states went back in time ({previous.stamp_ns * 1e-9:.3f} s -> {js.stamp_ns * 1e-9:.3f} s)"
        return self._apply(InputFault(f"{why}: a restarted sim? judging afresh; reset to move again"), wall)

    def _nearest_reference(self, t: float, x: Array) -> Array:
        """The commanded tool position nearest ``x`` within one step of timing slack, m (3,)."""
        slack = self.cfg.tracking.reference_slack_s
        times = (t - slack, t, t + slack) if slack > 0 else (t,)
        refs = [self._reference_tip(tt) for tt in times]
        return min(refs, key=lambda r: float(np.linalg.norm(r - x)))

    def _reference_tip(self, t: float) -> Array:
        """The commanded tool position at sim time ``t``, m (3,): FK once per time and plan change (the slack
        around one state's time is the next state's, 4 ms on)."""
        key = (self.reference.version, round(t * 1e9))
        tip = self._tips.get(key)
        if tip is None:
            if len(self._tips) >= 8:
                self._tips.clear()
            tip = self._tips[key] = self.kin.tool_position(self.reference.reference(t))
        return tip

    def tick(self, wall: float) -> Outgoing:
        """Heartbeat tick at wall time ``wall`` s: check that inputs are fresh and that we ran."""
        if self.first_wall is None:
            self.first_wall = wall
        stalled = self._stalled(wall, ticked=True)
        if stalled is not None:
            return self._apply(stalled, wall)
        if self.last_js_wall is not None:
            age = wall - self.last_js_wall
            if age > self.cfg.stale_after_s:
                ms = self.cfg.stale_after_s * 1000
                return self._apply(InputFault(f"joint_states stale: {age * 1000:.0f} ms old (> {ms:.0f} ms)"), wall)
        return Outgoing()

    def _stalled(self, wall: float, *, ticked: bool = False) -> InputFault | None:
        """A fault if the heartbeat timer last ran more than hang_gap_s before ``wall`` (``ticked``: it runs now)."""
        gap = None if self.last_tick_wall is None else wall - self.last_tick_wall
        if ticked:
            self.last_tick_wall = wall
        if gap is not None and gap > self.cfg.hang_gap_s:
            return InputFault(f"safety monitor stalled for {gap * 1000:.0f} ms (hung?)")
        return None

    def reset(self, wall: float) -> Outgoing:
        """A reset request on safety/reset at wall time ``wall`` s."""
        problems = []
        still = fresh = False
        if self.last_js is not None and self.last_js_wall is not None:
            speed = float(np.max(np.abs(self.last_js.velocity)))
            still = speed < self.cfg.still_velocity
            if not still:
                problems.append(f"arm moving ({speed:.3f} rad/s >= {self.cfg.still_velocity} rad/s)")
            fresh = wall - self.last_js_wall <= self.cfg.stale_after_s
            if not fresh:
                problems.append("joint_states stale")
        high = [
            f"{e.name} {e.filtered_n:.1f} N >= {self.cfg.reset_fraction * e.threshold_n:.1f} N"
            for e in self.estimates.values()
            if e.filtered_n >= self.cfg.reset_fraction * e.threshold_n
        ]
        rest = self._at_rest(high) if high and still else ""
        if rest:
            problems.append(rest)
        else:
            problems += high
        holder = self.holder.problem(self.last_js.stamp_ns * 1e-9) if self.last_js is not None else None
        if holder is not None:
            problems.append(holder)
        if self.alert is not None:
            problems.append(f"person: {self.alert.reason}")
        clear = not high and self.alert is None and holder is None
        out = self._apply(ResetRequest(still, clear, fresh, "; ".join(problems) or "-"), wall)
        # A refusal for a force at rest stays in the status reason until the next grant or hold, so whoever reads the
        # heartbeat sees why the arm cannot be released, not only the trip of minutes ago.
        self.refusal = f"reset refused: {rest}" if rest and out.reply is not None and not out.reply.ok else ""
        return out

    def _at_rest(self, high: list[str]) -> str:
        """Why a still arm's estimates refuse a reset: a real contact when the joints carry the load (the momentum
        observer, which needs no reference, reads it too), else a reading with no load behind it (model error)."""
        momentum = self.estimates.get("momentum")
        if momentum is None:
            return f"{'; '.join(high)} with the arm at rest: a contact, or the arm off its reference"
        bound = self.cfg.reset_fraction * momentum.threshold_n
        if momentum.filtered_n >= bound:
            return (
                f"a real contact at rest: {'; '.join(high)}, the joints carrying it: free the spoon (move the person "
                "or the obstacle away from it), then reset"
            )
        return (
            f"{'; '.join(high)} with the arm at rest but no load on the joints (momentum {momentum.filtered_n:.1f} N "
            f"< {bound:.1f} N): not a contact, the arm is off the reference mirrored for it"
        )

    # -- state machine application

    def _apply(self, event: Event, wall: float, *, retract: bool = False) -> Outgoing:
        before = self.state
        self.state, commands = transition(self.state, event, retract=retract)
        trajectories: list[JointTrajectory] = []
        reply = None
        for cmd in commands:
            if isinstance(cmd, Hold):
                self.reason, self.refusal = cmd.reason, ""
                trajectories += self._hold_trajectories(cmd)
            else:
                reply = cmd
                self.resets += cmd.ok
        if self.state is MonitorState.OK and before is not MonitorState.OK:
            self.reason, self.deciding = "", None
            self.reaction = reaction.State()  # a granted reset ends the reaction
            self.threat = None
        if self.state is MonitorState.FAULT and isinstance(event, InputFault) and before is not MonitorState.FAULT:
            self.deciding = None
        granted = reply is not None and reply.ok
        return Outgoing(tuple(trajectories), reply, self.state is not before or granted)

    def _hold_trajectories(self, cmd: Hold) -> list[JointTrajectory]:
        if self.last_js is None:
            return []
        q = np.array(self.last_js.position, dtype=np.float64)
        t = self.last_js.stamp_ns * 1e-9
        self.holds += 1
        hold = hold_trajectory(f"safety-hold-{self.holds}", "safety", q, self.last_js.stamp_ns)
        self.reference.hold_now(t, q)
        out = [hold]
        if cmd.retract and self.cfg.retract.distance > 0:
            self.reaction, move = reaction.start(
                self.cfg.retract, self._observation(t, q), path_clear=self._path_clear(q), contact=not cmd.head
            )
            if move is None:
                self.reason += "; no clear way back: holding"
            else:
                out.append(self._retract(q, move))
        return out

    def _react(self, t: float, q: Array, x: Array) -> Outgoing:
        """One joint state of the reaction under way: a faster retract, a stop, or nothing."""
        self.reaction, cmd = reaction.react(
            self.cfg.retract, self.reaction, self._observation(t, q), path_clear=self._path_clear(q)
        )
        if isinstance(cmd, reaction.Retract):
            self.holds += 1
            return Outgoing((self._retract(q, cmd),))
        if isinstance(cmd, reaction.Stop):
            self.reason = f"{self.reason}; {cmd.reason}: holding"
            return Outgoing(tuple(self._hold_trajectories(Hold(self.reason))), changed=True)
        return Outgoing()

    def _observation(self, t: float, q: Array) -> reaction.Observation:
        a = self.alert
        force = np.zeros(3)
        for est in self.estimators:
            if isinstance(est, MomentumObserver):
                force = est.tool_wrench[:3].copy()
        if self.threat is not None:  # backing away from a hand: it is the threat, and its speed the pace's
            hand = a is not None and a.hand is not None
            return reaction.Observation(
                t=t,
                tool=self.kin.tool_position(q),
                threat=self.threat if not hand else a.hand,  # type: ignore[union-attr]
                head_closing=a.hand_speed if hand else 0.0,  # type: ignore[union-attr]
                hand_alert=False,
                contact_force=force,
                head=self.head_center,
            )
        return reaction.Observation(
            t=t,
            tool=self.kin.tool_position(q),
            threat=self.head_center,
            head_closing=a.closing_speed if a is not None and a.head else 0.0,
            hand_alert=a is not None and not a.head and np.isfinite(a.separation),
            contact_force=force,
            head=self.head_center,
        )

    def _path_clear(self, q: Array) -> reaction.PathClear:
        """Can the tip go straight from where it is at ``q`` to a point: a joint step that reaches it along the
        line (``_retract_step``), clear of the scene and of the arm itself on the way (joint path)."""
        scene = self.scene

        def clear(a: Array, b: Array) -> bool:
            dq = self._retract_step(q, b)
            return dq is not None and (scene is None or scene.path_clear(q, q + dq))

        return clear

    def _retract_step(self, q: Array, target: Array) -> Array | None:
        """Joint step, rad (6,), taking the tip to ``target`` m with the spoon's orientation kept, or None when
        there is none near: the solve misses the target by > 2 mm, or its joint-space line bows > 2 cm off the
        straight tool line (the sim interpolates joints, not the tool)."""
        key = (q.tobytes(), np.round(target, 9).tobytes())
        if key in self._steps:
            return self._steps[key]
        x0 = self.kin.tool_position(q)
        dq = np.zeros(6)
        for _ in range(4):  # Gauss-Newton on the tip; the 6-D step with zero rotation keeps the spoon level
            _, _, _, jac = self.kin.dynamics(q + dq, np.zeros(6))
            dx = target - self.kin.tool_position(q + dq)
            step = np.linalg.solve(jac.T @ jac + 1e-6 * np.eye(6), jac.T @ np.concatenate([dx, np.zeros(3)]))
            dq += np.clip(step, -RETRACT_JOINT_STEP, RETRACT_JOINT_STEP)
        ok = float(np.linalg.norm(self.kin.tool_position(q + dq) - target)) <= 0.002
        line = target - x0
        for s in (0.25, 0.5, 0.75):
            if not ok:
                break
            ok = float(np.linalg.norm(self.kin.tool_position(q + dq * s) - (x0 + line * s))) <= 0.02
        if len(self._steps) > 64:
            self._steps.clear()
        self._steps[key] = dq if ok else None
        return self._steps[key]

    def _retract(self, q: Array, move: reaction.Retract) -> JointTrajectory:
        """The retract line as one trajectory point: ``move.distance`` m along its direction, the spoon level,
        at its mean pace, or slower where a joint would exceed its speed limit."""
        dq = self._retract_step(q, self.kin.tool_position(q) + move.direction * move.distance)
        if dq is None:  # reaction._line only offers lines _path_clear accepted
            raise AssertionError("retract line without a joint step")
        # The sim's cubic from rest peaks at 1.5 x the mean speed and at 6·d/T² of acceleration: keep every joint
        # within 90 % of its speed limit and the tip within max_acceleration.
        duration = max(
            move.distance / move.speed,
            1.5 * float(np.max(np.abs(dq))) / (0.9 * self.joint_velocity),
            float(np.sqrt(6.0 * move.distance / self.cfg.retract.max_acceleration)),
        )
        return JointTrajectory(
            id=f"safety-retract-{self.holds}",
            source="safety",
            phase="retract",
            waypoint="retract",
            stamp_ns=self.last_js.stamp_ns if self.last_js else 0,
            joint_names=JOINT_NAMES,
            points=(TrajectoryPoint(positions=tuple(q + dq), velocities=(0.0,) * 6, time_from_start=duration),),
        )

    # -- output

    def status(self, seq: int) -> SafetyStatus:
        """The heartbeat: the verdict, and the deciding (tripped) or the largest (ok) estimate."""
        e = self.deciding
        if e is None and self.estimates:
            e = max(self.estimates.values(), key=lambda x: x.filtered_n / x.threshold_n)
        names = "+".join(self.cfg.estimators)
        if self.state is MonitorState.TRIPPED and self.reason:
            names = self.reason.split(":", 1)[0]
        return SafetyStatus(
            stamp_ns=self.last_js.stamp_ns if self.last_js else 0,
            seq=seq,
            state=self.state.wire,
            estimator=names,
            force_n=e.force_n if e else 0.0,
            filtered_n=e.filtered_n if e else 0.0,
            threshold_n=e.threshold_n if e else 0.0,
            phase=self.phase,
            gain=e.gain if e else 0.0,
            reason="" if self.state is MonitorState.OK else "; ".join(r for r in (self.reason, self.refusal) if r),
            estimator_names=tuple(self.estimates),
            estimator_filtered_n=tuple(x.filtered_n for x in self.estimates.values()),
            instance=self.instance,
            resets=self.resets,
            judged=self.judged,
        )
