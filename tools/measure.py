"""Measures of a feeding cycle on the *actual* poses: FK of measured joint states, segment by segment.

Pure: message classes, numpy and the shared Pinocchio model. The segments are
the planner's trajectories (``source = planner``, not holds); the joint states
from one trajectory's ``stamp_ns`` to the next one's belong to it. Used on a
recording (``bench/planner.py --recording``) and on what a test collected.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from common.messages import JointState, JointTrajectory
from common.model import RobotModel
from services.planner.path import line_deviation, tilt, waypoint_errors
from services.planner.segments import waypoint_pose
from services.planner.task import PlannerConfig


@dataclass(frozen=True, slots=True)
class ActualSegment:
    waypoint: str
    feeding: bool  # one of the task's LIN (feeding-segment) waypoints
    samples: int  # joint states in the segment
    position_error: float  # m, last pose to the waypoint
    orientation_error: float  # rad
    max_tilt: float  # rad, spoon tilt from level
    deviation: float  # m, from the straight line previous waypoint -> this one
    peak_velocity: float  # rad/s, any joint


def measure_segments(
    trajectories: Sequence[JointTrajectory], states: Sequence[JointState], robot: RobotModel, cfg: PlannerConfig
) -> list[ActualSegment]:
    """Per planner segment, in order, the measures on the joint states that belong to it."""
    segs = [t for t in trajectories if t.source == "planner" and t.phase != "hold" and t.waypoint]
    stamps = np.array([s.stamp_ns for s in states], dtype=np.int64)
    data = robot.new_data()
    out = []
    for k, seg in enumerate(segs):
        end = segs[k + 1].stamp_ns if k + 1 < len(segs) else (int(stamps[-1]) + 1 if len(stamps) else 0)
        sel = [s for s, t in zip(states, stamps, strict=True) if seg.stamp_ns <= t < end]
        if not sel:
            continue
        poses = [robot.frame_pose(data, np.array(s.position)).copy() for s in sel]
        index = cfg.index_of(seg.waypoint)
        w = cfg.waypoints[index]
        target = waypoint_pose(w)
        perr, rerr = waypoint_errors(poses[-1], target)
        start = np.array(cfg.waypoints[index - 1].position) if index > 0 else poses[0].translation
        pts = np.array([p.translation for p in poses])
        out.append(
            ActualSegment(
                waypoint=w.name,
                feeding=w.mode == "lin",
                samples=len(sel),
                position_error=perr,
                orientation_error=rerr,
                max_tilt=max(tilt(p.rotation) for p in poses),
                deviation=line_deviation(pts, start, target.translation),
                peak_velocity=max(max(abs(v) for v in s.velocity) for s in sel),
            )
        )
    return out
