"""Time-optimal timing of a planned path (services/planner/topp.py, issue 14 req. 2): within every limit,
fast where the limit is high and slow where it is low, faster than one quintic, and the time-optimal rate
agreeing with the toppra package's on the same path."""

from __future__ import annotations

import numpy as np
import pytest

from services.planner.timing import path_derivatives, time_path
from services.planner.topp import Profile, profile_times, rate_bounds, reachability, time_path_optimal

V, A, J = 0.45, 1.0, 5.0  # rad/s, rad/s², rad/s³: the approach phase's limits (config/feeding.toml)


def _curve(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A curved joint path (n, 6) over s in [0, 1] and a stand-in tool path (n, 3): 0.3 m along x."""
    s = np.linspace(0.0, 1.0, n)
    base = np.array([0.2, -0.6, 0.9, -0.3, 0.5, 0.1])
    bend = np.array([0.3, 0.2, -0.25, 0.4, -0.2, 0.15])
    q = s[:, None] * base + np.sin(np.pi * s)[:, None] * bend
    p = np.stack([0.3 * s, 0.05 * np.sin(np.pi * s), np.zeros(n)], axis=1)
    return s, q, p


def _timed(s, q, p, tool_speed, margin=0.05):  # type: ignore[no-untyped-def]
    return time_path_optimal(
        s,
        q,
        p,
        joint_velocity=V,
        joint_acceleration=A,
        joint_jerk=J,
        tool_speed=tool_speed,
        min_duration=0.5,
        margin=margin,
    )


def test_the_timed_path_starts_and_ends_at_rest_and_keeps_every_limit_at_its_points() -> None:
    s, q, p = _curve(40)
    out = _timed(s, q, p, np.full(len(s), 0.25))
    assert np.all(np.diff(out.times) > 0)
    assert out.times[0] == 0.0 and out.times[-1] == pytest.approx(out.timing.duration)
    assert np.abs(out.velocities[[0, -1]]).max() == 0.0 and np.abs(out.accelerations[[0, -1]]).max() == 0.0
    assert np.abs(out.velocities).max() <= V * 1.0001
    assert np.abs(out.accelerations).max() <= A * 1.0001
    assert out.timing.peak_joint_velocity <= V * 1.0001
    assert out.timing.peak_joint_velocity > 0.8 * V  # it does use the speed it is allowed
    np.testing.assert_array_equal(out.positions, q)  # the path's own samples, re-timed only


def test_the_spoon_is_fast_where_the_tool_speed_limit_is_high_and_slow_where_it_is_low() -> None:
    s, q, p = _curve(60)
    limit = np.where(s < 0.5, 0.5, 0.03)  # far from the face, then near it
    out = _timed(s, q, p, limit)
    dp, _ = path_derivatives(p, s)
    dq, _ = path_derivatives(q, s)
    sd = np.abs(out.velocities[:, 0]) / np.maximum(np.abs(dq[:, 0]), 1e-12)  # ṡ from the first joint
    tool = np.linalg.norm(dp, axis=1) * sd
    assert tool[s >= 0.55].max() <= 0.03 * 1.001
    assert tool[s < 0.45].max() > 3 * 0.03  # not held to the slow limit all the way
    slow_everywhere = _timed(s, q, p, np.full(len(s), 0.03))
    assert out.timing.duration < 0.8 * slow_everywhere.timing.duration


def test_a_long_path_takes_less_time_than_one_quintic_under_the_same_limits() -> None:
    s, q, p = _curve(40)
    optimal = _timed(s, q, p, np.full(len(s), 0.25))
    quintic = time_path(
        s, q, p, joint_velocity=V, joint_acceleration=A, tool_speed=np.full(len(s), 0.25), min_duration=0.5, margin=0.05
    )
    assert optimal.timing.duration < 0.8 * quintic.timing.duration, (optimal.timing, quintic.timing)


def test_a_path_that_does_not_move_stays_for_the_shortest_duration() -> None:
    q = np.tile(np.array([0.1, -1.0, 1.2, 0.0, 0.3, 0.0]), (2, 1))
    out = _timed(np.array([0.0, 1.0]), q, np.zeros((2, 3)), np.full(2, 0.25))
    assert out.timing.duration == 0.5 and out.timing.limited_by == "min_duration"
    assert np.abs(out.velocities).max() == 0.0


def test_the_time_optimal_rate_agrees_with_toppra_on_the_same_path() -> None:
    """The reachability passes alone (no smoothing), against the toppra package: same limits, same grid."""
    toppra = pytest.importorskip("toppra")
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    s, q, _ = _curve(200)
    dq, ddq = path_derivatives(q, s)
    x_max = rate_bounds(dq, V, np.zeros((len(s), 3)), np.ones(len(s)), None)["joint_velocity"]
    ours = profile_times(s, reachability(s, dq, ddq, x_max, A))[-1]
    path = toppra.SplineInterpolator(s, q)
    problem = algo.TOPPRA(
        [
            constraint.JointVelocityConstraint(np.tile([-V, V], (6, 1))),
            constraint.JointAccelerationConstraint(np.tile([-A, A], (6, 1))),
        ],
        path,
        gridpoints=s,
        parametrizer="ParametrizeConstAccel",
    )
    theirs = problem.compute_trajectory(0, 0).duration
    assert ours == pytest.approx(theirs, rel=0.02), (ours, theirs)


def test_profile_times_follow_constant_acceleration_between_grid_points() -> None:
    s = np.array([0.0, 0.5, 1.0])
    t = profile_times(s, Profile(x=np.array([0.0, 1.0, 0.0]), u=np.array([1.0, -1.0])))
    np.testing.assert_allclose(t, [0.0, 1.0, 2.0])
