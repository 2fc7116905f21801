"""A feeding cycle planned and executed in process: the planner's core, the IK solver and the sim's own code.

No Zenoh, no processes: for the unit tests and ``bench/planner.py``. The sim's
``SimWorld`` (MuJoCo, the feed-forward servo) and ``Executor`` (the JTC-like
trajectory execution) step the plan, so the measures are of the *actual*
simulated arm, like the integration test's measures from ``robot/joint_states``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from common.config import FeedingConfig
from common.impact import impact_model, load_speed_limits
from common.model import RobotModel
from common.trajectory import Limits
from services.ik.seeds import IkConfig
from services.ik.solver import IkSolver
from services.planner.collision import SceneChecker
from services.planner.path import PlanningError, line_deviation, tilt, waypoint_errors
from services.planner.segments import plan_segment, to_trajectory, waypoint_pose
from services.planner.task import PlannerConfig
from services.sim.core import Executor
from services.sim.outputs import Every
from services.sim.physics import SimWorld
from tools.local_ik import LocalIk


@dataclass(frozen=True, slots=True)
class SegmentMeasure:
    """One segment, measured on the simulated arm."""

    waypoint: str
    mode: str  # ptp | lin
    duration: float  # s, planned
    limited_by: str  # the constraint that set the duration
    position_error: float  # m, at the end, to the waypoint
    orientation_error: float  # rad, at the end
    max_tilt: float  # rad, spoon tilt from level over the segment
    deviation: float  # m, largest distance of the tip from the straight line start -> waypoint
    max_contact: float  # N, largest robot-scene contact force
    peak_velocity: float  # rad/s, largest joint speed
    planned_approach_use: float  # largest planned approach speed / v_allowed (body model), any point and part
    peak_approach_use: float  # the same on the simulated arm (measured q, q̇ at 250 Hz)
    peak_face_speed: float  # m/s, the spoon tip's largest measured speed towards the head (face or skull)


@dataclass(frozen=True, slots=True)
class CycleResult:
    strategy: str
    segments: tuple[SegmentMeasure, ...]
    refused: str  # why the cycle stopped ('' if it completed)


def simulate_cycle(
    feeding: FeedingConfig,
    planner: PlannerConfig,
    robot: RobotModel,
    ik_config: IkConfig,
    *,
    strategy: str,
    settle: float = 0.2,
) -> CycleResult:
    """Run one cycle under ``strategy``; a segment the planner refuses ends it (``refused`` says why)."""
    cfg = dataclasses.replace(planner, strategy=strategy)
    ik = LocalIk(IkSolver(robot, ik_config.solver, clock=time.monotonic), ik_config, timeout=cfg.ik_timeout)
    world = SimWorld(feeding)
    dt, every = feeding.sim.timestep, Every.of(feeding)
    n = every.control
    limits = Limits(world.lower, world.upper, np.array(feeding.sim.velocity_limits), feeding.sim.start_tolerance, 16)
    executor = Executor(limits, world.q())
    checker = SceneChecker(feeding)
    impact = impact_model(feeding, robot, load_speed_limits(feeding.source))
    data = robot.new_data()
    out: list[SegmentMeasure] = []
    for i, w in enumerate(cfg.waypoints):
        mode = cfg.mode_of(i)
        start = robot.frame_pose(data, world.q()).translation.copy()
        try:
            seg = plan_segment(
                cfg,
                robot,
                ik,
                index=i,
                mode=mode,
                q_now=world.q(),
                limit=cfg.limits.of(w.phase),
                checker=checker,
                impact=impact,
            )
        except PlanningError as exc:
            return CycleResult(strategy, tuple(out), f"{w.name} ({mode}): {exc}")
        outcome = executor.command(
            to_trajectory(seg, trajectory_id=w.name, stamp_ns=0), world.time, world.q(), world.qd()
        )
        if not outcome.accepted:
            return CycleResult(strategy, tuple(out), f"{w.name}: the sim rejected it: {outcome.reason}")
        tilts, points, contact, peak = [], [], 0.0, 0.0
        use = face = 0.0
        for _ in range(int((seg.path.timing.duration + settle) / (dt * n))):  # a control period a pass, as the sim
            world.advance(*executor.reference(world.time + dt), n)
            if world.steps % every.publish == 0:  # the monitor's 250 Hz
                ev = impact.evaluate(world.q())
                approach = ev.approach(world.qd())
                use = max(use, float(np.max(approach / ev.allowed)))
                face = max(face, float(approach[0, 0]))  # probe 0 is the spoon tip, part 0 the head
            pose = robot.frame_pose(data, world.q())
            tilts.append(tilt(pose.rotation))
            points.append(pose.translation.copy())
            contact = max(contact, world.contacts().max_n)
            peak = max(peak, float(np.abs(world.qd()).max()))
        perr, rerr = waypoint_errors(robot.frame_pose(data, world.q()), waypoint_pose(w))
        out.append(
            SegmentMeasure(
                waypoint=w.name,
                mode=mode,
                duration=seg.path.timing.duration,
                limited_by=seg.path.timing.limited_by,
                position_error=perr,
                orientation_error=rerr,
                max_tilt=max(tilts),
                deviation=line_deviation(np.array(points), start, np.array(w.position)),
                max_contact=contact,
                peak_velocity=peak,
                planned_approach_use=seg.path.timing.peak_approach_use,
                peak_approach_use=use,
                peak_face_speed=face,
            )
        )
    return CycleResult(strategy, tuple(out), "")
