"""Planning one segment: PTP (IK of the target, joint line, paper §2.4.1) or LIN (1 cm poses, batch IK, §2.4.2).

Pure: the IK service is reached through an injected :class:`IkClient` (the
node's Zenoh client, or an in-process solver in tests), forward kinematics
through the shared Pinocchio model. The result is a timed path and the
trajectory message to send.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from common.impact import ImpactModel
from common.messages import JOINT_NAMES, JointTrajectory, TrajectoryPoint
from common.model import RobotModel
from services.planner.body_limits import approach_rates
from services.planner.collision import SceneChecker
from services.planner.path import PlanningError, check_jumps, lin_poses, pose_from_rpy
from services.planner.task import PhaseLimit, PlannerConfig, Waypoint
from services.planner.timing import TimedPath, time_joint_line, time_path
from services.planner.topp import time_path_optimal

Array = npt.NDArray[np.float64]


class IkClient(Protocol):
    """What the planner asks of the IK service; both raise PlanningError with the reason."""

    def solve_pose(self, pose: pin.SE3, *, seed_name: str) -> Array:
        """Joint solution (6,) rad of one tool pose, seeded by a named seed."""
        ...

    def solve_path(self, poses: list[pin.SE3], *, seed: Array) -> tuple[Array, Array]:
        """Joint solutions (n, 6) of tool poses in order, and each one's joint step (n,) rad from the previous."""
        ...


@dataclass(frozen=True, slots=True)
class Segment:
    """A planned segment, ready to send."""

    waypoint: Waypoint
    index: int  # waypoint index in the task
    mode: str  # ptp | lin
    path: TimedPath
    goal: Array  # rad (6,), the last point
    lin: bool  # a Cartesian line (its tilt is the feeding-phase measure)


def waypoint_pose(w: Waypoint) -> pin.SE3:
    return pose_from_rpy(w.position, w.rpy)


def plan_segment(
    cfg: PlannerConfig,
    robot: RobotModel,
    ik: IkClient,
    *,
    index: int,
    mode: str,
    q_now: Array,
    limit: PhaseLimit,
    checker: SceneChecker | None = None,
    impact: ImpactModel | None,
) -> Segment:
    """Plan the segment from the arm's state ``q_now`` (6,) rad to waypoint ``index`` in ``mode``.

    ``impact``: the body-model speed limit the timing obeys (None: none, for tests of the rest).
    """
    w = cfg.waypoints[index]
    target = waypoint_pose(w)
    data = robot.new_data()
    if mode == "ptp":
        q_goal = ik.solve_pose(target, seed_name=w.seed)
        n = cfg.ptp_points
        s = _quintic_samples(n)
        q = q_now[None, :] + s[:, None] * (q_goal - q_now)[None, :]
        second: Array | None = np.zeros_like(q)
    elif mode == "lin":
        start = robot.frame_pose(data, q_now).copy()
        poses = lin_poses(start, target, max_step=cfg.max_step, max_rotation_step=cfg.max_rotation_step)
        solutions, _ = ik.solve_path(poses, seed=q_now)
        check_jumps(q_now, solutions, cfg.jump_threshold)
        q = np.vstack([q_now, solutions])
        s = np.linspace(0.0, 1.0, len(q))
        second = None
    else:
        raise PlanningError(f"unknown motion mode {mode!r}; use ptp or lin")
    if checker is not None:
        # Between samples too: a PTP line's samples are far apart near its middle.
        checker.check_path(q, f"{mode} to {w.name}", parts=4)
    if mode == "ptp" and limit.joint_jerk > 0 and cfg.fixed_duration <= 0:
        try:
            timed = _time_ptp(cfg, robot, data, q_now, q[-1], limit, impact)
        except ValueError as exc:  # Ruckig found no profile: refused before any motion, with why
            raise PlanningError(f"ptp to {w.name}: {exc}") from exc
        return Segment(waypoint=w, index=index, mode=mode, path=timed, goal=q[-1].copy(), lin=False)
    p = _tool_positions(robot, data, q)
    approach = None if impact is None else approach_rates(impact, s, q)
    if mode == "lin" and limit.joint_jerk > 0 and cfg.fixed_duration <= 0:
        timed = time_path_optimal(
            s,
            q,
            p,
            joint_velocity=limit.joint_velocity,
            joint_acceleration=limit.joint_acceleration,
            joint_jerk=limit.joint_jerk,
            tool_speed=np.full(len(q), limit.tool_speed),
            min_duration=cfg.min_duration,
            margin=cfg.time_margin,
            approach=approach,
        )
        return Segment(waypoint=w, index=index, mode=mode, path=timed, goal=q[-1].copy(), lin=True)
    timed = time_path(
        s,
        q,
        p,
        joint_velocity=limit.joint_velocity,
        joint_acceleration=limit.joint_acceleration,
        tool_speed=np.full(len(q), limit.tool_speed),
        min_duration=cfg.min_duration,
        margin=cfg.time_margin,
        fixed_duration=cfg.fixed_duration,
        q_second=second,
        approach=approach,
    )
    return Segment(waypoint=w, index=index, mode=mode, path=timed, goal=q[-1].copy(), lin=mode == "lin")


def _tool_positions(robot: RobotModel, data: pin.Data, q: Array) -> Array:
    """The spoon tip's positions (n, 3) m at joint positions q (n, 6)."""
    return np.array([robot.frame_pose(data, qi).translation.copy() for qi in q])


def _time_ptp(
    cfg: PlannerConfig,
    robot: RobotModel,
    data: pin.Data,
    q0: Array,
    q1: Array,
    limit: PhaseLimit,
    impact: ImpactModel | None,
) -> TimedPath:
    """The joint line q0 -> q1 on Ruckig's time-optimal jerk-limited profile, within the tool speed and body model."""
    return time_joint_line(
        q0,
        q1,
        joint_velocity=limit.joint_velocity,
        joint_acceleration=limit.joint_acceleration,
        joint_jerk=limit.joint_jerk,
        tool_speed=limit.tool_speed,
        margin=cfg.time_margin,
        min_duration=cfg.min_duration,
        tool_positions=lambda qs: _tool_positions(robot, data, qs),
        approach=None if impact is None else (lambda s, q: approach_rates(impact, s, q)),
    )


def _quintic_samples(n: int) -> Array:
    """Path fractions at equal times of a quintic profile (dense where the motion is slow)."""
    tau = np.linspace(0.0, 1.0, n)
    return np.asarray(10 * tau**3 - 15 * tau**4 + 6 * tau**5, dtype=np.float64)


def to_trajectory(seg: Segment, *, trajectory_id: str, stamp_ns: int, phase: str | None = None) -> JointTrajectory:
    """The JointTrajectory for ``seg``: every point after the start, with velocities and accelerations.

    The first sample is the current state, so it is left out: the sim starts
    from where the arm is, and every point sent has ``time_from_start > 0``.
    """
    tp = seg.path
    points = [
        TrajectoryPoint(
            positions=tuple(float(x) for x in tp.positions[i]),
            velocities=tuple(float(x) for x in tp.velocities[i]),
            accelerations=tuple(float(x) for x in tp.accelerations[i]),
            time_from_start=float(tp.times[i]),
        )
        for i in range(1, len(tp.times))
    ]
    return JointTrajectory(
        id=trajectory_id,
        source="planner",
        phase=phase or seg.waypoint.phase,
        waypoint=seg.waypoint.name,
        stamp_ns=stamp_ns,
        joint_names=JOINT_NAMES,
        points=tuple(points),
    )
