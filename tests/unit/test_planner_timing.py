"""The quintic time-scaling: smooth ends, every limit kept, slower near the mouth, the paper's fixed durations."""

from __future__ import annotations

import numpy as np

from services.planner.timing import quintic, quintic_inverse, time_path, tool_speed_limits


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


def test_slow_zone_near_the_mouth_slows_the_tool() -> None:
    """Samples within slow_radius of the mouth get slow_speed; a path ending there takes longer."""
    s, q, p = _line()
    mouth = np.array([0.3, 0, 0])
    limits = tool_speed_limits(p, phase_speed=0.15, mouth=mouth, slow_radius=0.1, slow_speed=0.06)
    near = np.linalg.norm(p - mouth, axis=1) < 0.1
    assert np.all(limits[near] == 0.06) and np.all(limits[~near] == 0.15)
    kw = {"joint_velocity": 10.0, "joint_acceleration": 100.0, "min_duration": 0.1, "margin": 0.0}
    slow = time_path(s, q, p, tool_speed=limits, **kw)
    plain = time_path(s, q, p, tool_speed=np.full(len(s), 0.15), **kw)
    assert slow.timing.duration > plain.timing.duration
    speed = np.linalg.norm(np.gradient(p, slow.times, axis=0), axis=1)
    assert speed[near].max() <= 0.06 * 1.02


def test_fixed_duration_replicates_the_papers_run() -> None:
    """fixed_duration (paper §3.1: 8–10 s per segment) replaces a shorter duration, never a longer one."""
    s, q, p = _line()
    kw = {"joint_velocity": 1.0, "joint_acceleration": 2.0, "tool_speed": np.full(len(s), 0.5), "margin": 0.0}
    assert time_path(s, q, p, min_duration=0.1, fixed_duration=8.0, **kw).timing.duration == 8.0
    assert time_path(s, q, p, min_duration=0.1, fixed_duration=8.0, **kw).timing.limited_by == "fixed_duration"
    slow = time_path(s, q, p, min_duration=0.1, fixed_duration=0.01, **kw)
    assert slow.timing.limited_by != "fixed_duration" and slow.timing.duration > 0.01
