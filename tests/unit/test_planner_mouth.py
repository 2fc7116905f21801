"""The planner's view of the mouth (issue 13): the filter, the frame a waypoint moves with, when to go, wait or give up,
and the jerk-limited motion from the current state."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from common.config import load_config
from common.impact import impact_model, load_speed_limits
from common.messages import PersonPercept
from common.model import build_robot_model
from common.scene import mouth_rest
from services.ik.seeds import load_ik_config
from services.ik.solver import IkSolver
from services.planner.mouth import Approach, GiveUp, Go, MouthFrame, MouthTracker, Wait
from services.planner.online import TipState, generate, plan_motion, tool_yaw
from services.planner.segments import waypoint_pose
from services.planner.sequencer import GiveUp as GiveUpEvent
from services.planner.sequencer import SegmentDone, Sequencer, Start, State, transition
from services.planner.task import load_planner_config
from tools.local_ik import LocalIk

CONFIG = "config/feeding.toml"
CFG = load_planner_config(CONFIG)
MC = CFG.mouth
REST = MouthFrame(np.array([0.57, 0.0, 0.26]), np.array([-1.0, 0.0, 0.0]))


def _percept(t: float, mouth, facing=(-1.0, 0.0, 0.0), seq: int = 0) -> PersonPercept:  # noqa: ANN001
    f = np.array(facing) / np.linalg.norm(facing)
    return PersonPercept(
        stamp_ns=round(t * 1e9),
        seq=seq,
        face_visible=True,
        confidence=0.9,
        head_center=(0.72, 0.0, 0.31),
        head_quaternion=(1.0, 0.0, 0.0, 0.0),
        mouth=tuple(float(x) for x in mouth),
        facing=tuple(float(x) for x in f),
    )


def _lost(t: float, why: str = "no_face") -> PersonPercept:
    return PersonPercept(stamp_ns=round(t * 1e9), seq=0, face_visible=False, lost=why, confidence=0.0)


def test_the_rest_mouth_is_the_sims_mouth_site() -> None:
    point, facing = mouth_rest(load_config(CONFIG))
    assert np.allclose(point, (0.57, 0.0, 0.26)) and facing == (-1.0, 0.0, 0.0)


def test_a_waypoint_moves_and_turns_with_the_mouth() -> None:
    """at_mouth is 2 cm out from the lips at rest: it stays 2 cm out along the facing when the head moves and turns."""
    w = CFG.waypoints[CFG.index_of("at_mouth")]
    pose = waypoint_pose(w)
    same, rot = REST.carry(REST, pose.translation, pose.rotation)
    assert np.allclose(same, pose.translation) and np.allclose(rot, pose.rotation)
    turn = math.radians(20)
    moved = MouthFrame(np.array([0.58, 0.03, 0.25]), np.array([-math.cos(turn), -math.sin(turn), 0.0]))
    p, r = moved.carry(REST, pose.translation, pose.rotation)
    assert np.linalg.norm(p - moved.point) == pytest.approx(np.linalg.norm(pose.translation - REST.point))
    assert np.allclose((p - moved.point) / np.linalg.norm(p - moved.point), moved.facing)  # out along the facing
    assert math.degrees(tool_yaw(r)) == pytest.approx(20.0)  # the spoon points into the turned mouth
    assert r[2, 2] == pytest.approx(1.0)  # still level


def test_the_tracker_smooths_noise_and_follows_a_drift() -> None:
    rng = np.random.default_rng(0)
    tr = MouthTracker(MC)
    errors = []
    for k in range(120):  # 4 s at 30 Hz; the mouth drifts sideways at 1 cm/s, seen with 3 mm of noise
        t = k / 30
        true = np.array([0.57, 0.01 * t, 0.26])
        tr.on_percept(_percept(t, true + rng.normal(0.0, 0.003, 3), seq=k))
        if k > 45:
            errors.append(np.linalg.norm(tr.estimate(t).frame.point - true))
    assert np.mean(errors) < 0.003 and max(errors) < 0.006  # better than the raw frames' 3 mm per axis
    est = tr.estimate(4.0)
    assert 0.004 < est.speed < MC.resume_speed and est.age < 0.05  # a 1 cm/s drift reads as still


def test_approach_goes_waits_for_a_turned_face_resumes_when_still_and_gives_up_when_it_does_not_come_back() -> None:
    tr = MouthTracker(MC)
    ap = Approach(MC, REST)
    t = 0.0
    for k in range(30):
        t = k / 30
        tr.on_percept(_percept(t, REST.point, seq=k))
    assert isinstance(ap.step(t, tr.estimate(t)), Go)
    away = (-math.cos(math.radians(60)), -math.sin(math.radians(60)), 0.0)
    for k in range(30, 60):  # turned 60° away for a second
        t = k / 30
        tr.on_percept(_percept(t, REST.point, facing=away, seq=k))
    d = ap.step(t, tr.estimate(t))
    assert isinstance(d, Wait) and "turned" in d.why and "face the spoon" in d.why
    assert np.allclose(d.standoff, REST.point + np.array([-MC.standoff, 0.0, 0.0]))  # out along the last good facing
    decisions = []
    for k in range(60, 60 + 60):  # facing again: the spoon waits still_s before it goes on
        t = k / 30
        tr.on_percept(_percept(t, REST.point, seq=k))
        decisions.append((t, ap.step(t, tr.estimate(t))))
    first_go = next(t for t, d in decisions if isinstance(d, Go))
    assert 2.0 + MC.still_s - 0.05 < first_go < 2.0 + MC.still_s + 0.8  # the filter turns back, then still_s
    # Turned away for good: waits, then gives up after give_up_s of waiting in all, and says why.
    gave_up = None
    for k in range(120, 120 + 30 * 40):
        t = k / 30
        tr.on_percept(_percept(t, REST.point, facing=away, seq=k))
        d = ap.step(t, tr.estimate(t))
        if isinstance(d, GiveUp):
            gave_up = (t, d)
            break
    assert gave_up is not None and "gave up after waiting" in gave_up[1].why and "face the spoon" in gave_up[1].why
    assert gave_up[0] < 4.0 + MC.give_up_s + 1.0


def test_a_lost_face_or_a_fast_head_makes_it_wait() -> None:
    tr = MouthTracker(MC)
    ap = Approach(MC, REST)
    assert isinstance(ap.step(0.0, tr.estimate(0.0)), Wait)  # nothing seen yet
    for k in range(30):
        tr.on_percept(_percept(k / 30, REST.point, seq=k))
    for k in range(30, 50):  # 0.67 s of frames without the face
        tr.on_percept(_lost(k / 30, "too_close"))
    d = ap.step(1.7, tr.estimate(1.7))
    assert isinstance(d, Wait) and "too close to the camera" in d.why
    fast = MouthTracker(MC)
    ap = Approach(MC, REST)
    for k in range(30):  # a cough: 20 cm/s towards the robot
        t = k / 30
        fast.on_percept(_percept(t, REST.point + np.array([-0.2 * t, 0.0, 0.0]), seq=k))
    d = ap.step(1.0, fast.estimate(1.0))
    assert isinstance(d, Wait) and "keep still" in d.why


def test_give_up_returns_home_and_says_why_on_the_status() -> None:
    seq = transition(Sequencer(n_waypoints=8), Start(cycles=1)).seq
    tr = transition(seq, GiveUpEvent("gave up after waiting 20 s: for the person to face the spoon"))
    assert tr.seq.state is State.RETURNING and "gave up" in tr.seq.reason
    assert [type(c).__name__ for c in tr.commands] == ["Cancel", "Hold", "ReturnHome"]
    done = transition(tr.seq, SegmentDone()).seq
    assert done.state is State.ABORTED and done.reason.startswith("gave up") and done.reason.endswith("the arm is home")


@pytest.fixture(scope="module")
def kit():  # noqa: ANN201
    feeding = load_config(CONFIG)
    robot = build_robot_model(feeding)
    ikc = load_ik_config(CONFIG)
    ik = LocalIk(IkSolver(robot, ikc.solver, clock=time.monotonic), ikc)
    return robot, ik, impact_model(feeding, robot, load_speed_limits(CONFIG))


def test_a_motion_from_rest_is_a_straight_jerk_limited_line_within_the_limits(kit) -> None:  # noqa: ANN001
    robot, ik, impact = kit
    w = CFG.waypoints[CFG.index_of("near_person")]
    q0 = ik.solve_pose(waypoint_pose(w), seed_name="mouth")
    pose = robot.frame_pose(robot.new_data(), q0)
    start = TipState.at_rest(pose.translation.copy(), tool_yaw(pose.rotation))
    target = np.array([0.55, 0.0, 0.26])
    lim = CFG.limits.contact
    m = plan_motion(
        start,
        target,
        0.0,
        speed=lim.tool_speed,
        cfg=MC,
        tilt=np.eye(3),
        handover=(q0, np.zeros(6), np.zeros(6)),
        ik=ik,
        impact=impact,
        joint_velocity=lim.joint_velocity,
        joint_acceleration=lim.joint_acceleration,
    )
    assert m.peak_approach_use <= 1.0 + 1e-6 and m.peak_joint_velocity <= lim.joint_velocity
    assert m.peak_tip_speed <= lim.tool_speed + 1e-6
    tips = np.array([robot.frame_pose(robot.new_data(), q).translation for q in m.positions])
    line = target - start.position
    off = tips - start.position - np.outer((tips - start.position) @ line / (line @ line), line)
    assert np.abs(off).max() < 2e-4  # on the line to the mouth
    assert np.allclose(m.positions[0], q0) and np.allclose(m.velocities[-1], 0.0)


def test_a_new_target_continues_the_motion_without_a_jump(kit) -> None:  # noqa: ANN001
    """Re-targeted mid-way, the new motion starts from the old one's state: same position, velocity, acceleration."""
    start = TipState.at_rest(np.array([0.50, 0.0, 0.26]), 0.0)
    first = generate(start, np.array([0.55, 0.0, 0.26]), 0.0, speed=0.05, cfg=MC)
    mid = first.at(0.4 * first.duration)
    second = generate(mid, np.array([0.55, 0.02, 0.25]), math.radians(5), speed=0.05, cfg=MC)
    s0 = second.at(0.0)
    assert np.allclose(s0.position, mid.position) and np.allclose(s0.velocity, mid.velocity)
    assert np.allclose(s0.acceleration, mid.acceleration, atol=1e-9)
    end = second.at(second.duration)
    assert np.allclose(end.position, (0.55, 0.02, 0.25)) and np.allclose(end.velocity, 0.0)
    ts = np.linspace(0.0, second.duration, 400)
    acc = np.array([second.at(float(t)).acceleration for t in ts])
    jerk = np.abs(np.diff(acc, axis=0) / np.diff(ts)[:, None])
    assert jerk.max() <= MC.max_jerk * 1.05  # jerk-limited throughout
