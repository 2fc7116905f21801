"""LIN poses on the line (lerp + slerp at max_step), the jump check, tilt and line deviation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.planner.path import (
    PlanningError,
    check_jumps,
    lin_poses,
    line_deviation,
    pose_from_rpy,
    slerp,
    tilt,
    waypoint_errors,
)


def test_lin_poses_are_evenly_spaced_on_the_line() -> None:
    """25 cm at a 1 cm max_step gives 25 poses, 1 cm apart, on the line, ending exactly at the goal."""
    a = pose_from_rpy([0.36, 0.42, 0.06], [0, 0, 0])
    b = pose_from_rpy([0.45, 0.20, 0.20], [0, 0, 0])
    poses = lin_poses(a, b, max_step=0.01, max_rotation_step=0.05)
    pts = np.array([p.translation for p in poses])
    d = np.linalg.norm(b.translation - a.translation)
    assert len(poses) == int(np.ceil(d / 0.01))
    steps = np.linalg.norm(np.diff(np.vstack([a.translation, pts]), axis=0), axis=1)
    assert np.allclose(steps, d / len(poses)) and steps.max() <= 0.01
    assert line_deviation(pts, a.translation, b.translation) < 1e-12
    assert np.allclose(pts[-1], b.translation) and np.allclose(poses[-1].rotation, b.rotation)


def test_orientation_is_slerped_at_a_constant_rate() -> None:
    """A 90° turn in place is split by max_rotation_step and every step turns by the same angle."""
    a = pose_from_rpy([0.5, 0, 0.3], [0, 0, 0])
    b = pose_from_rpy([0.5, 0, 0.3], [0, np.pi / 2, 0])
    poses = lin_poses(a, b, max_step=0.01, max_rotation_step=0.1)
    assert len(poses) == 16  # ceil(1.5708 / 0.1)
    rots = [a.rotation] + [p.rotation for p in poses]
    angles = [np.linalg.norm(pin.log3(r0.T @ r1)) for r0, r1 in zip(rots, rots[1:], strict=False)]
    assert np.allclose(angles, np.pi / 2 / 16)
    half = slerp(a.rotation, b.rotation, 0.5)
    assert np.isclose(np.degrees(tilt(half)), 45.0)


def test_a_jump_refuses_the_segment_with_the_reason() -> None:
    """Consecutive solutions more than the threshold apart raise PlanningError naming the step and the joint."""
    q0 = np.zeros(6)
    sols = np.array([[0.01, 0, 0, 0, 0, 0], [0.02, 0, 0, 0.5, 0, 0], [0.03, 0, 0, 0.5, 0, 0]])
    with pytest.raises(PlanningError, match=r"jump of 0.500 rad \(joint 3\) between LIN poses 1 and 2 of 3"):
        check_jumps(q0, sols, 0.2)
    check_jumps(q0, sols, 0.6)  # within the threshold: no error


def test_tilt_and_errors() -> None:
    """Tilt is the angle of the bowl normal from world z; errors are distance and rotation angle."""
    assert tilt(pose_from_rpy([0, 0, 0], [0, 0, 0]).rotation) == 0.0
    assert np.isclose(tilt(pose_from_rpy([0, 0, 0], [0.1, 0, 0]).rotation), 0.1)
    assert np.isclose(tilt(pose_from_rpy([0, 0, 0], [0, 0, 1.0]).rotation), 0.0)  # yaw keeps it level
    dp, dr = waypoint_errors(pose_from_rpy([0, 0, 0], [0, 0, 0]), pose_from_rpy([0.003, 0.004, 0], [0, 0, 0.02]))
    assert np.isclose(dp, 0.005) and np.isclose(dr, 0.02)
    assert np.isclose(line_deviation(np.array([[0.5, 0.1, 0]]), np.zeros(3), np.array([1.0, 0, 0])), 0.1)
