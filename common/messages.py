"""The message contract: every payload on the bus is one of the classes below.

Each class is a frozen, slotted, keyword-only dataclass whose fields carry their
kind, length and unit in ``dataclasses.field`` metadata. One generic validator
reads that metadata at construction, so a message that exists is a valid one.
On the wire a message is a msgpack map ``{"type": NAME, "v": VERSION, "data":
{...}}``; a reader refuses a type or version it does not know.

Units: positions in rad (joints) or m (Cartesian), velocities in rad/s or m/s,
efforts in N·m, forces in N, stamps in integer nanoseconds of *sim time*
(like ROS ``use_sim_time``), durations in seconds (float).

The same metadata yields the JSON schema the recorder stores for Foxglove and
the field tables of ``docs/interfaces.md`` (``python -m common.messages``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar, dataclass_transform

import msgpack
import numpy as np

from common.errors import DecodeError, ValidationError

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
"""The UR5e's six joints, in the order every message uses."""

N_JOINTS = len(JOINT_NAMES)

T = TypeVar("T", bound="Message")


# --------------------------------------------------------------------------- field kinds


def _meta(kind: str, doc: str, unit: str = "", **extra: Any) -> dict[str, Any]:
    return {"kind": kind, "doc": doc, "unit": unit, **extra}


def f_int(doc: str, *, unit: str = "", minimum: int | None = 0, default: Any = dataclasses.MISSING) -> Any:
    """An integer field (bools refused), ``minimum`` inclusive."""
    return field(default=default, metadata=_meta("int", doc, unit, minimum=minimum))


def f_float(
    doc: str,
    *,
    unit: str = "",
    minimum: float | None = None,
    maximum: float | None = None,
    optional: bool = False,
    default: Any = dataclasses.MISSING,
) -> Any:
    """A finite float field; ``optional`` allows None."""
    if optional and default is dataclasses.MISSING:
        default = None
    return field(
        default=default, metadata=_meta("float", doc, unit, minimum=minimum, maximum=maximum, optional=optional)
    )


def f_str(
    doc: str,
    *,
    choices: tuple[str, ...] | None = None,
    max_len: int = 256,
    default: Any = dataclasses.MISSING,
) -> Any:
    """A string field, optionally one of ``choices``."""
    return field(default=default, metadata=_meta("str", doc, choices=choices, max_len=max_len))


def f_bool(doc: str, *, default: Any = dataclasses.MISSING) -> Any:
    return field(default=default, metadata=_meta("bool", doc))


def f_floats(
    doc: str,
    *,
    unit: str = "",
    length: int | None = None,
    max_len: int = 4096,
    optional: bool = False,
    default: Any = dataclasses.MISSING,
) -> Any:
    """A tuple of finite floats; ``length`` fixes its size. ``optional`` allows None."""
    if optional and default is dataclasses.MISSING:
        default = None
    return field(
        default=default,
        metadata=_meta("floats", doc, unit, length=length, max_len=max_len, optional=optional),
    )


def f_strs(doc: str, *, length: int | None = None, default: Any = dataclasses.MISSING) -> Any:
    return field(default=default, metadata=_meta("strs", doc, length=length))


def f_msgs(doc: str, item: str, *, min_len: int = 0, max_len: int = 100_000) -> Any:
    """A tuple of nested messages of class name ``item``."""
    return field(metadata=_meta("msgs", doc, item=item, min_len=min_len, max_len=max_len))


# --------------------------------------------------------------------------- base class

_REGISTRY: dict[str, type[Message]] = {}


def _finite(cls_name: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValidationError(cls_name, name, "a number", value)
    v = float(value)
    if not math.isfinite(v):
        raise ValidationError(cls_name, name, "a finite number", value)
    return v


def _check_field(cls_name: str, f: dataclasses.Field[Any], value: Any) -> Any:  # noqa: C901
    """Validate and normalise one field value; returns the value to store."""
    md = f.metadata
    kind = md["kind"]
    name = f.name
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValidationError(cls_name, name, "an integer", value)
        v = int(value)
        if md["minimum"] is not None and v < md["minimum"]:
            raise ValidationError(cls_name, name, f"an integer >= {md['minimum']}", value)
        return v
    if kind == "float":
        if value is None and md.get("optional"):
            return None
        x = _finite(cls_name, name, value)
        if md["minimum"] is not None and x < md["minimum"]:
            raise ValidationError(cls_name, name, f"a number >= {md['minimum']}", value)
        if md["maximum"] is not None and x > md["maximum"]:
            raise ValidationError(cls_name, name, f"a number <= {md['maximum']}", value)
        return x
    if kind == "str":
        if not isinstance(value, str):
            raise ValidationError(cls_name, name, "a string", value)
        if len(value) > md["max_len"]:
            raise ValidationError(cls_name, name, f"at most {md['max_len']} characters", value)
        if md["choices"] is not None and value not in md["choices"]:
            raise ValidationError(cls_name, name, f"one of {list(md['choices'])}", value)
        return value
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ValidationError(cls_name, name, "true or false", value)
        return bool(value)
    if kind == "floats":
        if value is None:
            if md["optional"]:
                return None
            raise ValidationError(cls_name, name, "a list of numbers", value)
        if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
            raise ValidationError(cls_name, name, "a list of numbers", value)
        n = len(value)
        if md["length"] is not None and n != md["length"]:
            raise ValidationError(cls_name, name, f"{md['length']} numbers", value)
        if n > md["max_len"]:
            raise ValidationError(cls_name, name, f"at most {md['max_len']} numbers", value)
        vals = tuple(value)
        if set(map(type, vals)) <= {float} and math.isfinite(sum(vals)):
            return vals  # fast path (every joint state): plain finite floats; anything else is checked one by one
        return tuple(_finite(cls_name, f"{name}[{i}]", x) for i, x in enumerate(vals))
    if kind == "strs":
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            raise ValidationError(cls_name, name, "a list of strings", value)
        if md["length"] is not None and len(value) != md["length"]:
            raise ValidationError(cls_name, name, f"{md['length']} strings", value)
        for i, s in enumerate(value):
            if not isinstance(s, str):
                raise ValidationError(cls_name, f"{name}[{i}]", "a string", s)
        return tuple(value)
    if kind == "msgs":
        item_cls = _REGISTRY[md["item"]]
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
            raise ValidationError(cls_name, name, f"a list of {md['item']}", value)
        if not md["min_len"] <= len(value) <= md["max_len"]:
            raise ValidationError(cls_name, name, f"{md['min_len']} to {md['max_len']} items", f"{len(value)} items")
        out = []
        for i, item in enumerate(value):
            if isinstance(item, Mapping):
                try:
                    item = item_cls.from_dict(item)
                except ValidationError as exc:
                    raise ValidationError(cls_name, f"{name}[{i}].{exc.field}", exc.expected, exc.received) from exc
            if not isinstance(item, item_cls):
                raise ValidationError(cls_name, f"{name}[{i}]", md["item"], item)
            out.append(item)
        return tuple(out)
    raise AssertionError(f"unknown field kind {kind}")  # a programming error, not bad input


class Message:
    """Base of every message class. Subclasses are registered by ``TYPE``."""

    TYPE: ClassVar[str]
    VERSION: ClassVar[int] = 1
    DOC: ClassVar[str] = ""

    __slots__ = ()

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            object.__setattr__(self, f.name, _check_field(self.TYPE, f, value))
        self.check()

    def check(self) -> None:
        """Cross-field checks; subclasses override and raise ValidationError."""

    # -- dict / wire forms

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of builtins (lists, not tuples): the JSON and msgpack body."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if f.metadata["kind"] == "msgs":
                out[f.name] = [item.to_dict() for item in v]
            elif isinstance(v, tuple):
                out[f.name] = list(v)
            else:
                out[f.name] = v
        return out

    @classmethod
    def from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
        if not isinstance(data, Mapping):
            raise ValidationError(cls.TYPE, "<body>", "a map of fields", data)
        known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = [k for k in data if k not in known]
        if unknown:
            raise ValidationError(cls.TYPE, str(unknown[0]), f"one of the fields {sorted(known)}", data[unknown[0]])
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if required and f.name not in data:
                raise ValidationError(cls.TYPE, f.name, "a value (field is required)", None)
        return cls(**data)

    def encode(self) -> bytes:
        """msgpack bytes of the envelope."""
        return msgpack.packb({"type": self.TYPE, "v": self.VERSION, "data": self.to_dict()}, use_bin_type=True)

    @classmethod
    def decode(cls: type[T], payload: bytes | bytearray | memoryview) -> T:
        """Decode an envelope that must hold this class; raises DecodeError or ValidationError."""
        msg = decode_any(payload)
        if not isinstance(msg, cls):
            raise DecodeError(f"expected a {cls.TYPE} message, got {msg.TYPE}")
        return msg

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """JSON schema of the dict form (what the recorder writes for Foxglove)."""
        props: dict[str, Any] = {}
        required = []
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            props[f.name] = _field_schema(f)
            if f.default is dataclasses.MISSING:
                required.append(f.name)
        return {
            "title": cls.TYPE,
            "description": cls.DOC or (cls.__doc__ or "").strip().split("\n")[0],
            "type": "object",
            "properties": props,
            "required": required,
        }


def _field_schema(f: dataclasses.Field[Any]) -> dict[str, Any]:
    md = f.metadata
    desc = md["doc"] + (f" [{md['unit']}]" if md["unit"] else "")
    kind = md["kind"]
    if kind == "int":
        return {"type": "integer", "description": desc}
    if kind == "float":
        return {"type": ["number", "null"] if md.get("optional") else "number", "description": desc}
    if kind == "str":
        s: dict[str, Any] = {"type": "string", "description": desc}
        if md["choices"]:
            s["enum"] = list(md["choices"])
        return s
    if kind == "bool":
        return {"type": "boolean", "description": desc}
    if kind == "floats":
        s = {"type": "array", "items": {"type": "number"}, "description": desc}
        if md["optional"]:
            s["type"] = ["array", "null"]
        return s
    if kind == "strs":
        return {"type": "array", "items": {"type": "string"}, "description": desc}
    if kind == "msgs":
        item = _REGISTRY[md["item"]].json_schema()
        return {"type": "array", "items": item, "description": desc}
    raise AssertionError(kind)


MAX_PAYLOAD_BYTES = 4 * 2**20
"""Largest payload a reader unpacks (4 MiB). A recorded feeding cycle's largest message is 7 kB and a 1000-pose
IK path about 100 kB; unpacking 10 MB of numbers held a reader's thread (and the GIL) for 55 ms."""


def decode_any(payload: bytes | bytearray | memoryview) -> Message:
    """Decode any registered message from its envelope; a payload over MAX_PAYLOAD_BYTES is refused unread."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise DecodeError(
            f"payload of {len(payload)} bytes is over the {MAX_PAYLOAD_BYTES} bytes any message of the contract "
            "takes: not unpacked"
        )
    try:
        env = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise DecodeError(f"payload is not msgpack: {exc}") from exc
    if not isinstance(env, dict) or set(env) != {"type", "v", "data"}:
        raise DecodeError("payload is not an envelope {type, v, data}")
    cls = _REGISTRY.get(env["type"]) if isinstance(env["type"], str) else None
    if cls is None:
        raise DecodeError(f"unknown message type {env['type']!r}")
    if env["v"] != cls.VERSION:
        raise DecodeError(f"{cls.TYPE} version {env['v']!r} is not the supported {cls.VERSION}")
    return cls.from_dict(env["data"])


def message_types() -> dict[str, type[Message]]:
    """Every registered message class by type name."""
    return dict(_REGISTRY)


M = TypeVar("M", bound=type)


@dataclass_transform(frozen_default=True, kw_only_default=True, field_specifiers=(field,))
def message(cls: M) -> M:
    """Class decorator: a frozen, slotted, keyword-only dataclass, registered by TYPE."""
    out: Any = dataclass(frozen=True, slots=True, kw_only=True)(cls)
    _REGISTRY[out.TYPE] = out
    return out  # type: ignore[no-any-return]


# --------------------------------------------------------------------------- robot / sim


@message
class JointState(Message):
    """Measured joint state of the arm (sensor_msgs/JointState semantics)."""

    TYPE: ClassVar[str] = "JointState"

    stamp_ns: int = f_int("sim time of the measurement", unit="ns")
    seq: int = f_int("sequence number, +1 per message from one publisher")
    name: tuple[str, ...] = f_strs("joint names, in UR order", length=N_JOINTS)
    position: tuple[float, ...] = f_floats("joint positions", unit="rad", length=N_JOINTS)
    velocity: tuple[float, ...] = f_floats("joint velocities", unit="rad/s", length=N_JOINTS)
    effort: tuple[float, ...] = f_floats("joint torques applied by the actuators", unit="N·m", length=N_JOINTS)


@message
class TrajectoryPoint(Message):
    """One point of a joint trajectory (trajectory_msgs/JointTrajectoryPoint)."""

    TYPE: ClassVar[str] = "TrajectoryPoint"

    positions: tuple[float, ...] = f_floats("joint positions", unit="rad", length=N_JOINTS)
    velocities: tuple[float, ...] | None = f_floats(
        "joint velocities (optional; absent: derived by the interpolator)", unit="rad/s", length=N_JOINTS, optional=True
    )
    accelerations: tuple[float, ...] | None = f_floats(
        "joint accelerations (optional; given: quintic interpolation)", unit="rad/s²", length=N_JOINTS, optional=True
    )
    time_from_start: float = f_float("time of this point after the trajectory starts", unit="s", minimum=0.0)

    def check(self) -> None:
        if self.accelerations is not None and self.velocities is None:
            raise ValidationError(self.TYPE, "velocities", "velocities when accelerations are given", None)


PHASES: tuple[str, ...] = ("none", "transport", "approach", "contact", "retract", "hold")
"""Task phases of the paper's Table 1, plus ``none`` (unspecified) and ``hold``."""


@message
class JointTrajectory(Message):
    """A joint trajectory to execute (trajectory_msgs/JointTrajectory).

    A new trajectory replaces the active one from the current state. One point
    with zero velocity at the current position is a hold (the paper's ``stop()``).
    """

    TYPE: ClassVar[str] = "JointTrajectory"

    id: str = f_str("sender's id for this trajectory; echoed in sim/status", max_len=128)
    source: str = f_str("who sent it (planner, safety, test, ...)", max_len=64)
    phase: str = f_str("task phase the motion belongs to", choices=PHASES)
    waypoint: str = f_str("name of the waypoint this segment goes to", max_len=64, default="")
    stamp_ns: int = f_int("sender's sim time when sent (0 if unknown)", unit="ns", default=0)
    start_ns: int = f_int(
        "sim time its first point (time_from_start 0) applies at: it takes over then, from that state, "
        "checked against the commanded one (0: on arrival, from the current state)",
        unit="ns",
        default=0,
    )
    joint_names: tuple[str, ...] = f_strs("joint order of the points", length=N_JOINTS)
    points: tuple[TrajectoryPoint, ...] = f_msgs("points, strictly increasing in time", "TrajectoryPoint", min_len=1)

    def check(self) -> None:
        last = -1.0
        for i, p in enumerate(self.points):
            if p.time_from_start <= last and not (i == 0 and p.time_from_start == 0.0):
                raise ValidationError(
                    self.TYPE, f"points[{i}].time_from_start", f"strictly more than {last}", p.time_from_start
                )
            last = p.time_from_start

    @property
    def is_hold(self) -> bool:
        """One point, zero velocity: the paper's stop()."""
        if len(self.points) != 1:
            return False
        v = self.points[0].velocities
        return v is not None and all(x == 0.0 for x in v)


@message
class Contacts(Message):
    """Ground-truth contact forces between the robot (arm, spoon) and the scene.

    Totals are the norm of the summed world-frame contact force vectors of each
    group; ``max_n`` is the largest single contact force magnitude.
    """

    TYPE: ClassVar[str] = "Contacts"

    stamp_ns: int = f_int("sim time", unit="ns")
    seq: int = f_int("sequence number")
    person_n: float = f_float("total force on the person (head, torso, arms)", unit="N", minimum=0.0)
    head_n: float = f_float("total force on the head and neck (face, skull, neck)", unit="N", minimum=0.0)
    torso_n: float = f_float("total force on the torso (chest)", unit="N", minimum=0.0)
    arms_n: float = f_float("total force on the arms and hands", unit="N", minimum=0.0)
    table_n: float = f_float("total force on the table and plate", unit="N", minimum=0.0)
    other_n: float = f_float("total force on anything else (chair, floor, pedestal)", unit="N", minimum=0.0)
    max_n: float = f_float("largest single contact force", unit="N", minimum=0.0)
    max_robot_body: str = f_str("robot body of the largest contact ('' if none)")
    max_scene_body: str = f_str("scene body of the largest contact ('' if none)")
    count: int = f_int("number of robot–scene contacts")
    region_names: tuple[str, ...] = f_strs(
        "the person's ISO/TS 15066 body regions (common/body.py), in order (absent: not reported)", default=()
    )
    region_n: tuple[float, ...] = f_floats(
        "total force on each body region, in the order of region_names", unit="N", default=()
    )

    def check(self) -> None:
        if len(self.region_n) != len(self.region_names):
            raise ValidationError(
                self.TYPE, "region_n", f"{len(self.region_names)} numbers (one per region_names)", self.region_n
            )
        if any(f < 0.0 for f in self.region_n):
            raise ValidationError(self.TYPE, "region_n", "forces >= 0", self.region_n)

    def region(self, name: str) -> float:
        """Force on body region ``name``, N (0 if not reported)."""
        return self.region_n[self.region_names.index(name)] if name in self.region_names else 0.0


SIM_STATES: tuple[str, ...] = ("idle", "executing", "holding", "rejected")


@message
class SimStatus(Message):
    """State of the sim and of its trajectory execution."""

    TYPE: ClassVar[str] = "SimStatus"

    stamp_ns: int = f_int("sim time", unit="ns")
    real_time_factor: float = f_float("sim seconds per wall second over the last second", minimum=0.0)
    speed: float = f_float("requested real-time factor; 0 means as fast as possible", minimum=0.0)
    state: str = f_str("execution state", choices=SIM_STATES)
    trajectory_id: str = f_str("id of the active (or last) trajectory", max_len=128)
    phase: str = f_str("phase of the active trajectory", choices=PHASES)
    waypoint: str = f_str("waypoint of the active trajectory", max_len=64)
    progress: float = f_float("fraction of the active trajectory's duration elapsed", minimum=0.0, maximum=1.0)
    reason: str = f_str("why the last trajectory was rejected or the arm holds ('' if none)", max_len=1024)
    started_ns: int = f_int(
        "sim time at which the active trajectory or hold began (0: not reported): a mirror that missed the "
        "status of the change still starts the plan at the right time",
        unit="ns",
        default=0,
    )
    verdict_age_ms: float | None = f_float(
        "the oldest verdict of the trusted safety monitor that reached the gate since the previous sim/status: "
        "sim time at its arrival minus that of the joint state it judged (None: none arrived)",
        unit="ms",
        minimum=0.0,
        optional=True,
        default=None,
    )


ERROR_KEY_MAX, ERROR_REASON_MAX = 512, 2048  # characters


@message
class ErrorReport(Message):
    """An input a service rejected: what came, on which key, and why."""

    TYPE: ClassVar[str] = "ErrorReport"

    stamp_ns: int = f_int("sim time when rejected (0 if the service has none)", unit="ns")
    service: str = f_str("service that rejected it", max_len=64)
    key: str = f_str("key expression the input came on", max_len=ERROR_KEY_MAX)
    reason: str = f_str("what was wrong, and what to do", max_len=ERROR_REASON_MAX)
    received_bytes: int = f_int("payload size", unit="B")

    @classmethod
    def about(cls, *, service: str, key: str, reason: str, received_bytes: int, stamp_ns: int = 0) -> ErrorReport:
        """A report whose key and reason are cut to the field limits, so reporting bad input never fails."""
        return cls(
            stamp_ns=stamp_ns,
            service=service,
            key=key[:ERROR_KEY_MAX],
            reason=reason[:ERROR_REASON_MAX],
            received_bytes=received_bytes,
        )


# --------------------------------------------------------------------------- ---- ik
# Requests and replies of the IK service (services/ik) on ik/query and ik/fk.
# Poses are in the robot base frame; orientation is roll/pitch/yaw (the paper's
# config form, ROS convention R = Rz(yaw)·Ry(pitch)·Rx(roll)) or a unit
# quaternion (w, x, y, z), exactly one of the two.

IK_FRAMES: tuple[str, ...] = ("tool", "flange")
"""Frames an IK or FK request may name: the spoon tip (default) or the flange."""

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
        "named seed from the service's [ik.seeds] (home, plate, mouth); '' for none",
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


# --------------------------------------------------------------------------- safety (shared)

SAFETY_STATES: tuple[str, ...] = ("ok", "tripped", "fault")


@message
class SafetyStatus(Message):
    """The safety monitor's verdict, published at >= 20 Hz as its heartbeat.

    ``tripped``: an estimator crossed its threshold and the monitor holds the arm
    (latched until reset); ``fault``: its inputs are missing or stale, so it holds
    the arm too. Only ``ok`` lets anything move.
    """

    TYPE: ClassVar[str] = "SafetyStatus"

    stamp_ns: int = f_int("sim time of the joint state the verdict is based on (0 before any)", unit="ns")
    seq: int = f_int("heartbeat counter")
    state: str = f_str("verdict", choices=SAFETY_STATES)
    estimator: str = f_str("estimator(s) that tripped, or the active set when ok", max_len=128)
    force_n: float = f_float("raw estimated contact force of the deciding estimator", unit="N", minimum=0.0)
    filtered_n: float = f_float("filtered estimate compared with the threshold", unit="N", minimum=0.0)
    threshold_n: float = f_float("threshold", unit="N", minimum=0.0)
    phase: str = f_str("task phase the gain was taken from", choices=PHASES)
    gain: float = f_float("phase gain applied to the stiffness (paper Table 1)", minimum=0.0)
    reason: str = f_str("why tripped or faulted ('' when ok)", max_len=1024)
    estimator_names: tuple[str, ...] = f_strs("every active estimator, in order (absent: not reported)", default=())
    estimator_filtered_n: tuple[float, ...] = f_floats(
        "each active estimator's filtered estimate, in the order of estimator_names", unit="N", default=()
    )
    instance: str = f_str(
        "the monitor instance that sent it: the last chunk of its liveliness token safety/alive/<instance> "
        "('': none; the sim follows only the instance whose token is alive)",
        max_len=64,
        default="",
    )
    resets: int = f_int(
        "resets this instance has granted: the sim's gate reopens after a block only as it grows", default=0
    )
    judged: int = f_int(
        "joint states this instance has judged since it started; the node judges the newest of those waiting, so "
        "below the rate they arrive at when it falls behind (bench/load.py compares it with the sim's sequence)",
        default=0,
    )

    def check(self) -> None:
        if len(self.estimator_filtered_n) != len(self.estimator_names):
            raise ValidationError(
                self.TYPE,
                "estimator_filtered_n",
                f"{len(self.estimator_names)} numbers (one per estimator_names)",
                self.estimator_filtered_n,
            )


# --------------------------------------------------------------------------- ---- safety
# The safety service's reset reply and the sim's head pose (issue #5, docs/safety.md).


@message
class SafetyResetReply(Message):
    """The answer on safety/reset: whether the latch was cleared, and why (not)."""

    TYPE: ClassVar[str] = "SafetyResetReply"

    ok: bool = f_bool("the monitor is ok after the request")
    state: str = f_str("state after the request", choices=SAFETY_STATES)
    reason: str = f_str("what was reset, or why it was refused", max_len=1024)


@message
class HeadPose(Message):
    """Ground truth of the person on sim/truth/head: the sim's exact head, mouth and hand, and the wrist flange.

    For judging only (tests, benches, the recorder, reports, the viewer) and for the
    perception stand-in, which turns it into what a camera pipeline would report
    (``PersonPercept`` on perception/person). The safety service and the planner never read it.
    """

    TYPE: ClassVar[str] = "HeadPose"

    stamp_ns: int = f_int("sim time", unit="ns")
    center: tuple[float, ...] = f_floats("head sphere centre in the robot base frame", unit="m", length=3)
    offset: tuple[float, ...] = f_floats("displacement of the head from its rest position", unit="m", length=3)
    hand_center: tuple[float, ...] | None = f_floats(
        "centre of the person's hand when it is placed and visible to a camera (absent: parked, or hidden by the "
        "scene: a blind contact)",
        unit="m",
        length=3,
        optional=True,
    )
    quaternion: tuple[float, ...] = f_floats(
        "head orientation (w, x, y, z) in the robot base frame", length=4, default=(1.0, 0.0, 0.0, 0.0)
    )
    mouth: tuple[float, ...] | None = f_floats(
        "mouth point (lips) in the robot base frame (absent: not reported)", unit="m", length=3, optional=True
    )
    facing: tuple[float, ...] | None = f_floats(
        "unit direction the mouth faces, in the robot base frame (absent: not reported)", length=3, optional=True
    )
    flange: tuple[float, ...] | None = f_floats(
        "tool flange position (the wrist camera's mount), robot base frame (absent: not reported)",
        unit="m",
        length=3,
        optional=True,
    )
    tool_axis: tuple[float, ...] | None = f_floats(
        "unit direction from the flange to the spoon tip (the wrist camera's viewing axis)", length=3, optional=True
    )

    def check(self) -> None:
        for name in ("quaternion", "facing", "tool_axis"):
            v = getattr(self, name)
            if v is not None and abs(math.sqrt(sum(x * x for x in v)) - 1.0) > 1e-3:
                raise ValidationError(self.TYPE, name, "a unit vector (norm 1 within 1e-3)", v)


PERCEPT_LOSSES: tuple[str, ...] = ("", "too_close", "no_face")
"""Why a frame has no face: '' (it has one), too_close (camera nearer than its minimum range), no_face."""


@message
class PersonPercept(Message):
    """The perceived person on perception/person: one camera frame's head, mouth and hand, noisy and late.

    ``stamp_ns`` is the frame's capture time (sim time of the image), earlier than its
    arrival by the pipeline's latency; a reader predicts to its own time. With
    ``face_visible`` false the head fields are absent and ``lost`` says why.
    """

    TYPE: ClassVar[str] = "PersonPercept"

    stamp_ns: int = f_int("sim time the frame was captured (not published)", unit="ns")
    seq: int = f_int("frame counter of the camera (dropped frames leave gaps)")
    face_visible: bool = f_bool("the face was found in this frame (head fields present)")
    lost: str = f_str("why the face is missing ('' when visible)", choices=PERCEPT_LOSSES, default="")
    confidence: float = f_float("detection confidence of the face (0 when lost)", minimum=0.0, maximum=1.0)
    head_center: tuple[float, ...] | None = f_floats(
        "head centre in the robot base frame", unit="m", length=3, optional=True
    )
    head_quaternion: tuple[float, ...] | None = f_floats(
        "head orientation (w, x, y, z) in the robot base frame", length=4, optional=True
    )
    mouth: tuple[float, ...] | None = f_floats("mouth point in the robot base frame", unit="m", length=3, optional=True)
    facing: tuple[float, ...] | None = f_floats(
        "unit direction the mouth faces, robot base frame", length=3, optional=True
    )
    hand_center: tuple[float, ...] | None = f_floats(
        "centre of the person's hand in the robot base frame (absent: not seen)", unit="m", length=3, optional=True
    )
    camera_distance: float = f_float("camera to mouth point distance in this frame", unit="m", minimum=0.0, default=0.0)
    released_ns: int = f_int(
        "sim time the frame was published (capture plus the pipeline's latency); 0: not said", unit="ns", default=0
    )

    def check(self) -> None:
        head = (self.head_center, self.head_quaternion, self.mouth, self.facing)
        if self.face_visible:
            for name, v in zip(("head_center", "head_quaternion", "mouth", "facing"), head, strict=True):
                if v is None:
                    raise ValidationError(self.TYPE, name, "a value when face_visible", v)
            if self.lost:
                raise ValidationError(self.TYPE, "lost", "'' when face_visible", self.lost)
        else:
            if any(v is not None for v in head):
                raise ValidationError(self.TYPE, "head_center", "no head fields when the face is lost", head)
            if not self.lost:
                raise ValidationError(self.TYPE, "lost", "a reason when the face is lost", self.lost)


HEAD_MOTIONS: tuple[str, ...] = ("still", "drift", "nod", "turn_away", "lean_in", "cough")
"""Scripted head motions the sim can play (services/sim/head_motion.py, issue 13)."""

HAND_SPEED = 0.3
"""m/s, the default speed of a raised hand's mount: a deliberate reach."""


@message
class SceneCommand(Message):
    """A command on sim/scene: move the person's head, place or park the obstacle hand (test scenarios)."""

    TYPE: ClassVar[str] = "SceneCommand"

    head_offset: tuple[float, ...] | None = f_floats(
        "head displacement from rest to move to (absent: unchanged)", unit="m", length=3, optional=True
    )
    head_speed: float = f_float("speed of the head towards head_offset", unit="m/s", minimum=0.001, default=0.06)
    head_yaw: float | None = f_float(
        "turn the head to this angle about z (0: facing the robot; absent: unchanged)", unit="rad", optional=True
    )
    head_yaw_speed: float = f_float("speed of the head's turn", unit="rad/s", minimum=0.001, default=1.0)
    hand_center: tuple[float, ...] | None = f_floats(
        "raise the person's right hand to here: its centre (absent: unchanged)", unit="m", length=3, optional=True
    )
    hand_speed: float = f_float(
        "speed of the raised hand's mount towards hand_center", unit="m/s", minimum=0.001, default=HAND_SPEED
    )
    park_hand: bool = f_bool("put the hand back on the lap", default=False)
    head_motion: str = f_str(
        "play a scripted head motion from now ('' none; a head_offset or head_yaw stops a playing one)",
        choices=("", *HEAD_MOTIONS),
        default="",
    )
    head_motion_seed: int = f_int("seed of the head motion's drawn parameters", default=0)
    hand_untracked: bool = f_bool(
        "the placed hand is hidden from the camera (perception misses it: a blind contact)", default=False
    )


# ---- end safety


# --------------------------------------------------------------------------- ---- planner
# The planner's state on planner/status and its control queryable planner/control
# (services/planner, docs/planner.md).

PLANNER_STATES: tuple[str, ...] = ("idle", "running", "paused", "returning", "done", "aborted")
"""Sequencer states: returning = going home slowly after an abort."""

PLANNER_COMMANDS: tuple[str, ...] = ("start", "pause", "resume", "abort", "status")
"""Commands on planner/control (status only asks for the current state)."""

PLANNER_MODES: tuple[str, ...] = ("", "ptp", "lin")
"""Motion modes: ptp (joint space, paper §2.4.1), lin (Cartesian line, §2.4.2); '' when none."""


@message
class PlannerStatus(Message):
    """The planner's sequencer state, published at its status rate and on every change."""

    TYPE: ClassVar[str] = "PlannerStatus"

    stamp_ns: int = f_int("sim time of the latest joint state the planner saw (0 before any)", unit="ns")
    state: str = f_str("sequencer state", choices=PLANNER_STATES)
    strategy: str = f_str("planning strategy: hybrid, joint or cartesian (paper §3.4)", max_len=16)
    cycle: int = f_int("feeding cycle under way, from 1 (0 before the first start)")
    cycles: int = f_int("cycles asked for by the last start")
    index: int = f_int("index of the waypoint under way in the task, from 0")
    waypoint: str = f_str("waypoint under way (or last reached)", max_len=64)
    phase: str = f_str("phase of that segment (paper Table 1)", choices=PHASES)
    mode: str = f_str("motion mode of that segment", choices=PLANNER_MODES)
    progress: float = f_float("fraction of the segment's duration elapsed (sim time)", minimum=0.0, maximum=1.0)
    reached: int = f_int("waypoints reached in this cycle")
    reached_position_error: float = f_float(
        "actual tool position's distance to the last waypoint reached, when reached (0 before any)",
        unit="m",
        minimum=0.0,
    )
    reached_orientation_error: float = f_float(
        "actual tool orientation's angle to the last waypoint reached, when reached (0 before any)",
        unit="rad",
        minimum=0.0,
    )
    reason: str = f_str("why it stopped or aborted ('' if none); 'safety: ...' after a trip", max_len=1024)
    waiting: str = f_str(
        "what the planner waits for before the spoon goes on, e.g. the person to face the spoon ('' if it does not)",
        max_len=1024,
        default="",
    )
    mouth_target: tuple[float, ...] | None = f_floats(
        "where the spoon tip is going now, carried along with the perceived mouth (absent: not a mouth segment)",
        unit="m",
        length=3,
        optional=True,
    )


@message
class PlannerCommand(Message):
    """A request on planner/control."""

    TYPE: ClassVar[str] = "PlannerCommand"

    command: str = f_str("what to do", choices=PLANNER_COMMANDS)
    cycles: int = f_int("for start: feeding cycles to run (0: the planner's --cycles)", default=0)


@message
class PlannerReply(Message):
    """The answer on planner/control: accepted or not, the resulting state, and why."""

    TYPE: ClassVar[str] = "PlannerReply"

    ok: bool = f_bool("the command was accepted")
    state: str = f_str("sequencer state after the command", choices=PLANNER_STATES)
    message: str = f_str("what happened, or why the command was refused", max_len=1024)


# --------------------------------------------------------------------------- ---- recorder
# The recorder's health on recorder/status (services/recorder, docs/recording.md).


@message
class RecorderStatus(Message):
    """What the recorder has written so far: its file, messages, channels and bytes (1 Hz wall)."""

    TYPE: ClassVar[str] = "RecorderStatus"

    file: str = f_str("the recording being written (path as the recorder sees it)", max_len=1024)
    messages: int = f_int("messages written so far (raw and JSON copies)")
    channels: int = f_int("MCAP channels written so far")
    bytes_written: int = f_int("bytes of the file written so far (closed chunks)", unit="B")
    queued: int = f_int("samples received but not yet written, at least (0: none known)")
    undecodable: int = f_int("payloads recorded raw only (not feeding messages, no JSON copy)")


# ---- end recorder


# --------------------------------------------------------------------------- ---- lockstep
# Lockstep co-simulation (common/lockstep.py, docs/reliability.md "Lockstep").


@message
class LockstepSent(Message):
    """How many messages a lockstep consumer has published on one of its output keys so far."""

    TYPE: ClassVar[str] = "LockstepSent"

    key: str = f_str("the output key expression", max_len=ERROR_KEY_MAX)
    count: int = f_int("messages published on it since the consumer started")


@message
class LockstepAck(Message):
    """A lockstep consumer has judged every input up to a grid time and published what it had to say about it.

    Zenoh does not keep the order of messages on different keys, so the ack counts the outputs it
    vouches for: a reader takes it as given once it has received that many on each key it reads.
    """

    TYPE: ClassVar[str] = "LockstepAck"

    stamp_ns: int = f_int("the grid time (sim time) acknowledged", unit="ns")
    consumer: str = f_str("the consumer's name (perception, safety, planner, recorder)", max_len=64)
    sent: tuple[LockstepSent, ...] = f_msgs("its outputs published up to this ack, per key", "LockstepSent", max_len=16)


# ---- end lockstep


# --------------------------------------------------------------------------- docs


def markdown_tables() -> str:
    """Field tables of every message, for docs/interfaces.md."""
    out: list[str] = []
    for name, cls in _REGISTRY.items():
        out.append(f"### {name} (v{cls.VERSION})\n")
        out.append((cls.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ") + "\n")
        out.append("| field | type | unit | meaning |")
        out.append("|---|---|---|---|")
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            md = f.metadata
            kind = md["kind"]
            if kind == "floats":
                t = f"float[{md['length'] or 'N'}]" + ("?" if md["optional"] else "")
            elif kind == "strs":
                t = f"string[{md['length'] or 'N'}]"
            elif kind == "msgs":
                t = f"{md['item']}[]"
            elif kind == "str" and md["choices"]:
                t = "enum " + "\\|".join(md["choices"])
            else:
                t = {"int": "int", "float": "float", "str": "string", "bool": "bool"}[kind]
            opt = "" if f.default is dataclasses.MISSING else " (optional)"
            out.append(f"| `{f.name}` | {t}{opt} | {md['unit']} | {md['doc']} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    print(markdown_tables())
