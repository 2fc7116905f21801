"""Messages of the IK service (ik/query, ik/fk, ik/status; docs/ik.md)."""

from __future__ import annotations

import math
from dataclasses import field
from typing import Any, ClassVar

from common.errors import ValidationError
from common.messages.base import N_JOINTS, Message, _meta, f_bool, f_float, f_floats, f_int, f_str, message

# --------------------------------------------------------------------------- ---- ik
# Requests and replies of the IK service (services/ik) on ik/query and ik/fk.
# Poses are in the robot base frame; orientation is roll/pitch/yaw (the paper's
# config form, ROS convention R = Rz(yaw)·Ry(pitch)·Rx(roll)) or a unit
# quaternion (w, x, y, z), exactly one of the two.

IK_FRAMES: tuple[str, ...] = ("tool", "flange")
"""Frames an IK or FK request may name: the spoon tip (default) or the flange."""

IK_SEED_NAMES: tuple[str, ...] = ("home", "plate", "mouth")
"""The named seeds of the IK service's [ik.seeds] (paper §2.3 semantic seeding) a request may name."""

IK_MAX_PATH_POSES = 1000
"""Most poses one IK request may carry (a 1 m path at the paper's 1 cm max_step is 100)."""

IK_MAX_TIMEOUT_MS = 10_000.0
"""Largest timeout_ms a request may ask for."""

IK_QUATERNION_NORM_TOLERANCE = 1e-3
"""A quaternion is accepted when its norm is within this of 1 (it is then normalised)."""

_RPY_DOC = "target roll, pitch, yaw, R = Rz(yaw)·Ry(pitch)·Rx(roll) (or give quaternion)"
_QUAT_DOC = "target orientation, unit quaternion (w, x, y, z) (or give rpy)"


def _check_orientation(msg: Message, rpy: tuple[float, ...] | None, quat: tuple[float, ...] | None) -> None:
    """Exactly one of rpy / quaternion, and a quaternion of unit norm."""
    if (rpy is None) == (quat is None):
        got = "both" if rpy is not None else "neither"
        raise ValidationError(msg.TYPE, "rpy|quaternion", "exactly one of rpy or quaternion", got)
    if quat is not None:
        norm = math.sqrt(sum(x * x for x in quat))
        if abs(norm - 1.0) > IK_QUATERNION_NORM_TOLERANCE:
            expected = f"a unit quaternion (w, x, y, z), norm 1 ± {IK_QUATERNION_NORM_TOLERANCE:g}"
            raise ValidationError(msg.TYPE, "quaternion", expected, f"norm {norm:.6g}")


def _check_positions(msg: Message, ok: bool, positions: tuple[float, ...] | None) -> None:
    """Joint positions exactly when ok: a failed solve carries no configuration to misuse."""
    if ok and positions is None:
        raise ValidationError(msg.TYPE, "positions", "joint positions when ok is true", None)
    if not ok and positions is not None:
        raise ValidationError(msg.TYPE, "positions", "no positions when ok is false", positions)


def _f_msgs_optional(doc: str, item: str, *, max_len: int) -> Any:
    """A tuple of nested messages that may be left out (empty)."""
    return field(default=(), metadata=_meta("msgs", doc, item=item, min_len=0, max_len=max_len))


@message
class IkPose(Message):
    """One target pose of a Cartesian path: position and one orientation form."""

    TYPE: ClassVar[str] = "IkPose"

    position: tuple[float, ...] = f_floats("target position of the frame in the robot base frame", unit="m", length=3)
    rpy: tuple[float, ...] | None = f_floats(_RPY_DOC, unit="rad", length=3, optional=True)
    quaternion: tuple[float, ...] | None = f_floats(_QUAT_DOC, length=4, optional=True)

    def check(self) -> None:
        _check_orientation(self, self.rpy, self.quaternion)


@message
class IkRequest(Message):
    """A query on ik/query: one pose (position + rpy | quaternion) or a Cartesian path.

    Give either ``position`` with one orientation, or ``path`` (solved in order,
    each pose seeded by the previous solution). Seed: ``seed`` (explicit),
    ``seed_name`` (from the service's [ik.seeds] config), or neither (the latest
    robot/joint_states; the configured default seed until one has arrived).
    """

    TYPE: ClassVar[str] = "IkRequest"

    position: tuple[float, ...] | None = f_floats(
        "single pose: target position of the frame in the robot base frame",
        unit="m",
        length=3,
        optional=True,
    )
    rpy: tuple[float, ...] | None = f_floats("single pose: " + _RPY_DOC, unit="rad", length=3, optional=True)
    quaternion: tuple[float, ...] | None = f_floats("single pose: " + _QUAT_DOC, length=4, optional=True)
    path: tuple[IkPose, ...] = _f_msgs_optional(
        "instead of position: poses solved in order, each seeded by the previous solution",
        "IkPose",
        max_len=IK_MAX_PATH_POSES,
    )
    frame: str = f_str("frame the poses are for: tool (spoon tip) or flange", choices=IK_FRAMES, default="tool")
    seed: tuple[float, ...] | None = f_floats(
        "explicit seed joint positions, within the joint limits",
        unit="rad",
        length=N_JOINTS,
        optional=True,
    )
    seed_name: str = f_str(
        f"named seed from the service's [ik.seeds] ({', '.join(IK_SEED_NAMES)}); '' for none",
        max_len=64,
        default="",
    )
    timeout_ms: float = f_float(
        "solve budget for the whole request; 0: the service's [ik] timeout_ms "
        f"(paper §2.3: 2 s); at most {IK_MAX_TIMEOUT_MS:g}",
        unit="ms",
        minimum=0.0,
        maximum=IK_MAX_TIMEOUT_MS,
        default=0.0,
    )

    def check(self) -> None:
        if (self.position is None) == (not self.path):
            got = "both" if self.path else "neither"
            raise ValidationError(self.TYPE, "position|path", "a single pose (position) or a non-empty path", got)
        if self.position is not None:
            _check_orientation(self, self.rpy, self.quaternion)
        elif self.rpy is not None or self.quaternion is not None:
            raise ValidationError(self.TYPE, "rpy|quaternion", "no top-level orientation with a path", "one")
        if self.seed is not None and self.seed_name:
            raise ValidationError(self.TYPE, "seed|seed_name", "at most one of the two", "both")

    def poses(self) -> tuple[IkPose, ...]:
        """The target poses, in order (one for a single-pose request)."""
        if self.position is None:
            return self.path
        return (IkPose(position=self.position, rpy=self.rpy, quaternion=self.quaternion),)


@message
class IkResult(Message):
    """The outcome for one pose of an IkRequest."""

    TYPE: ClassVar[str] = "IkResult"

    ok: bool = f_bool("a solution within tolerance was found")
    positions: tuple[float, ...] | None = f_floats(
        "joint solution, within the joint limits (absent when ok is false)",
        unit="rad",
        length=N_JOINTS,
        optional=True,
    )
    position_error_m: float = f_float(
        "distance from the solution's frame to the target (best attempt's when ok is false)",
        unit="m",
        minimum=0.0,
    )
    orientation_error_rad: float = f_float(
        "rotation angle from the solution's frame to the target (best attempt's if not ok)",
        unit="rad",
        minimum=0.0,
    )
    iterations: int = f_int("solver iterations spent on this pose, all attempts")
    attempts: int = f_int("solver starts (1 + restarts) spent on this pose")
    joint_step_rad: float = f_float(
        "largest joint change from the previous solution (the seed for pose 0); 0 if not ok",
        unit="rad",
        minimum=0.0,
    )
    message: str = f_str("why it failed, or '' on success", max_len=1024)

    def check(self) -> None:
        _check_positions(self, self.ok, self.positions)


@message
class IkReply(Message):
    """The answer on ik/query; ok is false (with a reason) when any pose has no solution.

    For a single pose the top-level fields are that pose's result; for a path
    they summarise it (positions of the last pose, worst errors, summed
    iterations) and ``results`` holds every pose's outcome.
    """

    TYPE: ClassVar[str] = "IkReply"

    ok: bool = f_bool("every pose was solved within tolerance")
    positions: tuple[float, ...] | None = f_floats(
        "joint solution of the (last) pose, within the joint limits (absent when ok is false)",
        unit="rad",
        length=N_JOINTS,
        optional=True,
    )
    position_error_m: float = f_float("largest position error over the poses", unit="m", minimum=0.0)
    orientation_error_rad: float = f_float("largest orientation error over the poses", unit="rad", minimum=0.0)
    iterations: int = f_int("solver iterations, all poses and attempts")
    seed_used: str = f_str(
        "the seed: explicit, named:<name>, joint_states, or default:<name> (no joint_states yet)",
        max_len=128,
    )
    message: str = f_str("why it failed, or a one-line summary on success", max_len=2048)
    results: tuple[IkResult, ...] = _f_msgs_optional(
        "one result per pose, in order (one for a single pose)",
        "IkResult",
        max_len=IK_MAX_PATH_POSES,
    )
    max_joint_step_rad: float = f_float(
        "largest joint change between consecutive solutions of a path (0 for one pose)",
        unit="rad",
        minimum=0.0,
        default=0.0,
    )
    max_joint_step_index: int = f_int(
        "index i of the pose whose solution differs most from pose i-1's (0 if none)", default=0
    )
    solve_time_s: float = f_float("time the service spent solving", unit="s", minimum=0.0, default=0.0)

    def check(self) -> None:
        _check_positions(self, self.ok, self.positions)


@message
class FkRequest(Message):
    """A query on ik/fk: the pose of a frame at given joint positions."""

    TYPE: ClassVar[str] = "FkRequest"

    positions: tuple[float, ...] = f_floats("joint positions", unit="rad", length=N_JOINTS)
    frame: str = f_str("frame to report: tool (spoon tip) or flange", choices=IK_FRAMES, default="tool")


@message
class FkReply(Message):
    """The answer on ik/fk: the frame's pose in the robot base frame."""

    TYPE: ClassVar[str] = "FkReply"

    frame: str = f_str("frame reported", choices=IK_FRAMES)
    position: tuple[float, ...] = f_floats("frame origin in the robot base frame", unit="m", length=3)
    quaternion: tuple[float, ...] = f_floats("frame orientation (w, x, y, z), w >= 0", length=4)
    rpy: tuple[float, ...] = f_floats("frame roll, pitch, yaw, R = Rz(yaw)·Ry(pitch)·Rx(roll)", unit="rad", length=3)
    within_limits: bool = f_bool("the joint positions are inside the model's joint limits")


@message
class IkStatus(Message):
    """The IK service's counters on ik/status, since it started: every second and after every ik/query.

    ``calls`` = ``successes`` + ``failures``; a failure is a reply with no
    solution or a rejected query (``rejected`` of them: malformed or an internal error).
    """

    TYPE: ClassVar[str] = "IkStatus"

    stamp_ns: int = f_int("sim time of the latest joint state the service saw (0 before any)", unit="ns")
    seq: int = f_int("status counter")
    calls: int = f_int("ik/query requests answered")
    successes: int = f_int("requests answered with a solution for every pose")
    failures: int = f_int("requests answered without one: no solution, or rejected")
    rejected: int = f_int("of the failures, queries answered with reply_err (malformed, internal error)")
    poses: int = f_int("poses in the requests, a path counting each of its poses")
    fk_calls: int = f_int("ik/fk requests answered")
    mean_solve_ms: float = f_float("mean solve time of the answered ik/query requests", unit="ms", minimum=0.0)
    max_solve_ms: float = f_float("longest solve time of one ik/query request", unit="ms", minimum=0.0)
    last_error: str = f_str("why the latest failure failed ('' if none yet)", max_len=1024)

    def check(self) -> None:
        if self.successes + self.failures != self.calls:
            raise ValidationError(self.TYPE, "calls", "successes + failures", self.calls)
        if self.rejected > self.failures:
            raise ValidationError(self.TYPE, "rejected", f"at most failures ({self.failures})", self.rejected)
