"""Running one mouth-relative segment (near_person, at_mouth, retract): follow the perceived mouth (issue 13).

The node's worker thread calls :func:`run_mouth_segment` instead of planning the segment once.
Every servo tick (joint states, sim time) it asks :class:`services.planner.mouth.Approach`
whether to go on, wait at the standoff or give up, carries the waypoint along with the
perceived mouth, and when the target has moved (or the decision changed) plans a new
jerk-limited motion (services/planner/online.py) from the state the arm is commanded to have
``lead_s`` of wall time from now (in sim time at the sim's measured pace, and longer when planning
takes longer), stamped with that moment (``start_ns``): the sim takes it over from exactly that
state, queued if it arrives early. The retract is planned once, from the mouth as last perceived, and not followed.
A hand-over the sim refuses is planned again from the motion the sim goes on with, unless that motion must not
go on (services/planner/handover.py): then the sim holds (robot/stop) and the segment ends with the sim's reason.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from common.errors import TrajectoryRejected
from common.trajectory import Limits, plan_trajectory
from services.planner.handover import Halt, Refusals, Sent, refused
from services.planner.mouth import Approach, GiveUp, Go, MouthFrame, Wait
from services.planner.online import (
    JointMotion,
    TipState,
    plan_motion,
    rz,
    solve_motion,
    stopping,
    to_trajectory,
    tool_yaw,
)
from services.planner.path import PlanningError, pose_from_rpy, tilt, waypoint_errors
from services.planner.sequencer import GiveUp as GiveUpEvent
from services.planner.sequencer import SegmentDone
from services.planner.supervise import Active, Failed, Input, Reached, sim_verdict, stale_failure

if TYPE_CHECKING:
    from services.planner.core import Planner

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

_MAX_LEAD_S = 1.8  # s of sim time: the sim queues a start at most MAX_AHEAD_S (2 s) ahead
_LATE_DROP_S = 1.0  # s of sim time past its start: dropped unsent (the sim takes one up to 2 s late, if it fits)
_MAX_DROPS = 5  # trajectories dropped in a row: the planner cannot keep up with the sim, the segment fails


class Pace:
    """The sim's pace (sim s per wall s) from joint-state arrivals, and the sim's time now from it."""

    def __init__(self) -> None:
        self.samples: deque[tuple[float, float]] = deque(maxlen=50)
        self.speed = 1.0

    def add(self, wall: float, stamp: float) -> None:
        """One joint state's arrival; kept every 20 ms of wall time, over about a second."""
        if not self.samples or (stamp > self.samples[-1][1] and wall - self.samples[-1][0] >= 0.02):
            self.samples.append((wall, stamp))
        (w0, s0), (w1, s1) = self.samples[0], self.samples[-1]
        if w1 - w0 > 0.2:
            self.speed = min(max((s1 - s0) / (w1 - w0), 0.05), 100.0)

    def now(self, wall: float, stamp: float, stamp_wall: float) -> float:
        """Sim time now: the newest joint state's stamp, advanced at the pace since it arrived."""
        return stamp + max(wall - stamp_wall, 0.0) * self.speed


def run_mouth_segment(node: Planner, epoch: int, index: int) -> None:  # noqa: C901 - one supervised loop
    cfg, mcfg = node.cfg, node.cfg.mouth
    w = cfg.waypoints[index]
    limit = node.limit(w.phase)  # times the person's speed preference
    follow = w.phase != "retract"
    r_wp = pose_from_rpy(w.position, w.rpy).rotation
    p_wp = node.waypoint_position(index)  # at_mouth at the person's preferred distance
    tilt_part = rz(-tool_yaw(r_wp)) @ r_wp  # the spoon's configured tilt; its heading turns with the face
    limits = Limits(node.robot.lower, node.robot.upper, np.full(6, 10.0), math.inf, 4)  # interpolation only
    approach = Approach(mcfg, node.mouth_rest)
    data = node.robot.new_data()
    js, js_wall = node.recent_joint_state()
    if js is None or node.joint_states_stale(js, js_wall):
        node.fail(epoch, Failed(Input.JOINT_STATES, f"{w.name}: no recent robot/joint_states: is the sim running?"))
        return
    q_start = np.array(js.position)
    pose0 = node.robot.frame_pose(data, q_start)
    rest_state = TipState.at_rest(pose0.translation.copy(), tool_yaw(pose0.rotation))
    node.show(progress=0.0)
    node.publish_status(index=index, mode="lin")
    frozen: MouthFrame | None = None if follow else (node.mouth_estimate().frame or node.mouth_rest)
    sent: Sent | None = None  # the last trajectory sent
    running: Sent | None = None  # the last one the sim took (what it executes, unless it finished)
    ours: set[str] = set()
    count = 0
    last_target: tuple[Array, float] | None = None
    last_kind = ""
    last_plan_t = -math.inf
    arrived_at: float | None = None
    arrived_once: float | None = None  # the first arrival: from then on the spoon follows at follow_speed
    waiting_logged = ""
    smooth: tuple[Array, float, float] | None = None  # the low-passed target: position, yaw, sim time
    carried = 1.0  # the share of the mouth's offset from rest the target takes (less for a retract into the arm)
    blocked = ""  # why the last motion planned was not sent (it would put the arm into itself or the furniture)
    drops = 0
    refusals = Refusals(mcfg.max_refused_handovers)
    lead_wall = node.lead_wall  # s of wall time; grows when planning takes longer (a loaded machine), kept across
    pace = node.pace
    base = node.segment_name(index)
    tol = node.tol
    while True:
        current = node.current(epoch)
        if current is None:
            return
        js, js_wall, st, _ = current
        if node.joint_states_stale(js, js_wall):
            node.fail(epoch, stale_failure(tol))
            return
        now = node.now(js, js_wall)
        speed = 1.0 if node.lockstep_ns else pace.speed  # the sim's pace (in lockstep it waits for us)
        if st is not None and sent is not None:
            verdict = sim_verdict(st, sent.trajectory_id, ours, seen=True)
            if verdict is not None:
                node.fail(epoch, verdict)
                return
            taken = st.trajectory_id == sent.trajectory_id and st.state == "executing" and st.started_ns > 0
            if taken and sent.started is None:
                sent.started = st.started_ns * 1e-9
                running = sent
                refusals.taken()
        if sent is not None and sent.started is None and st is not None and refused(st, sent, speed):
            # Not taken at its start: the sim refused the hand-over (its reason is on sim/errors) and goes on with
            # the motion it had. Plan the next one from that, unless that motion must not go on.
            answer = refusals.refused(st, sent, w.name)
            if isinstance(answer, Halt):
                logger.warning("%s: the sim holds (robot/stop)", answer.reason)
                node.stop_arm(answer.reason, epoch)
                node.fail(epoch, Failed(Input.TRAJECTORY, answer.reason))
                return
            logger.info(
                "%s: %s was not taken over (refused by the sim): planning from %s",
                w.name,
                sent.trajectory_id,
                running.trajectory_id if running else "rest",
            )
            sent, last_target = running, None
        # -- decide
        if frozen is not None:
            decision: Go | Wait | GiveUp = Go(frozen)
        else:
            # Judged at the newest joint state's stamp, not the extrapolated now: when this thread or the
            # callbacks fall behind (planning holds the interpreter), joint states and camera frames lag alike.
            seen = js.stamp_ns * 1e-9
            decision = approach.step(seen, node.mouth_estimate(seen))
        if isinstance(decision, GiveUp):
            logger.warning("%s: %s", w.name, decision.why)
            node.show(waiting="")
            node.apply(GiveUpEvent(decision.why), epoch)
            return
        stop_here = isinstance(decision, Wait) and decision.standoff is None
        if isinstance(decision, Wait):
            rot = decision.frame.carry(node.mouth_rest, p_wp, r_wp)[1]
            if decision.standoff is not None:
                target = decision.standoff
            else:  # the spoon stops where it is (planned below); the target is where the stop ends
                target = sent.motion.tip.target if sent is not None else rest_state.position
            frame = decision.frame
            node.show(waiting=decision.why)
            if waiting_logged != decision.why.split(":")[0]:
                waiting_logged = decision.why.split(":")[0]
                logger.info("%s: %s", w.name, decision.why)
            arrived_at = None
        else:
            frame = decision.frame
            target, rot = frame.carry(node.mouth_rest, p_wp, r_wp)
            target = p_wp + carried * (target - p_wp)  # the retract: as much of the mouth's offset as is clear
            node.show(waiting="")
            waiting_logged = ""
        # The target through a low-pass (target_tau_s): a camera's noise must not shake the spoon.
        raw_yaw = tool_yaw(rot)
        if smooth is None:
            smooth = (target.copy(), raw_yaw, now)
        else:
            k = 1.0 - math.exp(-max(now - smooth[2], 0.0) / mcfg.target_tau_s)
            yaw_s = smooth[1] + k * math.remainder(raw_yaw - smooth[1], 2 * math.pi)
            smooth = (smooth[0] + k * (target - smooth[0]), yaw_s, now)
        target, target_yaw = smooth[0].copy(), smooth[1]
        rot = rz(target_yaw) @ tilt_part
        node.show(mouth_target=tuple(float(x) for x in target))
        # -- re-target
        kind = "stop" if stop_here else "go"
        moved = (
            last_target is None
            or kind != last_kind
            or (
                float(np.linalg.norm(target - last_target[0])) > mcfg.retarget_distance
                or abs(math.degrees(math.remainder(target_yaw - last_target[1], 2 * math.pi))) > mcfg.retarget_angle_deg
            )
        )
        if stop_here and kind == last_kind:
            moved = False  # stopped (or stopping) already: nothing new to plan until the face is seen again
        if moved and now - last_plan_t >= mcfg.replan_period_s and (sent is None or sent.started is not None):
            t_wall = time.monotonic()
            # In lockstep no sim time passes while this plans: the lead is the configured one, in sim time.
            handover = now + (mcfg.lead_s if node.lockstep_ns else min(_MAX_LEAD_S, lead_wall * pace.speed))
            if sent is None:
                start, joints = rest_state, (q_start, np.zeros(6), np.zeros(6))
            else:
                tau = handover - sent.start
                start = sent.motion.tip.at(tau)
                joints = sent.plan.reference(tau)
            head = frame.carry(node.mouth_rest, node.head_rest, np.eye(3))[0]
            if stop_here and float(np.linalg.norm(start.velocity)) < 1e-4 and abs(start.yaw_rate) < 1e-4:
                last_kind = kind  # at rest already (or about to be, at the hand-over): it waits where it is
                node.pause(js)
                continue
            try:
                if stop_here:
                    motion = solve_motion(
                        stopping(start, cfg=mcfg),
                        tilt=tilt_part,
                        handover=joints,
                        ik=node.ik,
                        impact=node.impact,
                        sample_dt=0.08,
                        jump_threshold=cfg.jump_threshold,
                        head_center=head,
                    )
                else:
                    motion = plan_motion(
                        start,
                        target,
                        target_yaw,
                        speed=limit.tool_speed if arrived_once is None else min(limit.tool_speed, mcfg.follow_speed),
                        cfg=mcfg,
                        tilt=tilt_part,
                        handover=joints,
                        ik=node.ik,
                        impact=node.impact,
                        joint_velocity=limit.joint_velocity,
                        joint_acceleration=limit.joint_acceleration,
                        head_center=head,
                        jump_threshold=cfg.jump_threshold,
                    )
            except PlanningError as exc:
                node.fail(epoch, Failed(Input.IK, f"{w.name} (following the mouth): {exc}"))
                return
            hit = _contact(node, motion)
            if hit:
                if not follow and carried > 0.0:
                    # A person leaning in carries the mouth-frame retract towards the robot, folding the arm into
                    # itself: retract to a point nearer the configured one, still away from the face.
                    carried = max(0.0, carried - 0.25)
                    logger.warning("%s: %s; retracting with %.0f %% of the mouth's offset", w.name, hit, carried * 100)
                    smooth, last_target = None, None
                    continue
                if not follow:
                    node.fail(epoch, Failed(Input.IK, f"{w.name}: no clear way back from the mouth: {hit}"))
                    return
                if not blocked:  # following: the arm goes on to the last target it could reach clear
                    logger.warning("%s: not following the mouth there: %s", w.name, hit)
                blocked = hit
                last_target, last_plan_t, last_kind = (target.copy(), target_yaw), now, kind
                node.pause(js)
                continue
            blocked = ""
            count += 1
            tid = f"{base}-r{count}"
            traj = to_trajectory(
                motion,
                trajectory_id=tid,
                stamp_ns=js.stamp_ns,
                start_ns=round(handover * 1e9),
                phase=w.phase,
                waypoint=w.name,
            )
            try:
                plan = plan_trajectory(traj, motion.positions[0], motion.velocities[0], limits)
            except TrajectoryRejected as exc:
                node.fail(epoch, Failed(Input.TRAJECTORY, f"{w.name}: the motion planned is not valid: {exc}"))
                return
            # The sim takes it over at its start_ns from the state it was planned from, queued if it comes
            # early; late, it starts where it would be by now (up to MAX_LATE_S). Planning slower than the lead
            # makes the lead longer.
            latest, latest_wall = node.latest_joint_state()
            assert latest is not None
            took = time.monotonic() - t_wall  # s of wall time planning took
            late = node.now(latest, latest_wall) - handover
            if took > 0.7 * lead_wall and not node.lockstep_ns:
                grown = min(1.0, max(lead_wall * 1.5, 1.5 * took))
                logger.info(
                    "%s: planning took %.0f ms, the lead was %.0f ms: it is now %.0f ms (sim at %.1fx)",
                    w.name,
                    took * 1e3,
                    lead_wall * 1e3,
                    grown * 1e3,
                    pace.speed,
                )
                lead_wall = node.lead_wall = grown  # the worker's own: only this thread reads or writes it
            if late > _LATE_DROP_S:
                drops += 1
                if drops >= _MAX_DROPS:
                    too_slow = (
                        f"{w.name}: planning a motion takes {took * 1e3:.0f} ms, {took * pace.speed:.2f} s of sim "
                        f"time at the sim's {pace.speed:.1f}x, more than it queues ({_MAX_LEAD_S:g} s): the "
                        "planner cannot follow the mouth at this sim speed"
                    )
                    node.fail(epoch, Failed(Input.TRAJECTORY, too_slow))
                    return
                continue  # it would start behind the arm: plan again from a later state
            drops = 0
            if not node.send(
                epoch, traj, Active(tid, w.name, index, "lin", w.phase, time.monotonic(), motion.times[-1])
            ):
                return  # cancelled while planning: nothing sent
            ours.add(tid)
            sent = Sent(tid, motion, plan, handover, stopping=stop_here)
            last_target, last_plan_t, last_kind = (target.copy(), target_yaw), now, kind
            logger.debug(
                "sent %s: %d points, %.2f s, tip %.3f m/s, body model %.2f",
                tid,
                len(traj.points),
                motion.times[-1],
                motion.peak_tip_speed,
                motion.peak_approach_use,
            )
        # -- arrived?
        if sent is not None and sent.started is not None and isinstance(decision, Go):
            tau = now - sent.start
            node.show(progress=min(max(tau / max(sent.motion.times[-1], 1e-6), 0.0), 1.0))
            tip = node.robot.frame_pose(data, np.array(js.position)).translation
            if tau >= sent.motion.times[-1] and float(np.linalg.norm(tip - target)) <= mcfg.arrive_tolerance:
                arrived_at = now if arrived_at is None else arrived_at
                arrived_once = arrived_once or now
                dwell = mcfg.dwell_s if w.phase == "contact" else 0.0
                if now - arrived_at >= dwell:
                    _finish(node, epoch, index, np.array(js.position), target, rot)
                    return
        node.pause(js)


def _contact(node: Planner, motion: JointMotion) -> str:
    """Why ``motion`` would put the arm into itself or the furniture ('' when clear, or when nothing checks).

    The person's geoms sit at rest in the checker's model and the person has moved: the spoon's clearance from
    the face is the body-model speed limit's and the safety monitor's to keep."""
    if node.checker is None:
        return ""
    why = node.checker.path_contact(motion.positions, person=False, parts=2)  # the samples and their midpoints
    return f"the motion planned {why}" if why else ""


def _finish(node: Planner, epoch: int, index: int, q: Array, target: Array, rot: Array) -> None:
    import pinocchio as pin

    w = node.cfg.waypoints[index]
    pose = node.robot.frame_pose(node.robot.new_data(), q)
    perr, rerr = waypoint_errors(pose, pin.SE3(rot, target))
    if node.finish(epoch, Reached(w.name, "lin", 0.0, perr, rerr, tilt(pose.rotation))) is None:
        return
    logger.info(
        "reached %s (following the mouth): position error %.2f mm, orientation error %.3f deg",
        w.name,
        perr * 1e3,
        math.degrees(rerr),
    )
    node.apply(SegmentDone(), epoch)
