"""Geometric paths: LIN tool poses on a straight line (paper §2.4.2), PTP joint lines (§2.4.1), spoon tilt.

Pure: numpy and Pinocchio only. Poses are ``pin.SE3`` in the robot base frame;
positions in m, angles in rad.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from common.errors import FeedingError

Array = npt.NDArray[np.float64]


class PlanningError(FeedingError):
    """A segment cannot be planned; the reason says why and the arm keeps holding."""


def pose_from_rpy(position: Sequence[float], rpy: Sequence[float]) -> pin.SE3:
    """Pose from position (m) and roll, pitch, yaw (rad, R = Rz·Ry·Rx)."""
    rot = pin.rpy.rpyToMatrix(float(rpy[0]), float(rpy[1]), float(rpy[2]))
    return pin.SE3(rot, np.asarray(position, dtype=np.float64).reshape(3))


def slerp(r0: Array, r1: Array, s: float) -> Array:
    """Rotation a fraction ``s`` in [0, 1] of the way from r0 to r1 (geodesic, constant rate)."""
    return np.asarray(r0 @ pin.exp3(s * pin.log3(r0.T @ r1)), dtype=np.float64)


def lin_poses(start: pin.SE3, goal: pin.SE3, *, max_step: float, max_rotation_step: float) -> list[pin.SE3]:
    """Poses on the straight line from ``start`` to ``goal``, excluding ``start``, including ``goal``.

    Position is interpolated linearly and orientation by slerp with the same
    fraction, in equal steps no longer than ``max_step`` m and ``max_rotation_step``
    rad (at least one step).
    """
    dist = float(np.linalg.norm(goal.translation - start.translation))
    angle = float(np.linalg.norm(pin.log3(start.rotation.T @ goal.rotation)))
    n = max(1, math.ceil(dist / max_step - 1e-9), math.ceil(angle / max_rotation_step - 1e-9))
    out = []
    for i in range(1, n + 1):
        s = i / n
        p = (1 - s) * start.translation + s * goal.translation
        out.append(pin.SE3(slerp(start.rotation, goal.rotation, s), p))
    return out


def check_jumps(q_start: Array, solutions: Array, threshold: float) -> None:
    """Raise PlanningError if consecutive joint solutions (n, 6) differ by more than ``threshold`` rad.

    ``q_start`` (6,) is the configuration the line starts from (the first
    solution is compared with it).
    """
    q = np.vstack([q_start, solutions])
    steps = np.max(np.abs(np.diff(q, axis=0)), axis=1)
    i = int(np.argmax(steps))
    if steps[i] > threshold:
        j = int(np.argmax(np.abs(q[i + 1] - q[i])))
        raise PlanningError(
            f"joint-space jump of {steps[i]:.3f} rad (joint {j}) between LIN poses {i} and {i + 1} "
            f"of {len(solutions)}, "
            f"over the jump threshold {threshold:g} rad (a singularity or a branch change); segment refused "
            "before any motion"
        )


def tilt(rotation: Array) -> float:
    """Spoon tilt from level, rad: the angle between the tool z axis (bowl normal) and world z."""
    return float(math.acos(max(-1.0, min(1.0, float(rotation[2, 2])))))


def waypoint_errors(actual: pin.SE3, target: pin.SE3) -> tuple[float, float]:
    """Distance (m) and rotation angle (rad) from ``actual`` to ``target``."""
    dp = float(np.linalg.norm(target.translation - actual.translation))
    dr = float(np.linalg.norm(pin.log3(actual.rotation.T @ target.rotation)))
    return dp, dr


def line_deviation(points: Array, a: Array, b: Array) -> float:
    """Largest distance (m) of positions ``points`` (n, 3) from the segment a–b (3,)."""
    ab = b - a
    length2 = float(ab @ ab)
    if length2 == 0.0:
        return float(np.max(np.linalg.norm(points - a[None, :], axis=1)))
    s = np.clip((points - a[None, :]) @ ab / length2, 0.0, 1.0)
    closest = a[None, :] + s[:, None] * ab[None, :]
    return float(np.max(np.linalg.norm(points - closest, axis=1)))
