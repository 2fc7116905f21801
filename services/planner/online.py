"""Online, jerk-limited motions of the spoon tip from its current state (issue 13): Ruckig, then IK.

Pure (no Zenoh, no clock): the node calls it at every re-target. The tip's position (3 DoF)
and its turn about the vertical (yaw) are generated together by Ruckig (the Ruckig library's
online trajectory generator, PyPI ``ruckig``) from the state the arm is commanded to have at
the hand-over time (position, velocity and acceleration: the new motion continues the old one
without a jump in acceleration) to the target at rest, within the tip's speed, acceleration
and jerk limits. With phase synchronisation a motion from rest is a straight line. The
samples are solved by the IK service as one path (nearest branch, seeded by the hand-over
configuration) and sent as one joint trajectory whose first point, at ``time_from_start`` 0,
is the hand-over state itself.

The speed limit along it is the phase's tool speed, and below the body-model limit: the
sampled motion's speed towards every body part is checked against v_allowed (common.impact)
and the whole motion slowed until it keeps it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

from common.impact import ImpactModel
from common.messages import JOINT_NAMES, JointTrajectory, TrajectoryPoint
from services.planner.mouth import MouthConfig
from services.planner.path import PlanningError, check_jumps
from services.planner.segments import IkClient

Array = npt.NDArray[np.float64]

_DOF = 4  # x, y, z, yaw
_MAX_SAMPLES = 40  # IK poses per motion: the joint interpolation between them keeps the tip on the line


def tool_yaw(rotation: Array) -> float:
    """rad, the spoon's heading about the vertical (its x axis, the way it points, made horizontal)."""
    return math.atan2(float(rotation[1, 0]), float(rotation[0, 0]))


def rz(yaw: float) -> Array:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class TipState:
    """The spoon tip's commanded state: position (m), velocity (m/s), acceleration (m/s²), yaw and its rates."""

    position: Array
    velocity: Array
    acceleration: Array
    yaw: float
    yaw_rate: float = 0.0
    yaw_acceleration: float = 0.0

    @staticmethod
    def at_rest(position: Array, yaw: float) -> TipState:
        return TipState(np.asarray(position, dtype=np.float64), np.zeros(3), np.zeros(3), yaw)


@dataclass(frozen=True, slots=True)
class TipMotion:
    """A Ruckig motion of the tip; :meth:`at` for its state ``t`` s after its start."""

    trajectory: Trajectory
    target: Array  # m (3,)
    target_yaw: float  # rad
    speed: float  # m/s, the speed limit it was generated under

    @property
    def duration(self) -> float:
        return float(self.trajectory.duration)

    def at(self, t: float) -> TipState:
        p, v, a = self.trajectory.at_time(min(max(t, 0.0), self.duration))
        if t >= self.duration:
            v, a = [0.0] * _DOF, [0.0] * _DOF
        return TipState(np.array(p[:3]), np.array(v[:3]), np.array(a[:3]), float(p[3]), float(v[3]), float(a[3]))


def generate(
    start: TipState, target: Array, target_yaw: float, *, speed: float, cfg: MouthConfig, scale: float = 1.0
) -> TipMotion:
    """The jerk-limited motion from ``start`` to rest at ``target`` (m) facing ``target_yaw`` (rad).

    ``scale`` (0, 1] slows the tip's acceleration and jerk limits (and the yaw's) with it.
    """
    target = np.asarray(target, dtype=np.float64)
    yaw = start.yaw + math.remainder(target_yaw - start.yaw, 2.0 * math.pi)  # the short way round
    d = target - start.position
    norm = float(np.linalg.norm(d))
    share = np.abs(d) / norm if norm > 1e-9 else np.full(3, 1.0 / math.sqrt(3.0))
    inp = InputParameter(_DOF)
    inp.current_position = [*start.position, start.yaw]
    inp.current_velocity = [*start.velocity, start.yaw_rate]
    inp.current_acceleration = [*start.acceleration, start.yaw_acceleration]
    inp.target_position = [*target, yaw]
    inp.target_velocity = [0.0] * _DOF
    inp.target_acceleration = [0.0] * _DOF
    # Per axis, its share of the line from here: a motion from rest along the line then has the tip speed
    # `speed` exactly (phase synchronisation); the floor keeps a small component from starving the others.
    inp.max_velocity = [*(speed * np.maximum(share, 0.2)), cfg.yaw_rate * scale]
    inp.max_acceleration = [*(cfg.max_acceleration * scale * np.maximum(share, 0.2)), cfg.yaw_acceleration * scale]
    inp.max_jerk = [*(cfg.max_jerk * scale * np.maximum(share, 0.2)), cfg.yaw_jerk * scale]
    inp.synchronization = Synchronization.Phase
    traj = Trajectory(_DOF)
    result = Ruckig(_DOF).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        inp.synchronization = Synchronization.Time  # not collinear with the current velocity: time-synchronised
        result = Ruckig(_DOF).calculate(inp, traj)
        if result not in (Result.Working, Result.Finished):
            raise PlanningError(f"Ruckig found no motion to the mouth target ({result})")
    return TipMotion(traj, target, yaw, speed)


def stopping(start: TipState, *, cfg: MouthConfig) -> TipMotion:
    """The jerk-limited stop from ``start`` (velocity to zero, where it ends is where the spoon waits)."""
    inp = InputParameter(_DOF)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = [*start.position, start.yaw]
    inp.current_velocity = [*start.velocity, start.yaw_rate]
    inp.current_acceleration = [*start.acceleration, start.yaw_acceleration]
    inp.target_velocity = [0.0] * _DOF
    inp.target_acceleration = [0.0] * _DOF
    inp.max_velocity = [1.0] * _DOF
    inp.max_acceleration = [cfg.max_acceleration] * 3 + [cfg.yaw_acceleration]
    inp.max_jerk = [cfg.max_jerk] * 3 + [cfg.yaw_jerk]
    traj = Trajectory(_DOF)
    result = Ruckig(_DOF).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise PlanningError(f"Ruckig found no stop ({result})")
    end, _, _ = traj.at_time(traj.duration)
    return TipMotion(traj, np.array(end[:3]), float(end[3]), 0.0)


@dataclass(frozen=True, slots=True)
class JointMotion:
    """A tip motion as joint samples: times from 0 (s), positions, velocities, accelerations (n, 6)."""

    times: Array
    positions: Array
    velocities: Array
    accelerations: Array
    tip: TipMotion
    peak_tip_speed: float  # m/s, over the samples
    peak_approach_use: float  # largest approach speed / v_allowed (body model) over samples and pairs
    peak_joint_velocity: float  # rad/s, over the samples after the first
    peak_joint_acceleration: float  # rad/s², over the samples after the first


def _derivatives(times: Array, q: Array) -> tuple[Array, Array]:
    if len(times) < 3:
        v = np.gradient(q, times, axis=0)
        return v, np.zeros_like(q)
    v = np.gradient(q, times, axis=0, edge_order=2)
    return v, np.gradient(v, times, axis=0, edge_order=2)


def solve_motion(
    tip: TipMotion,
    *,
    tilt: Array,
    handover: tuple[Array, Array, Array],
    ik: IkClient,
    impact: ImpactModel | None,
    sample_dt: float,
    jump_threshold: float,
    head_center: Array | None = None,
) -> JointMotion:
    """Joint samples of ``tip`` every ``sample_dt`` s (at most 40), the orientation Rz(yaw)·``tilt`` at each.

    ``handover`` (q, q̇, q̈) is the arm's commanded joint state at the motion's start: the first sample.
    ``head_center``: the perceived head the body-model limit is judged against (None: the head at rest).
    The body-model use is judged from the second sample on: the first is the hand-over state, given.
    """
    q0, qd0, qdd0 = (np.asarray(x, dtype=np.float64) for x in handover)
    n = max(2, min(_MAX_SAMPLES, math.ceil(tip.duration / sample_dt)))
    times = np.linspace(0.0, tip.duration, n + 1)
    states = [tip.at(float(t)) for t in times[1:]]
    poses = [pin.SE3(rz(s.yaw) @ tilt, s.position) for s in states]
    solutions, _ = ik.solve_path(poses, seed=q0)
    check_jumps(q0, solutions, jump_threshold)
    q = np.vstack([q0, solutions])
    qd, qdd = _derivatives(times, q)
    qd[0], qdd[0] = qd0, qdd0  # the hand-over state exactly: the sim continues from it
    qd[-1], qdd[-1] = 0.0, 0.0  # at rest on the target
    speeds = [float(np.linalg.norm(s.velocity)) for s in states]
    use = 0.0
    if impact is not None:
        for qi, qdi in zip(q[1:], qd[1:], strict=True):
            ev = impact.evaluate(qi, head_center=head_center)
            use = max(use, float(np.max(np.maximum(ev.approach(qdi), 0.0) / ev.allowed)))
    return JointMotion(
        times,
        q,
        qd,
        qdd,
        tip,
        max(speeds, default=0.0),
        use,
        float(np.abs(qd[1:]).max()),
        float(np.abs(qdd[1:-1]).max()) if len(q) > 2 else 0.0,
    )


def plan_motion(
    start: TipState,
    target: Array,
    target_yaw: float,
    *,
    speed: float,
    cfg: MouthConfig,
    tilt: Array,
    handover: tuple[Array, Array, Array],
    ik: IkClient,
    impact: ImpactModel | None,
    joint_velocity: float = math.inf,
    joint_acceleration: float = math.inf,
    sample_dt: float = 0.08,
    jump_threshold: float = 0.2,
    head_center: Array | None = None,
) -> JointMotion:
    """:func:`generate` and :func:`solve_motion`, slowed until the body-model limit and the phase's joint
    velocity and acceleration limits hold (at most 5 tries: the speeds scale with the limit).

    Never below a tenth of ``speed``: what the hand-over state's own speed does cannot be slowed.
    """
    floor, scale = 0.1 * speed, 1.0
    for _ in range(5):
        tip = generate(start, target, target_yaw, speed=speed * scale, cfg=cfg, scale=scale)
        motion = solve_motion(
            tip,
            tilt=tilt,
            handover=handover,
            ik=ik,
            impact=impact,
            sample_dt=sample_dt,
            jump_threshold=jump_threshold,
            head_center=head_center,
        )
        use = max(
            motion.peak_approach_use,
            motion.peak_joint_velocity / joint_velocity,
            math.sqrt(motion.peak_joint_acceleration / joint_acceleration),
        )
        if use <= 1.0 or speed * scale <= floor:
            return motion
        scale = max(floor / speed, scale / use * 0.95)
    return motion


def to_trajectory(
    motion: JointMotion, *, trajectory_id: str, stamp_ns: int, start_ns: int, phase: str, waypoint: str
) -> JointTrajectory:
    """Every sample, the first (the hand-over state) at time_from_start 0, taking over at sim time ``start_ns``."""
    points = tuple(
        TrajectoryPoint(
            positions=tuple(float(x) for x in motion.positions[i]),
            velocities=tuple(float(x) for x in motion.velocities[i]),
            accelerations=tuple(float(x) for x in motion.accelerations[i]),
            time_from_start=float(motion.times[i]),
        )
        for i in range(len(motion.times))
    )
    return JointTrajectory(
        id=trajectory_id,
        source="planner",
        phase=phase,
        waypoint=waypoint,
        stamp_ns=stamp_ns,
        start_ns=start_ns,
        joint_names=JOINT_NAMES,
        points=points,
    )
