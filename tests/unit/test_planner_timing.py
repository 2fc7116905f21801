"""The quintic time-scaling: smooth ends, every limit kept (the body model's too), the paper's fixed durations."""

from __future__ import annotations

import numpy as np
import pytest

from services.planner.timing import quintic, quintic_inverse, time_path


def _line(n: int = 41, length: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.linspace(0, 1, n)
    q = np.outer(s, [0.5, -0.3, 0.2, 0.1, 0.4, 0.0])
    p = np.outer(s, [length, 0, 0])
    return s, q, p


def test_quintic_starts_and_ends_at_rest() -> None:
    """s goes 0 -> 1 with zero velocity and acceleration at both ends; the inverse recovers τ."""
    s, ds, dds = quintic(np.array([0.0, 1.0]))
    assert list(s) == [0.0, 1.0] and list(ds) == [0.0, 0.0] and list(dds) == [0.0, 0.0]
    tau = np.linspace(0, 1, 101)
    assert np.allclose(quintic_inverse(quintic(tau)[0]), tau, atol=1e-9)


def test_duration_is_set_by_the_tightest_limit() -> None:
    """Each limit in turn sets the duration, and the sampled profile stays within all of them."""
    s, q, p = _line()
    fast = np.full(len(s), 10.0)
    for vmax, amax, v_tool, expected in (
        (0.1, 100.0, fast, "joint_velocity"),
        (10.0, 0.05, fast, "joint_acceleration"),
        (10.0, 100.0, np.full(len(s), 0.05), "tool_speed"),
    ):
        tp = time_path(
            s, q, p, joint_velocity=vmax, joint_acceleration=amax, tool_speed=v_tool, min_duration=0.1, margin=0.0
        )
        assert tp.timing.limited_by == expected
        assert np.abs(tp.velocities).max() <= vmax * (1 + 1e-9)
        assert np.abs(tp.accelerations).max() <= amax * (1 + 1e-6)
        speed = np.linalg.norm(np.gradient(p, tp.times, axis=0), axis=1)
        assert speed.max() <= v_tool.max() * 1.01
        assert np.all(tp.velocities[[0, -1]] == 0) and np.allclose(tp.accelerations[[0, -1]], 0)
        assert tp.times[0] == 0 and np.all(np.diff(tp.times) > 0)


def test_approach_limit_stretches_the_duration_until_every_pair_obeys_it() -> None:
    """An approach rate over its allowed speed sets the duration; the timed approach speed then stays within it."""
    s, q, p = _line()
    kw = {"joint_velocity": 10.0, "joint_acceleration": 100.0, "min_duration": 0.1, "margin": 0.0}
    tool = np.full(len(s), 10.0)
    rates = np.column_stack([np.full(len(s), 0.3), np.full(len(s), -0.5)])  # m per unit ds/dt: towards, away
    allowed = np.column_stack([np.linspace(0.5, 0.05, len(s)), np.full(len(s), 0.01)])  # m/s: tighter near the end
    plain = time_path(s, q, p, tool_speed=tool, **kw)
    body = time_path(s, q, p, tool_speed=tool, approach=(rates, allowed), **kw)
    assert body.timing.limited_by == "body_model" and body.timing.duration > plain.timing.duration
    sdot = np.gradient(s, body.times)  # ds/dt of the timed path
    speed = rates[:, 0] * sdot
    assert np.all(speed <= allowed[:, 0] * 1.02)  # the receding pair (negative rate) never counts
    assert 0.95 < body.timing.peak_approach_use <= 1.0 + 1e-9


def test_fixed_duration_replicates_the_papers_run() -> None:
    """fixed_duration (paper §3.1: 8–10 s per segment) replaces a shorter duration, never a longer one."""
    s, q, p = _line()
    kw = {"joint_velocity": 1.0, "joint_acceleration": 2.0, "tool_speed": np.full(len(s), 0.5), "margin": 0.0}
    assert time_path(s, q, p, min_duration=0.1, fixed_duration=8.0, **kw).timing.duration == 8.0
    assert time_path(s, q, p, min_duration=0.1, fixed_duration=8.0, **kw).timing.limited_by == "fixed_duration"
    slow = time_path(s, q, p, min_duration=0.1, fixed_duration=0.01, **kw)
    assert slow.timing.limited_by != "fixed_duration" and slow.timing.duration > 0.01


def test_a_joint_line_takes_the_time_optimal_jerk_limited_profile_within_every_limit() -> None:
    """Ruckig's profile for a rest-to-rest joint line: on the line, at rest at both ends, within the joint
    velocity, acceleration and jerk limits, and shorter than the quintic under the same limits, whose peak
    velocity is 1.9 times its mean."""
    from services.planner.timing import time_joint_line

    q0 = np.array([-1.57, -1.57, 1.57, -1.57, -1.57, 0.0])
    q1 = q0 + np.array([1.2, -0.4, 0.8, 0.3, -2.0, 0.5])
    reach = np.array([0.3, 0.0, 0.0])
    kw = {"joint_velocity": 0.45, "joint_acceleration": 2.0, "min_duration": 0.5, "margin": 0.0}
    tp = time_joint_line(q0, q1, joint_jerk=8.0, tool_speed=10.0, tool_positions=lambda q: q[:, :3] @ np.eye(3), **kw)
    assert np.array_equal(tp.positions[0], q0) and np.array_equal(tp.positions[-1], q1)
    assert not tp.velocities[[0, -1]].any() and not tp.accelerations[[0, -1]].any()
    along = (tp.positions - q0) @ (q1 - q0) / ((q1 - q0) @ (q1 - q0))
    np.testing.assert_allclose(tp.positions, q0 + np.outer(along, q1 - q0), atol=1e-9)  # on the line
    assert np.abs(tp.velocities).max() <= 0.45 * (1 + 1e-6) and np.abs(tp.accelerations).max() <= 2.0 * (1 + 1e-6)
    jerk = np.diff(tp.accelerations, axis=0) / np.diff(tp.times)[:, None]
    assert np.abs(jerk).max() <= 8.0 * (1 + 1e-6)
    s = np.linspace(0, 1, 41)
    quintic_line = time_path(s, q0 + np.outer(s, q1 - q0), np.outer(s, reach), tool_speed=np.full(41, 10.0), **kw)
    assert tp.timing.duration < 0.6 * quintic_line.timing.duration  # 2.0 rad at 0.45 rad/s: 4.8 s against 8.3 s
    assert tp.timing.limited_by == "joint_velocity"
    short = time_joint_line(q0, q0 + 0.1, joint_jerk=8.0, tool_speed=10.0, tool_positions=lambda q: q[:, :3], **kw)
    assert short.timing.limited_by == "joint_acceleration"  # too short to reach the cruise speed


def test_a_joint_line_is_slowed_by_the_tool_speed_and_the_body_model_it_would_exceed() -> None:
    """Where the tool speed or the approach speed towards a body part would pass its limit, the whole profile
    is slowed by that ratio, and then keeps it; a tiny move lasts min_duration."""
    from services.planner.timing import time_joint_line

    q0 = np.zeros(6)
    q1 = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])

    def tip(q: np.ndarray) -> np.ndarray:  # a 1 m lever on joint 1
        return np.stack([np.cos(q[:, 0]), np.sin(q[:, 0]), np.zeros(len(q))], axis=1)

    kw = {"joint_velocity": 1.0, "joint_acceleration": 2.0, "joint_jerk": 10.0, "min_duration": 0.5, "margin": 0.0}
    slow_tool = time_joint_line(q0, q1, tool_speed=0.2, tool_positions=tip, **kw)
    speed = np.linalg.norm(np.gradient(tip(slow_tool.positions), slow_tool.times, axis=0), axis=1)
    assert slow_tool.timing.limited_by == "tool_speed" and speed.max() <= 0.2 * 1.01

    def approach(s: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # 1 m per unit ds/dt, 0.1 m/s
        return np.ones((len(s), 1)), np.full((len(s), 1), 0.1)

    body = time_joint_line(q0, q1, tool_speed=10.0, tool_positions=tip, approach=approach, **kw)
    s_dot = np.abs(body.velocities[:, 0])  # the line is joint 1 alone, 1 rad long
    assert body.timing.limited_by == "body_model" and s_dot.max() <= 0.1 * (1 + 1e-6)
    assert body.timing.peak_approach_use <= 1.0 + 1e-6
    tiny = time_joint_line(q0, q1 * 1e-4, tool_speed=10.0, tool_positions=tip, **kw)
    assert tiny.timing.limited_by == "min_duration" and tiny.timing.duration == pytest.approx(0.5, rel=1e-3)
