"""The perceived mouth, its frame, and when to approach it (issue 13): pure, time passed in.

The planner reads only ``perception/person`` (a camera's frames: late, noisy, sometimes
without the face). :class:`MouthTracker` filters the mouth point (an alpha-beta filter per
axis, predicted to the asking time) and the facing direction (a low-pass of the unit
vector), and says how old its last face is and why it has none.

A waypoint in the mouth frame (``frame = "mouth"``) is configured where it lies for the
person at rest; :class:`MouthFrame` carries it along with the perceived mouth: the offset
from the resting mouth, expressed in the resting mouth frame, is put back in the perceived
one. The frame's axes are the facing direction made horizontal (``out``, towards the robot),
world up, and ``side`` = up × out; the spoon keeps its configured tilt (level) and turns
about the vertical with the face.

:class:`Approach` decides, at each servo tick, whether the spoon goes on to its target,
waits at a standoff (the face turned away, moving fast, or not seen), resumes (the person
still again for a while) or gives up (waited too long): the planner's only judgement about
the person. The safety monitor judges contact and separation on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.messages import PersonPercept

Array = npt.NDArray[np.float64]

_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True, slots=True)
class MouthConfig:
    """The [planner.mouth] table: how the planner follows, waits for and gives up on the mouth."""

    filter_alpha: float  # alpha-beta filter position gain per frame (0..1]
    filter_beta: float  # its velocity gain per frame (0..alpha)
    facing_tau_s: float  # s, time constant of the facing low-pass
    lost_after_s: float  # s without a face frame: the mouth counts as not seen
    turn_limit_deg: float  # deg, facing this far from its rest direction (about the vertical or tipped): wait
    resume_turn_deg: float  # deg, back within this to count as facing the spoon again
    fast_speed: float  # m/s, perceived mouth speed above this: wait
    resume_speed: float  # m/s, below this to count as still
    still_s: float  # s the person must be facing and still before the spoon moves on after a wait
    give_up_s: float  # s of waiting, in all, after which the cycle gives up and the spoon goes home
    standoff: float  # m, the spoon waits this far out from the mouth along the last good facing
    target_tau_s: float  # s, time constant of the low-pass the carried target goes through
    follow_speed: float  # m/s, the spoon's speed limit once it has reached the target (following it)
    retarget_distance: float  # m, the target moved this far since the last trajectory: plan a new one
    retarget_angle_deg: float  # deg, or turned this far
    replan_period_s: float  # s of sim time, shortest time between two trajectories
    lead_s: float  # s of wall time (x the sim's pace): a new trajectory takes over this long after its planning state
    dwell_s: float  # s the spoon stays at the mouth, following it, before the retract
    arrive_tolerance: float  # m, the measured tip this close to a reached target counts as arrived
    max_acceleration: float  # m/s², spoon tip, each axis (Ruckig)
    max_jerk: float  # m/s³, spoon tip, each axis
    yaw_rate: float  # rad/s, the spoon's turn about the vertical
    yaw_acceleration: float  # rad/s²
    yaw_jerk: float  # rad/s³
    max_refused_handovers: int  # hand-overs the sim refuses in a row before the segment ends in its hold

    def check(self) -> list[str]:
        """Problems, as 'name: why' (empty: fine)."""
        out = []
        if not 0 < self.filter_alpha <= 1 or not 0 <= self.filter_beta <= self.filter_alpha:
            out.append("filter_alpha must be in (0, 1] and filter_beta in [0, filter_alpha]")
        if self.resume_turn_deg > self.turn_limit_deg or self.resume_speed > self.fast_speed:
            out.append("resume_turn_deg and resume_speed must not exceed turn_limit_deg and fast_speed")
        for name in (
            "facing_tau_s",
            "lost_after_s",
            "turn_limit_deg",
            "fast_speed",
            "give_up_s",
            "standoff",
            "target_tau_s",
            "follow_speed",
            "retarget_distance",
            "retarget_angle_deg",
            "replan_period_s",
            "lead_s",
            "arrive_tolerance",
            "max_acceleration",
            "max_jerk",
            "yaw_rate",
            "yaw_acceleration",
            "yaw_jerk",
        ):
            if not getattr(self, name) > 0:
                out.append(f"{name} must be positive")
        if self.max_refused_handovers < 1:
            out.append(f"max_refused_handovers must be at least 1, got {self.max_refused_handovers}")
        for name in ("still_s", "dwell_s", "resume_turn_deg", "resume_speed"):
            if getattr(self, name) < 0:
                out.append(f"{name} must be >= 0")
        return out


def horizontal(v: Array) -> Array:
    """``v`` projected on the horizontal plane and normalised (the robot's -x if it is vertical)."""
    h = np.array([v[0], v[1], 0.0])
    n = float(np.linalg.norm(h))
    return h / n if n > 1e-9 else np.array([-1.0, 0.0, 0.0])


@dataclass(frozen=True, slots=True)
class MouthFrame:
    """A mouth point (m, base frame) and the frame the spoon approaches it in."""

    point: Array  # (3,)
    facing: Array  # (3,) unit, the direction the mouth faces (towards the spoon when facing it)

    @property
    def rotation(self) -> Array:
        """Columns out, side, up: the facing made horizontal, up × out, world up."""
        out = horizontal(self.facing)
        side = np.cross(_UP, out)
        return np.column_stack([out, side, _UP])

    def carry(self, rest: MouthFrame, position: Array, rotation: Array) -> tuple[Array, Array]:
        """Where a pose configured for the ``rest`` mouth (position (3,), rotation (3, 3)) lies for this one."""
        r_rest, r_now = rest.rotation, self.rotation
        offset = r_rest.T @ (np.asarray(position, dtype=np.float64) - rest.point)
        return self.point + r_now @ offset, r_now @ r_rest.T @ np.asarray(rotation, dtype=np.float64)

    def standoff(self, distance: float) -> Array:
        """The point ``distance`` m out from the mouth along its horizontal facing."""
        return self.point + distance * horizontal(self.facing)


@dataclass(frozen=True, slots=True)
class MouthEstimate:
    """What the tracker knows at a time: the filtered frame (None before any face), its speed and age."""

    frame: MouthFrame | None
    speed: float  # m/s, the filtered mouth point's speed
    age: float  # s of frame time from the last frame with a face to the latest frame (inf before any face)
    lost: str  # why the latest frame has no face ('' when it has one, 'none' before any frame, 'silent': no frames)


class MouthTracker:
    """Filters perception/person frames into the mouth's estimate (sim time, s)."""

    def __init__(self, cfg: MouthConfig) -> None:
        self.cfg = cfg
        self.t: float | None = None  # capture time of the last face frame
        self.x = np.zeros(3)
        self.v = np.zeros(3)
        self.facing = np.array([-1.0, 0.0, 0.0])
        self.lost = "none"
        self.latest: float | None = None  # capture time of the latest frame, with a face or not
        self.latest_wall = -math.inf  # when it arrived (the caller's clock, s)
        self.period = 1.0 / 30.0  # s, the frame period the filter's gains are per (learned from the frames)

    def on_percept(self, p: PersonPercept, wall: float = 0.0) -> None:
        """One frame, arrived at ``wall`` (s, the caller's monotonic clock)."""
        t = p.stamp_ns * 1e-9
        if self.latest is None or t > self.latest:
            self.latest, self.latest_wall = t, wall
        if not p.face_visible or p.mouth is None or p.facing is None:
            self.lost = p.lost or "no_face"
            return
        self.lost = ""
        z = np.array(p.mouth, dtype=np.float64)
        f = np.array(p.facing, dtype=np.float64)
        if self.t is None or t - self.t > 10 * self.cfg.lost_after_s:
            self.t, self.x, self.v, self.facing = t, z, np.zeros(3), f / np.linalg.norm(f)
            return
        dt = t - self.t
        if dt <= 0:
            return  # an old or repeated frame
        self.period += 0.1 * (min(dt, 0.2) - self.period)
        a, b = self.cfg.filter_alpha, self.cfg.filter_beta * (dt / self.period)
        pred = self.x + self.v * dt
        r = z - pred
        self.x = pred + a * r
        self.v = self.v + (b / dt) * r
        k = 1.0 - math.exp(-dt / self.cfg.facing_tau_s)
        g = self.facing + k * (f - self.facing)
        self.facing = g / np.linalg.norm(g)
        self.t = t

    def estimate(self, t: float, wall: float | None = None) -> MouthEstimate:
        """The estimate at sim time ``t``; ``wall`` (the caller's clock) to notice a camera gone silent.

        How long the face has been unseen is counted in the frames' own time (from the last face to the
        latest frame): a pipeline running late, or a sim far faster than real time, delays the frames and
        the joint states alike and must not read as a lost face. Frames that stop coming at all, for
        ``lost_after_s`` of wall time, do.
        """
        if self.t is None:
            return MouthEstimate(None, 0.0, math.inf, self.lost)
        assert self.latest is not None
        age = max(self.latest - self.t, 0.0)
        lost = self.lost
        if wall is not None and wall - self.latest_wall > self.cfg.lost_after_s:
            age, lost = max(age, wall - self.latest_wall), "silent"
        horizon = min(max(t - self.t, 0.0), self.cfg.lost_after_s)  # predict over the frame's latency, never far
        frame = MouthFrame(self.x + self.v * horizon, self.facing.copy())
        return MouthEstimate(frame, float(np.linalg.norm(self.v)), age, lost)


def facing_error_deg(facing: Array, rest: Array) -> float:
    """deg between a facing and the rest facing (turned aside, tipped, or both)."""
    c = float(np.clip(np.dot(facing, rest) / (np.linalg.norm(facing) * np.linalg.norm(rest)), -1.0, 1.0))
    return math.degrees(math.acos(c))


# -- the approach's decisions


@dataclass(frozen=True, slots=True)
class Go:
    """Go on to the target (the waypoint carried along with the perceived mouth)."""

    frame: MouthFrame


@dataclass(frozen=True, slots=True)
class Wait:
    """Wait, at the standoff (m, base frame) in front of the last good mouth, or where the spoon stops (standoff None:
    the face is not seen, so nothing says where backing off leads); ``why`` says what the planner waits for."""

    standoff: Array | None
    frame: MouthFrame  # the last good mouth frame (the spoon faces it while waiting)
    why: str


@dataclass(frozen=True, slots=True)
class GiveUp:
    why: str


Decision = Go | Wait | GiveUp


class Approach:
    """When the spoon may go on to the mouth, for one segment (near_person, at_mouth): see the module docstring."""

    def __init__(self, cfg: MouthConfig, rest: MouthFrame) -> None:
        self.cfg = cfg
        self.rest = rest
        self.good: MouthFrame | None = None  # the last frame the spoon was allowed to go to
        self.waiting_since: float | None = None
        self.waited = 0.0  # s waited in this segment before the current wait
        self.ready_since: float | None = None  # facing and still since (during a wait)
        self.why = ""

    def problem(self, est: MouthEstimate) -> str:
        """Why the spoon must not go on now ('' if it may)."""
        cfg = self.cfg
        waiting = self.waiting_since is not None
        if est.frame is None:
            return "waiting for the face: perception has not seen it yet"
        if est.age > cfg.lost_after_s:
            why = {
                "too_close": "too close to the camera",
                "no_face": "not found",
                "none": "not seen",
                "silent": "no camera frames",
            }.get(est.lost, est.lost or "not seen")
            return f"waiting for the face: {why} for {est.age:.1f} s"
        turned = facing_error_deg(est.frame.facing, self.rest.facing)
        if turned > (cfg.resume_turn_deg if waiting else cfg.turn_limit_deg):
            return f"waiting for the person to face the spoon: turned {turned:.0f}° away"
        if est.speed > (cfg.resume_speed if waiting else cfg.fast_speed):
            return f"waiting for the person to keep still: the mouth moves at {est.speed * 100:.0f} cm/s"
        return ""

    def step(self, t: float, est: MouthEstimate) -> Decision:
        """The decision at sim time ``t`` s."""
        cfg = self.cfg
        why = self.problem(est)
        if self.waiting_since is None:
            if not why:
                assert est.frame is not None
                self.good = est.frame
                return Go(est.frame)
            self.waiting_since, self.ready_since, self.why = t, None, why
        waited = self.waited + (t - self.waiting_since)
        if waited > cfg.give_up_s:
            return GiveUp(f"gave up after waiting {waited:.0f} s: {self.why.removeprefix('waiting ')}")
        if why:
            self.ready_since, self.why = None, why
        else:
            self.ready_since = t if self.ready_since is None else self.ready_since
            if t - self.ready_since >= cfg.still_s:
                self.waited, self.waiting_since, self.why = waited, None, ""
                assert est.frame is not None
                self.good = est.frame
                return Go(est.frame)
        last = self.good or self.rest
        unseen = self.why.startswith("waiting for the face")
        return Wait(None if unseen else last.standoff(cfg.standoff), last, self.why)
