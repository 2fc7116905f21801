"""Running one planned segment (PTP, or a LIN line planned once): plan it, send it, supervise it to its end.

The planner's worker thread calls :func:`run_segment`; the decisions while the segment runs are
:func:`services.planner.supervise.supervise`'s, on every joint state the worker decides on.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from services.planner.path import PlanningError, tilt, waypoint_errors
from services.planner.segments import plan_segment, to_trajectory, waypoint_pose
from services.planner.sequencer import SegmentDone
from services.planner.supervise import (
    Active,
    Arrived,
    Failed,
    Input,
    Moving,
    Pending,
    Reached,
    supervise,
)

if TYPE_CHECKING:
    from services.planner.core import Planner

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

START_MOVED_RAD = 2e-3  # rad: the arm further than this from a plan's start when it is sent: plan again (for up
# to stale_joint_states; then it is sent, and the sim refuses a start it cannot reach, with its reason)


def run_segment(p: Planner, epoch: int, index: int, *, returning: bool) -> None:
    w = p.cfg.waypoints[index]
    mode = "ptp" if returning else p.cfg.mode_of(index)
    js, js_wall = p.recent_joint_state()
    if js is None or p.joint_states_stale(js, js_wall):
        p.fail(epoch, Failed(Input.JOINT_STATES, f"{w.name}: no recent robot/joint_states: is the sim running?"))
        return
    p.show(progress=0.0)
    p.publish_status(index=index, mode=mode)
    deadline = time.monotonic() + p.cfg.stale_joint_states
    while True:
        try:
            seg = plan_segment(
                p.cfg,
                p.robot,
                p.ik,
                index=index,
                mode=mode,
                q_now=np.array(js.position),
                limit=p.limit(w.phase, returning=returning),
                checker=p.checker,
                impact=p.impact,
            )
        except PlanningError as exc:
            p.fail(epoch, Failed(Input.IK, f"{w.name} ({mode}): {exc}"))
            return
        latest = p.latest_joint_state()[0] or js
        moved = float(np.max(np.abs(np.subtract(latest.position, js.position))))
        if moved <= START_MOVED_RAD or time.monotonic() > deadline:
            break
        # The arm is not where the plan starts: states that queued while this process stood still (a
        # SIGSTOP, a stall) were still coming in. Plan again from the latest, rather than have the sim
        # refuse a start it cannot reach in the first point's time.
        logger.info("%s: the arm moved %.4f rad while planning; planning again from the latest state", w.name, moved)
        js = latest
    tid = p.segment_name(index, "-return" if returning else "")
    latest = p.latest_joint_state()[0] or js
    traj = to_trajectory(seg, trajectory_id=tid, stamp_ns=latest.stamp_ns, phase=w.phase)
    active = Active(tid, w.name, index, mode, w.phase, time.monotonic(), seg.path.timing.duration)
    if not p.send(epoch, traj, active):
        return  # cancelled while planning: nothing sent
    timing = seg.path.timing
    logger.info(
        "sent %s: %s %s, %d points, %.2f s (limited by %s, peak %.3f rad/s, tool %.3f m/s, body model %.2f)",
        tid,
        mode,
        w.phase,
        len(traj.points),
        timing.duration,
        timing.limited_by,
        timing.peak_joint_velocity,
        timing.peak_tool_speed,
        timing.peak_approach_use,
    )
    _supervise(p, epoch, seg.goal)


def _supervise(p: Planner, epoch: int, goal: Array) -> None:
    """Judge every joint state (sim time) until the goal is reached, the segment fails or it is cancelled."""
    tol = p.tol
    while True:
        now = p.current(epoch)
        if now is None:
            return  # cancelled
        js, js_wall, st, active = now
        if active is None:
            return  # cancelled
        outcome = supervise(
            active, js, st, goal=goal, stale=p.joint_states_stale(js, js_wall), wall=time.monotonic(), tol=tol
        )
        if isinstance(outcome, Failed):
            p.fail(epoch, outcome)
            return
        if isinstance(outcome, Arrived):
            _finish(p, epoch, active, np.array(js.position))
            return
        if isinstance(outcome, Moving):
            p.show(progress=outcome.progress)
        assert isinstance(outcome, Moving | Pending)
        p.pause(js)  # the deadlines are in sim time


def _finish(p: Planner, epoch: int, active: Active, q: Array) -> None:
    w = p.cfg.waypoints[active.index]
    pose = p.robot.frame_pose(p.robot.new_data(), q)
    perr, rerr = waypoint_errors(pose, waypoint_pose(w))
    reached = p.finish(epoch, Reached(w.name, active.mode, active.duration, perr, rerr, tilt(pose.rotation)))
    if reached is None:
        return
    logger.info(
        "reached %s: position error %.2f mm, orientation error %.3f deg, max tilt %.2f deg",
        w.name,
        perr * 1e3,
        np.degrees(rerr),
        np.degrees(reached.max_tilt),
    )
    p.apply(SegmentDone(), epoch)
