"""Trajectory validation, interpolation and the execution state machine (pure, no sim)."""

from __future__ import annotations

import numpy as np
import pytest

from common.errors import TrajectoryRejected
from common.messages import JOINT_NAMES, JointTrajectory, TrajectoryPoint
from common.trajectory import Limits, plan_trajectory, stop_plan
from services.sim.core import ExecState, Executor

LIMITS = Limits(
    lower=np.array([-6.28, -6.28, -3.14, -6.28, -6.28, -6.28]),
    upper=np.array([6.28, 6.28, 3.14, 6.28, 6.28, 6.28]),
    velocity=np.full(6, 3.14),
    start_tolerance=0.05,
    samples_per_segment=16,
)
Q0 = np.array([-1.57, -1.57, 1.57, -1.57, -1.57, 0.0])
V0 = np.zeros(6)


def traj(
    points: list[TrajectoryPoint], names: tuple[str, ...] = JOINT_NAMES, phase: str = "transport"
) -> JointTrajectory:
    return JointTrajectory(id="t", source="test", phase=phase, joint_names=names, points=points)


def pt(q: np.ndarray, t: float, v: np.ndarray | None = None, a: np.ndarray | None = None) -> TrajectoryPoint:
    return TrajectoryPoint(positions=q, velocities=v, accelerations=a, time_from_start=t)


def test_cubic_from_current_state_hits_points_and_rests() -> None:
    """The plan starts at the current state, passes every point, and ends at rest."""
    q1, q2 = Q0 + 0.2, Q0 + 0.5
    plan = plan_trajectory(traj([pt(q1, 1.0), pt(q2, 2.0)]), Q0, V0, LIMITS)
    q, qd, _ = plan.reference(0.0)
    assert q == pytest.approx(Q0) and qd == pytest.approx(V0)
    assert plan.reference(1.0)[0] == pytest.approx(q1)
    q, qd, qdd = plan.reference(2.0)
    assert q == pytest.approx(q2) and qd == pytest.approx(np.zeros(6))
    assert plan.reference(5.0)[0] == pytest.approx(q2)
    # derived interior velocity: slopes agree, so it is their mean (0.2/1 and 0.3/1)
    assert plan.reference(1.0)[1] == pytest.approx(np.full(6, 0.25))


def test_quintic_when_accelerations_given() -> None:
    """With accelerations, segments are quintic: position, velocity and acceleration match at both ends."""
    q1 = Q0 + 0.3
    v1, a1 = np.full(6, 0.1), np.full(6, -0.2)
    plan = plan_trajectory(traj([pt(q1, 1.5, v1, a1)]), Q0, V0, LIMITS)
    assert plan.segments[0].coeffs.shape[0] == 6
    q, qd, qdd = plan.reference(1.5 - 1e-12)
    assert q == pytest.approx(q1) and qd == pytest.approx(v1) and qdd == pytest.approx(a1, abs=1e-6)
    assert plan.reference(0.0)[2] == pytest.approx(np.zeros(6))


def test_quintic_segments_built_at_once_match_the_one_at_a_time_build() -> None:
    """A many-point planner trajectory (every point with velocity and acceleration) gives the same segments as
    the per-segment build, and the same first rejection for a point that needs too much speed."""
    from common import trajectory as tr

    rng = np.random.default_rng(0)
    n = 120
    times = 0.05 * np.arange(1, n + 1)
    q = Q0 + np.cumsum(rng.normal(0.0, 0.002, (n, 6)), axis=0)
    v = rng.normal(0.0, 0.02, (n, 6))
    a = rng.normal(0.0, 0.2, (n, 6))
    points = [pt(q[i], float(times[i]), v[i], a[i]) for i in range(n)]
    fast = plan_trajectory(traj(points), Q0, V0, LIMITS)
    kq, kt = np.vstack([Q0, q]), np.concatenate([[0.0], times])
    kv, ka = np.vstack([V0, v]), np.vstack([np.zeros(6), a])
    for i, seg in enumerate(fast.segments):
        one = tr._quintic(kq[i], kv[i], ka[i], kq[i + 1], kv[i + 1], ka[i + 1], float(kt[i + 1] - kt[i]))
        assert seg.t0 == kt[i] and seg.t1 == kt[i + 1]
        np.testing.assert_allclose(seg.coeffs, one, rtol=1e-12, atol=1e-12)
    points[70] = pt(q[70] + 0.5, float(times[70]), v[70], a[70])  # a jump no 3.14 rad/s can make in 50 ms
    with pytest.raises(TrajectoryRejected, match=r"^segment 70 \(3\.500-3\.550 s\) needs"):
        plan_trajectory(traj(points), Q0, V0, LIMITS)


def test_joint_order_is_remapped() -> None:
    """Points in another joint order are reordered to the UR order."""
    names = tuple(reversed(JOINT_NAMES))
    q1 = Q0 + np.arange(6) * 0.01
    plan = plan_trajectory(traj([pt(q1[::-1], 1.0)], names=names), Q0, V0, LIMITS)
    assert plan.final == pytest.approx(q1)


@pytest.mark.parametrize(
    ("points", "names", "match"),
    [
        (
            [pt(Q0 + np.array([0, 0, 2.0, 0, 0, 0]), 5.0)],
            JOINT_NAMES,
            "elbow_joint = 3.5700 rad is outside its limits \\[-3.1400, 3.1400\\]",
        ),
        ([pt(Q0 + 1.0, 0.1)], JOINT_NAMES, "over its limit 3.140 rad/s; give the points more time"),
        ([pt(Q0 + 0.3, 0.0)], JOINT_NAMES, "first point at t=0 is 0.3000 rad from the current"),
        ([pt(Q0, 1.0, v=np.full(6, 4.0))], JOINT_NAMES, "velocity 4.000 rad/s exceeds the limit"),
        ([pt(Q0, 1.0)], ("a", "b", "c", "d", "e", "f"), "joint_names must be the six UR5e joints"),
    ],
)
def test_rejections_name_the_problem(points: list[TrajectoryPoint], names: tuple[str, ...], match: str) -> None:
    """Out-of-limit positions, too-fast segments, a far t=0 start, fast velocities and wrong names are refused."""
    with pytest.raises(TrajectoryRejected, match=match):
        plan_trajectory(traj(points, names=names), Q0, V0, LIMITS)


def test_executor_preempts_and_finishes() -> None:
    """A new trajectory replaces the active one from the current state; the end is reached and held."""
    ex = Executor(LIMITS, Q0)
    assert ex.command(traj([pt(Q0 + 0.5, 2.0)]), 0.0, Q0, V0).accepted
    assert ex.state is ExecState.EXECUTING
    q_mid, v_mid, _ = ex.reference(1.0)
    out = ex.command(traj([pt(Q0 - 0.2, 2.0)]), 1.0, q_mid, v_mid)
    assert out.accepted and ex.reference(1.0)[0] == pytest.approx(q_mid)
    assert ex.reference(3.0 + 1e-9)[0] == pytest.approx(Q0 - 0.2)
    assert ex.state is ExecState.IDLE


def test_hold_freezes_current_position() -> None:
    """A one-point zero-velocity trajectory at the current position holds the arm where it is, at once."""
    ex = Executor(LIMITS, Q0)
    ex.command(traj([pt(Q0 + 0.5, 2.0)]), 0.0, Q0, V0)
    q_now = ex.reference(1.0)[0]
    stale = q_now - 0.01  # the hold's positions may be a few ms old
    out = ex.command(traj([pt(stale, 0.5, v=np.zeros(6))], phase="hold"), 1.0, q_now, np.full(6, 0.3))
    assert out.accepted and ex.state is ExecState.HOLDING
    q, qd, _ = ex.reference(1.2)
    assert q == pytest.approx(q_now) and qd == pytest.approx(np.zeros(6))


def test_rejection_holds_the_arm() -> None:
    """A refused trajectory stops the active one: the arm holds where it is and the reason is kept."""
    ex = Executor(LIMITS, Q0)
    ex.command(traj([pt(Q0 + 0.5, 2.0)]), 0.0, Q0, V0)
    q_now = ex.reference(0.5)[0]
    out = ex.command(traj([pt(Q0 + np.array([3.0, 0, 0, 0, 0, 0]), 0.2)]), 0.5, q_now, V0)
    assert not out.accepted and ex.state is ExecState.REJECTED
    assert "rad/s" in ex.reason
    assert ex.reference(2.0)[0] == pytest.approx(q_now)


def _handover(first: JointTrajectory, ex: Executor, t_hand: float, goal: np.ndarray, start_ns: int) -> JointTrajectory:
    """A trajectory from the executor's commanded state at ``t_hand`` to ``goal`` (what an online planner sends)."""
    q, v, a = ex.plan.reference(t_hand - ex.t_start)
    return JointTrajectory(
        id="next",
        source="test",
        phase="approach",
        joint_names=JOINT_NAMES,
        start_ns=start_ns,
        points=(pt(q, 0.0, v, a), pt(goal, 2.0, np.zeros(6), np.zeros(6))),
    )


def test_a_trajectory_with_start_ns_waits_for_its_start_and_takes_over_without_a_jump() -> None:
    """Sent early, it is queued while the active one runs on; at its start the reference continues smoothly."""
    ex = Executor(LIMITS, Q0)
    first = traj([pt(Q0 + 0.4, 2.0, np.zeros(6), np.zeros(6))])
    assert ex.command(first, 0.0, Q0, V0).accepted
    nxt = _handover(first, ex, 1.0, Q0 + np.array([0.4, 0.1, 0, 0, 0, 0]), start_ns=1_000_000_000)
    out = ex.command(nxt, 0.9, ex.reference(0.9)[0], ex.reference(0.9)[1])
    assert out.accepted and out.reason.startswith("queued until 1.000") and ex.trajectory_id == "t"
    before = ex.reference(0.999)
    after = ex.reference(1.001)
    assert ex.trajectory_id == "next" and ex.t_start == pytest.approx(1.0)
    assert np.abs(after[0] - before[0]).max() < 1e-3 and np.abs(after[1] - before[1]).max() < 1e-3  # no jump


def test_a_late_start_ns_starts_where_it_would_be_and_a_stale_or_jumping_one_is_refused() -> None:
    """Late, it takes over where it would be by now; refused, the arm goes on with what it does (no dead stop)."""
    ex = Executor(LIMITS, Q0)
    first = traj([pt(Q0 + 0.4, 2.0, np.zeros(6), np.zeros(6))])
    ex.command(first, 0.0, Q0, V0)
    same_goal = _handover(first, ex, 1.0, Q0 + 0.4, start_ns=1_000_000_000)
    q_now, v_now, _ = ex.reference(1.02)
    assert ex.command(same_goal, 1.02, q_now, v_now).accepted  # 20 ms late: it runs from its start, 20 ms in
    assert ex.trajectory_id == "next" and ex.t_start == pytest.approx(1.0)
    ex2 = Executor(LIMITS, Q0)
    ex2.command(first, 0.0, Q0, V0)
    stale = ex2.command(_handover(first, ex2, 1.0, Q0 + 0.5, start_ns=1_000_000_000), 3.5, Q0, V0)
    assert not stale.accepted and "behind the sim" in stale.reason and ex2.trajectory_id == "t"
    elsewhere = _handover(first, ex2, 1.0, Q0 + np.array([0.9, 0, 0, 0, 0, 0]), start_ns=1_000_000_000)
    jump = ex2.command(elsewhere, 1.4, ex2.reference(1.4)[0], V0)  # 0.4 s late towards another goal: it would jump
    assert not jump.accepted and "move the commanded reference" in jump.reason
    assert ex2.state is ExecState.EXECUTING and ex2.trajectory_id == "t"  # going on with what it had


def test_a_start_ns_whose_first_point_is_not_the_commanded_state_is_refused() -> None:
    ex = Executor(LIMITS, Q0)
    ex.command(traj([pt(Q0 + 0.4, 2.0, np.zeros(6), np.zeros(6))]), 0.0, Q0, V0)
    bad = JointTrajectory(
        id="bad",
        source="test",
        phase="approach",
        joint_names=JOINT_NAMES,
        start_ns=1_000_000_000,
        points=(pt(Q0 + 0.35, 0.0, np.zeros(6), np.zeros(6)), pt(Q0 + 0.5, 2.0)),
    )
    out = ex.command(bad, 0.9, ex.reference(0.9)[0], V0)
    assert not out.accepted and "move the commanded reference" in out.reason and ex.trajectory_id == "t"
    hold_after_queue = Executor(LIMITS, Q0)
    hold_after_queue.command(traj([pt(Q0 + 0.4, 2.0)]), 0.0, Q0, V0)
    queued = _handover(traj([pt(Q0 + 0.4, 2.0)]), hold_after_queue, 1.0, Q0 + 0.5, start_ns=1_000_000_000)
    assert hold_after_queue.command(queued, 0.5, Q0, V0).accepted
    hold_after_queue.hold(0.6, Q0 + 0.1, reason="test")
    hold_after_queue.reference(1.5)
    assert hold_after_queue.state is ExecState.HOLDING and hold_after_queue.queued is None  # a hold drops it


def test_a_controlled_stop_is_smooth_within_its_deceleration_and_never_turns_back() -> None:
    """stop_plan from a moving state: the same position and velocity at its start, zero acceleration at both ends,
    every joint's deceleration within the limit, velocities never changing sign, at rest v T / 2 on."""
    q, v = Q0.copy(), np.array([0.8, -0.4, 0.2, 0.0, 0.1, -0.05])
    plan = stop_plan(q, v, 8.0)
    span = plan.duration
    assert span == pytest.approx(1.5 * 0.8 / 8.0)
    q_s, v_s, a_s = plan.reference(0.0)
    assert q_s == pytest.approx(q) and v_s == pytest.approx(v) and a_s == pytest.approx(np.zeros(6))
    ts = np.linspace(0.0, span, 200)
    refs = [plan.reference(t) for t in ts]
    assert max(float(np.max(np.abs(a))) for _, _, a in refs) <= 8.0 + 1e-9
    assert all(np.all(vt * v >= -1e-12) for _, vt, _ in refs)
    q_e, v_e, a_e = plan.reference(span + 1.0)
    assert q_e == pytest.approx(q + v * span / 2) and v_e == pytest.approx(np.zeros(6))
    assert plan.reference(span - 1e-9)[2] == pytest.approx(np.zeros(6), abs=1e-6)
    assert not stop_plan(q, np.zeros(6), 8.0).segments  # at rest: a hold


def test_a_hold_on_robot_trajectory_is_a_controlled_stop_from_the_reference_and_a_second_changes_nothing() -> None:
    """Mid-move, a hold with a stop deceleration holds (state holding) along stop_plan from the commanded reference
    at that time; another hold during it keeps the same stop; without a deceleration the hold is at once."""
    ex = Executor(LIMITS, Q0)
    ex.command(traj([pt(Q0 + 0.5, 2.0)]), 0.0, Q0, V0)
    q_ref, v_ref, _ = ex.reference(1.0)
    hold = traj([pt(q_ref, 0.0, np.zeros(6))], phase="hold")
    out = ex.command(hold, 1.0, q_ref, v_ref, stop_deceleration=8.0)
    assert out.accepted and ex.state is ExecState.HOLDING and "stopping over" in ex.reason
    expected = stop_plan(q_ref, v_ref, 8.0)
    assert expected.duration > 0 and ex.stopping_s == pytest.approx(expected.duration)
    for dt in (0.0, 0.01, 0.05, 1.0):
        assert ex.reference(1.0 + dt)[0] == pytest.approx(expected.reference(dt)[0])
    ex.command(hold, 1.02, q_ref, v_ref, stop_deceleration=8.0)
    assert ex.t_start == 1.0 and ex.reference(1.03)[0] == pytest.approx(expected.reference(0.03)[0])
    at_once = Executor(LIMITS, Q0)
    at_once.command(traj([pt(Q0 + 0.5, 2.0)]), 0.0, Q0, V0)
    at_once.command(hold, 1.0, q_ref, v_ref)
    assert at_once.stopping_s == 0.0 and at_once.reference(1.5)[0] == pytest.approx(q_ref)
