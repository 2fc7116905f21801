"""The body-model speed check: over the limit trips, under does not, separation gives room; the Monitor holds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.config import load_config
from common.messages import JOINT_NAMES, JointState
from common.model import build_robot_model
from common.trajectory import Limits
from services.safety.config import load_safety_config
from services.safety.core import Monitor, MonitorState
from services.safety.estimators import Kinematics
from services.safety.speed import SpeedCheck, speed_check

CFG = load_config()
SCFG = load_safety_config(CFG.source)
ROBOT = build_robot_model(CFG)
AT_MOUTH = np.array([-3.7073, -1.8555, 2.4236, -0.568, -5.2781, 1.5708])  # tip at (0.55, 0, 0.26), 2 cm before the lips


@pytest.fixture(scope="module")
def check() -> SpeedCheck:
    return speed_check(CFG, ROBOT)


def _towards_face(check: SpeedCheck, q: np.ndarray, speed: float, head: np.ndarray | None = None) -> np.ndarray:
    """Joint rates (rad/s) moving the spoon tip at ``speed`` m/s straight at the head centre, orientation kept."""
    ev = check.impact.evaluate(q, head_center=head)
    _, _, _, jac = Kinematics(ROBOT).dynamics(q, np.zeros(6))
    twist = np.concatenate([ev.normals[0, 0] * speed, np.zeros(3)])
    return np.linalg.solve(jac, twist)


def test_a_spoon_faster_than_the_face_limit_trips_and_slower_does_not(check: SpeedCheck) -> None:
    """At the mouth: 1.5 × v_allowed towards the face is an excess naming point, region and speeds; 0.8 × is not."""
    ev = check.impact.evaluate(AT_MOUTH)
    limit = float(ev.allowed[0, 0])
    assert 0.05 < limit < 0.08  # ~F/sqrt(μk) at 25 N on 75 N/mm (docs/safety.md)
    slow = check.check(AT_MOUTH, _towards_face(check, AT_MOUTH, 0.8 * limit), commanded=None, head_center=None)
    assert slow.over is None and slow.reason == "" and slow.use < 1.0
    fast = check.check(AT_MOUTH, _towards_face(check, AT_MOUTH, 1.5 * limit), commanded=None, head_center=None)
    assert fast.over is not None and fast.over_kind == "measured"
    assert fast.reason.startswith("measured spoon_tip towards the face (head) at ")
    assert f"> {limit * 1000:.0f} mm/s allowed" in fast.reason


def test_a_commanded_speed_over_the_limit_trips_while_the_arm_is_still_slow(check: SpeedCheck) -> None:
    """The commanded velocity is judged too: a reference racing ahead trips before the arm has caught up."""
    limit = float(check.impact.evaluate(AT_MOUTH).allowed[0, 0])
    v = check.check(AT_MOUTH, np.zeros(6), commanded=_towards_face(check, AT_MOUTH, 2.0 * limit), head_center=None)
    assert v.over is not None and v.over_kind == "commanded" and v.reason.startswith("commanded spoon_tip")


def test_separation_gives_room(check: SpeedCheck) -> None:
    """The same 0.15 m/s towards the face trips with the head at rest (2 cm away) but not with it 15 cm further."""
    head = np.array(CFG.scene.head_center)
    far = head + np.array([0.15, 0.0, 0.0])
    near_v = check.check(AT_MOUTH, _towards_face(check, AT_MOUTH, 0.15), commanded=None, head_center=head)
    far_v = check.check(AT_MOUTH, _towards_face(check, AT_MOUTH, 0.15, far), commanded=None, head_center=far)
    assert near_v.over is not None
    assert far_v.over is None, far_v.reason


def test_moving_away_never_trips(check: SpeedCheck) -> None:
    """Retreating from the face at any speed is not an approach."""
    v = check.check(AT_MOUTH, -_towards_face(check, AT_MOUTH, 0.5), commanded=None, head_center=None)
    assert v.over is None


def _js(t: float, q: np.ndarray, v: np.ndarray) -> JointState:
    return JointState(
        stamp_ns=round(t * 1e9), seq=0, name=JOINT_NAMES, position=tuple(q), velocity=tuple(v), effort=(0.0,) * 6
    )


def test_monitor_holds_an_arm_too_fast_near_the_face(check: SpeedCheck) -> None:
    """The Monitor trips with estimator 'speed' and holds when a joint state moves the spoon too fast at the face."""
    scfg = dataclasses.replace(SCFG, startup_s=0.0, estimators=("tracking",))
    limits = Limits(ROBOT.lower, ROBOT.upper, np.full(6, 1e3), 0.05, 1)
    m = Monitor(scfg, ROBOT, head_center=np.array(CFG.scene.head_center), limits=limits, speed=check)
    m.tick(0.0)
    m.on_joint_state(_js(0.0, AT_MOUTH, np.zeros(6)), wall=0.0)
    assert m.state is MonitorState.OK
    out = m.on_joint_state(_js(0.004, AT_MOUTH, _towards_face(check, AT_MOUTH, 0.2)), wall=0.004)
    assert m.state is MonitorState.TRIPPED and out.trajectories and out.trajectories[0].phase == "hold"
    assert len(out.trajectories) == 1  # a hold, no retract: one more motion near the person is not the answer
    status = m.status(0)
    assert status.estimator == "speed" and "spoon_tip towards the face" in status.reason


def test_at_rest_skips_only_what_cannot_exceed_any_threshold(check: SpeedCheck) -> None:
    """The at-rest shortcut holds for noise-level rates (0.002 rad/s) only; its bound covers every point and pair."""
    assert check.at_rest(np.full(6, 0.002), np.zeros(6))  # the sim's velocity noise, at rest
    assert not check.at_rest(np.zeros(6), np.full(6, 0.01))
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(-3, 3, 6)
        qd = rng.normal(size=6)
        qd *= 0.999 * check.lowest_threshold / (np.abs(qd).sum() * check.reach)  # just inside the bound
        assert check.at_rest(qd, None)
        ev = check.impact.evaluate(q)
        threshold = ev.allowed * (1 + check.tolerance) + check.floor
        assert np.all(ev.approach(qd) <= threshold)


def test_the_bound_clears_only_states_below_the_exact_fraction() -> None:
    """Seeded random states near a full evaluation (up to 0.1 rad and 3 cm of head away from it, speeds around the
    thresholds): every state the bound clears has a use below ``exact_above`` by the full check, and the bound both
    clears and refuses (it is not vacuous)."""
    check, full = speed_check(CFG, ROBOT), speed_check(CFG, ROBOT)
    rng = np.random.default_rng(7)
    head0 = np.array(CFG.scene.head_center)
    cleared = refused = 0
    for _ in range(300):
        q0 = np.clip(AT_MOUTH + rng.normal(scale=0.4, size=6), ROBOT.lower, ROBOT.upper)
        check.check(q0, np.zeros(6), commanded=None, head_center=head0)  # the full evaluation the bound starts from
        q = q0 + rng.uniform(-0.1, 0.1, 6) * rng.uniform(0, 1)
        head = head0 + rng.uniform(-0.03, 0.03, 3) * rng.uniform(0, 1)
        v = rng.normal(size=6) * 10 ** rng.uniform(-3, 0)
        c = rng.normal(size=6) * 10 ** rng.uniform(-3, 0) if rng.uniform() < 0.5 else None
        if check.judge(q, v, commanded=c, head_center=head) is None:  # cleared by the bound
            cleared += 1
            assert full.check(q, v, commanded=c, head_center=head).use <= check.exact_above
        else:
            refused += 1
    assert cleared > 50 and refused > 50, (cleared, refused)


def test_judge_gives_the_full_verdict_wherever_it_matters() -> None:
    """A spoon sped up at the face: judge (the bound, else the full check) trips exactly where check trips, agrees
    on the use wherever it evaluates, and spares the evaluations of the slow start."""
    bounded, full = speed_check(CFG, ROBOT), speed_check(CFG, ROBOT)
    q = AT_MOUTH.copy()
    for k in range(200):
        speed = 0.0002 * k  # 0 to 0.04 m/s over 200 states (0.8 s), 2 cm from the face: its limit is 0.05-0.08 m/s
        v = _towards_face(full, q, speed)
        a = bounded.judge(q, v, commanded=None, head_center=None)
        b = full.check(q, v, commanded=None, head_center=None)
        if a is None:
            assert b.use <= bounded.exact_above
        else:
            assert a.use == pytest.approx(b.use) and a.over_kind == b.over_kind
        q = q + v * 0.004
    slow = bounded.full_evaluations
    for _ in range(50):  # then over the limit: every one of them evaluated and over
        v = _towards_face(full, q, 0.2)
        a = bounded.judge(q, v, commanded=None, head_center=None)
        assert a is not None and a.over is not None
    assert bounded.judged == 250 and bounded.full_evaluations == slow + 50
    assert slow < 120, slow  # 2 cm from the face: the ramp's slow part, far below half its limit, is cleared
