"""Pose helpers shared by the IK service, the planner and the report (pure: Pinocchio's SE(3) and numpy).

Orientation conventions everywhere: rpy with R = Rz(yaw)·Ry(pitch)·Rx(roll), quaternions as (w, x, y, z)
with w >= 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pinocchio as pin

Vector = npt.NDArray[np.float64]


def pose_to_se3(
    position: Sequence[float],
    *,
    rpy: Sequence[float] | None = None,
    quaternion: Sequence[float] | None = None,
) -> pin.SE3:
    """Pose from position (m) and rpy (rad, R = Rz·Ry·Rx) or a quaternion (w, x, y, z).

    The quaternion is normalised.
    """
    if (rpy is None) == (quaternion is None):
        raise ValueError("give exactly one of rpy or quaternion")
    if rpy is not None:
        rot = pin.rpy.rpyToMatrix(float(rpy[0]), float(rpy[1]), float(rpy[2]))
    else:
        assert quaternion is not None
        w, x, y, z = (float(v) for v in quaternion)
        quat = pin.Quaternion(w, x, y, z)
        quat.normalize()
        rot = quat.toRotationMatrix()
    return pin.SE3(rot, np.asarray(position, dtype=np.float64).reshape(3))


def se3_to_quaternion(pose: pin.SE3) -> Vector:
    """Orientation of ``pose`` as (w, x, y, z), w >= 0."""
    c = pin.Quaternion(pose.rotation).coeffs()  # x, y, z, w
    q = np.array([c[3], c[0], c[1], c[2]], dtype=np.float64)
    return -q if q[0] < 0 else q


def se3_to_rpy(pose: pin.SE3) -> Vector:
    """Orientation of ``pose`` as roll, pitch, yaw (rad, R = Rz·Ry·Rx)."""
    return np.asarray(pin.rpy.matrixToRpy(pose.rotation), dtype=np.float64)


def pose_errors(actual: pin.SE3, target: pin.SE3) -> tuple[float, float]:
    """Distance (m) and rotation angle (rad) from ``actual`` to ``target``."""
    dp = float(np.linalg.norm(target.translation - actual.translation))
    dr = float(np.linalg.norm(pin.log3(actual.rotation.T @ target.rotation)))
    return dp, dr
