"""The IK messages: round trips and the validation that keeps bad requests out of the solver."""

from __future__ import annotations

import math

import msgpack
import pytest

from common.errors import ValidationError
from common.messages import (
    IK_MAX_PATH_POSES,
    FkReply,
    FkRequest,
    IkPose,
    IkReply,
    IkRequest,
    IkResult,
    decode_any,
)

POSE = {"position": [0.5, 0.0, 0.3], "rpy": [0.0, 0.0, 0.0]}
Q = [0.1, -1.2, 1.3, -1.4, -1.5, 0.2]


def _examples() -> list[object]:
    result = IkResult(
        ok=True,
        positions=tuple(Q),
        position_error_m=1e-6,
        orientation_error_rad=2e-6,
        iterations=5,
        attempts=1,
        joint_step_rad=0.01,
        message="",
    )
    failed = IkResult(
        ok=False,
        positions=None,
        position_error_m=1.2,
        orientation_error_rad=0.0,
        iterations=0,
        attempts=0,
        joint_step_rad=0.0,
        message="unreachable",
    )
    return [
        IkPose(position=(0.4, 0.1, 0.2), quaternion=(1.0, 0.0, 0.0, 0.0)),
        IkRequest(**POSE),
        IkRequest(position=(0.4, 0.1, 0.2), quaternion=(0.0, 1.0, 0.0, 0.0), frame="flange", seed=Q),
        IkRequest(
            path=[POSE, {"position": [0.5, 0.1, 0.3], "quaternion": [1, 0, 0, 0]}], seed_name="plate", timeout_ms=50.0
        ),
        result,
        IkReply(
            ok=True,
            positions=tuple(Q),
            position_error_m=1e-6,
            orientation_error_rad=2e-6,
            iterations=5,
            seed_used="explicit",
            message="solved 1 pose(s)",
            results=(result,),
            solve_time_s=1e-4,
        ),
        IkReply(
            ok=False,
            positions=None,
            position_error_m=1.2,
            orientation_error_rad=0.0,
            iterations=0,
            seed_used="default:home (no robot/joint_states yet)",
            message="unreachable",
            results=(failed,),
        ),
        FkRequest(positions=Q),
        FkReply(
            frame="tool",
            position=(0.1, 0.2, 0.3),
            quaternion=(1.0, 0.0, 0.0, 0.0),
            rpy=(0.0, 0.0, 0.0),
            within_limits=True,
        ),
    ]


@pytest.mark.parametrize("msg", _examples(), ids=lambda m: type(m).__name__)
def test_round_trip(msg: object) -> None:
    """Every IK message decodes to an equal message from its own encoding."""
    assert decode_any(msg.encode()) == msg  # type: ignore[attr-defined]


def test_single_pose_is_one_pose_of_poses() -> None:
    """A single-pose request yields its one pose; a path request its poses in order."""
    single = IkRequest(**POSE)
    assert single.poses() == (IkPose(**POSE),)
    path = IkRequest(path=[POSE, POSE])
    assert len(path.poses()) == 2


@pytest.mark.parametrize(
    ("fields", "error"),
    [
        (
            {"position": [0.5, 0, 0.3]},
            "IkRequest.rpy|quaternion: expected exactly one of rpy or quaternion, got 'neither'",
        ),
        (
            {**POSE, "quaternion": [1, 0, 0, 0]},
            "IkRequest.rpy|quaternion: expected exactly one of rpy or quaternion, got 'both'",
        ),
        (
            {"position": [math.nan, 0, 0.3], "rpy": [0, 0, 0]},
            "IkRequest.position[0]: expected a finite number, got nan",
        ),
        ({"position": [0.5, 0, 0.3], "rpy": [0, math.inf, 0]}, "IkRequest.rpy[1]: expected a finite number, got inf"),
        ({"position": [0.5, 0, 0.3], "quaternion": [1, 1, 0, 0]}, "IkRequest.quaternion: expected a unit quaternion"),
        ({"position": [0.5, 0, 0.3, 1.0], "rpy": [0, 0, 0]}, "IkRequest.position: expected 3 numbers"),
        ({**POSE, "frame": "elbow"}, "IkRequest.frame: expected one of ['tool', 'flange'], got 'elbow'"),
        ({**POSE, "seed": [0.0] * 5}, "IkRequest.seed: expected 6 numbers"),
        ({**POSE, "seed": Q, "seed_name": "plate"}, "IkRequest.seed|seed_name: expected at most one of the two"),
        ({**POSE, "timeout_ms": -1.0}, "IkRequest.timeout_ms: expected a number >= 0.0"),
        ({**POSE, "timeout_ms": 60_000.0}, "IkRequest.timeout_ms: expected a number <= 10000.0"),
        ({}, "IkRequest.position|path: expected a single pose (position) or a non-empty path, got 'neither'"),
        (
            {**POSE, "path": [POSE]},
            "IkRequest.position|path: expected a single pose (position) or a non-empty path, got 'both'",
        ),
        ({"path": [POSE], "rpy": [0, 0, 0]}, "IkRequest.rpy|quaternion: expected no top-level orientation with a path"),
        ({"path": [{"position": [0.5, 0, 0.3]}]}, "IkRequest.path[0].rpy|quaternion: expected exactly one of rpy"),
        (
            {"path": [{"position": [0.5, 0, math.nan], "rpy": [0, 0, 0]}]},
            "IkRequest.path[0].position[2]: expected a finite number",
        ),
        ({"path": [POSE] * (IK_MAX_PATH_POSES + 1)}, f"IkRequest.path: expected 0 to {IK_MAX_PATH_POSES} items"),
        ({**POSE, "speed": 1.0}, "IkRequest.speed: expected one of the fields"),
    ],
)
def test_request_validation(fields: dict[str, object], error: str) -> None:
    """A malformed request is refused at construction with a message naming the field."""
    with pytest.raises(ValidationError) as exc:
        IkRequest.from_dict(fields)
    assert str(exc.value).startswith(error)


def test_nan_on_the_wire_is_refused() -> None:
    """A NaN in a msgpack payload is refused by decoding (msgpack itself carries NaN)."""
    raw = msgpack.packb({"type": "IkRequest", "v": 1, "data": {"position": [math.nan, 0, 0], "rpy": [0, 0, 0]}})
    with pytest.raises(ValidationError, match=r"IkRequest.position\[0\]: expected a finite number"):
        IkRequest.decode(raw)


def test_reply_positions_only_when_ok() -> None:
    """A failed reply carries no joint positions, a successful one must."""
    common = {"position_error_m": 0.0, "orientation_error_rad": 0.0, "iterations": 0, "seed_used": "x", "message": ""}
    with pytest.raises(ValidationError, match="IkReply.positions: expected no positions when ok is false"):
        IkReply(ok=False, positions=tuple(Q), **common)  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="IkReply.positions: expected joint positions when ok is true"):
        IkReply(ok=True, positions=None, **common)  # type: ignore[arg-type]


def test_fk_request_validation() -> None:
    """An FK request needs six finite joint positions and a known frame."""
    with pytest.raises(ValidationError, match=r"FkRequest.positions: expected 6 numbers"):
        FkRequest(positions=[0.0] * 7)
    with pytest.raises(ValidationError, match=r"FkRequest.frame: expected one of"):
        FkRequest(positions=Q, frame="base")
