"""Seeded fuzz cases for every key a service subscribes to and every queryable (pure: numpy and the contract).

Every case is an input its receivers must refuse: the generators mutate real field sets of the
message classes of ``common/messages/`` (missing, extra, wrongly typed fields, NaN and
infinities, wrong lengths, 10 MB payloads) or build messages that decode but say something no
live input can (stamps that go back, joints out of limits or far from where the arm is, poses
10 km away, unknown joint, phase, seed or command names). Nothing here is a valid command: a
fuzzer that sent one would move the arm on purpose.

A case names the services that must publish an ErrorReport for it (``rejected_by``) and, for a
query, the answer it must get (``answer``): ``error`` is ``reply_err`` carrying an ErrorReport,
``no`` a normal reply that refuses (the IK service's documented ``ok = false`` for an unreachable
pose, an FK reply with ``within_limits = false``).

Deterministic: one seed gives the same cases for the same context, target by target.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
    FkRequest,
    HeadPose,
    HolderState,
    IkRequest,
    JointState,
    JointTrajectory,
    Message,
    PersonPercept,
    PlannerCommand,
    RecorderStatus,
    SafetyStatus,
    SceneCommand,
    SimStatus,
    StopRequest,
    TrajectoryPoint,
    message_types,
)

FUZZ_TAG = b"fuzz"
"""Attachment of every fuzz put: observers tell the fuzzer's samples from the services' own by it
(no service reads attachments, so it cannot help a service refuse a case)."""

HUGE_BYTES = 10 * 2**20
"""Size of a huge payload (10 MiB)."""

HUGE_EVERY = 100
"""One case in this many is a huge payload (5 of 500 per key in CI, 100 of 10 000 in the bench)."""

FAR_M = 10_000.0
"""m: 'a pose 10 km away'."""

BACK_MIN_NS = 2_000_000_000
"""ns: a stamp that goes back goes back at least this far (2 s of sim time). A receiver judges a stamp against
the last one *it* took; one lagging the fuzzer's view by more (a starved process) would see it as new."""

FAR_JOINT_RAD = 5.0
"""rad: a joint 'far from the current state' is at least this far from the arm's, more than the arm could move
(1.25 × 3.14 rad/s, common/plausible.py) in the 1.26 s a receiver may lag the fuzzer's view: a 3.3 rad jump was
taken by a planner 0.8 s behind on a loaded host, rightly (the arm could have moved that far since its last)."""

MOTION_PHASES = ("none", "transport", "approach", "contact", "retract")
"""Phases of the semantic trajectory cases: a 'hold' is a stop the sim always honours, whatever its points."""


@dataclass(frozen=True, slots=True)
class Context:
    """What the fuzzer knows of the live stack when it builds a case (read from the bus)."""

    q: tuple[float, ...]  # rad, the arm's latest measured joint positions (the sim's own joint states)
    lower: tuple[float, ...]  # rad, joint position limits
    upper: tuple[float, ...]
    stamps: Mapping[str, int]  # ns, the latest stamp seen per target name (robot/joint_states, sim/status, ...)

    def stamp(self, target: str) -> int:
        """The latest stamp on ``target``'s key; refuses to build a time-based case before one is seen."""
        s = self.stamps.get(target, 0)
        if s < 2 * BACK_MIN_NS:
            raise ValueError(f"no {target} stamp of at least {2 * BACK_MIN_NS * 1e-9:g} s seen yet")
        return s


@dataclass(frozen=True, slots=True)
class Case:
    """One fuzz input: where it goes, what it tests, its bytes, and who must refuse it."""

    target: str  # Target.name
    category: str
    payload: bytes
    rejected_by: tuple[str, ...]  # services that must publish an ErrorReport for it (on <service>/errors)
    answer: str = ""  # queries: "error" (reply_err with an ErrorReport) or "no" (a normal reply that refuses)


@dataclass(frozen=True, slots=True)
class Target:
    """A key some service subscribes to, or a queryable, and the message it carries."""

    name: str  # the key relative to the namespace, e.g. robot/trajectory
    attribute: str  # the common.keys.Keys property that builds it
    kind: str  # "put" | "query"
    message: type[Message] | None  # what it carries (None: safety/reset, which takes no payload)
    receivers: tuple[str, ...]  # services that decode it (each must refuse a malformed one)
    semantic: Mapping[str, tuple[str, ...]]  # category -> services that judge it (it decodes: the others take it)

    def key(self, keys: Keys) -> str:
        return str(getattr(keys, self.attribute))


_JS_JUDGES = ("safety", "planner", "ik")

TARGETS: tuple[Target, ...] = (
    Target(
        "robot/joint_states",
        "joint_states",
        "put",
        JointState,
        _JS_JUDGES,
        {c: _JS_JUDGES for c in ("backwards_time", "out_of_limits", "far_from_current", "unknown_joint")},
    ),
    Target(
        "robot/trajectory",
        "trajectory",
        "put",
        JointTrajectory,
        ("sim", "safety"),
        {c: ("sim",) for c in ("out_of_limits", "far_from_current", "unknown_joint")},
    ),
    Target(
        "safety/trajectory",
        "safety_trajectory",
        "put",
        JointTrajectory,
        ("sim", "safety"),
        {c: ("sim",) for c in ("out_of_limits", "far_from_current", "unknown_joint")},
    ),
    # The holder's sensors: one that does not decode is reported and unheard (its silence is a fault).
    Target("robot/holder", "holder", "put", HolderState, ("safety",), {}),
    # A stop line: whatever arrives holds the arm (a hold is no motion); one that does not decode is also reported.
    Target("robot/stop", "stop", "put", StopRequest, ("sim",), {}),
    Target(
        "sim/status", "sim_status", "put", SimStatus, ("safety", "planner"), {"backwards_time": ("safety", "planner")}
    ),
    # A well-formed heartbeat from a stranger or an old one is the trust gate's to judge (services/sim/watchdog.py,
    # issue 12 req. 2: it holds on it); only malformed ones here.
    Target("safety/status", "safety_status", "put", SafetyStatus, ("sim", "planner"), {}),
    Target(
        "sim/scene",
        "scene_command",
        "put",
        SceneCommand,
        ("sim",),
        {c: ("sim",) for c in ("far_away", "out_of_limits")},
    ),
    Target(
        "sim/truth/head",
        "truth_head",
        "put",
        HeadPose,
        ("perception",),
        {c: ("perception",) for c in ("backwards_time", "far_away")},
    ),
    Target(
        "perception/person",
        "person",
        "put",
        PersonPercept,
        ("safety", "planner"),  # the planner follows the perceived mouth (issue 13)
        {c: ("safety", "planner") for c in ("backwards_time", "far_away")},
    ),
    Target(
        "ik/query",
        "ik_query",
        "query",
        IkRequest,
        ("ik",),
        {"far_away": (), "out_of_limits": ("ik",), "unknown_seed": ("ik",)},
    ),
    Target("ik/fk", "ik_fk", "query", FkRequest, ("ik",), {"out_of_limits": ()}),
    Target("planner/control", "planner_control", "query", PlannerCommand, ("planner",), {}),
    Target("safety/reset", "safety_reset", "query", None, ("safety",), {}),
)
"""Every subscribed key and queryable of sim, perception, IK, planner and safety (the recorder takes them all).

Not here: the sim's liveliness subscription to ``safety/alive/*`` (a token carries no payload) and the
recorder's ``**`` (every put above reaches it)."""

BY_NAME: dict[str, Target] = {t.name: t for t in TARGETS}

# ---------------------------------------------------------------------------------------------- bases


def _q(ctx: Context) -> np.ndarray:
    return np.array(ctx.q, dtype=np.float64)


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=n)
    return v / np.linalg.norm(v)


def _base(target: Target, ctx: Context, rng: np.random.Generator) -> Message:
    """A valid message for ``target`` near the live state: what the mutations start from (never sent as is)."""
    q = tuple(float(x) for x in _q(ctx))
    m = target.message
    if m is JointState:
        return JointState(
            stamp_ns=ctx.stamps.get(target.name, 0) + 4_000_000,
            seq=int(rng.integers(0, 2**31)),
            name=JOINT_NAMES,
            position=q,
            velocity=(0.0,) * 6,
            effort=(0.0,) * 6,
        )
    if m is JointTrajectory:
        goal = tuple(float(x) for x in np.clip(_q(ctx) + 0.1, ctx.lower, ctx.upper))
        return JointTrajectory(
            id=f"fuzz-{int(rng.integers(0, 2**31))}",
            source="fuzz",
            phase="transport",
            waypoint="home",
            joint_names=JOINT_NAMES,
            points=(
                TrajectoryPoint(positions=goal, velocities=(0.0,) * 6, time_from_start=2.0),
                TrajectoryPoint(positions=q, time_from_start=4.0),
            ),
        )
    if m is SimStatus:
        return SimStatus(
            stamp_ns=ctx.stamps.get(target.name, 0),
            real_time_factor=1.0,
            speed=1.0,
            state="holding",
            trajectory_id="fuzz",
            phase="none",
            waypoint="",
            progress=0.0,
            reason="",
        )
    if m is SafetyStatus:
        return SafetyStatus(
            stamp_ns=0,
            seq=int(rng.integers(0, 2**31)),
            state="fault",
            estimator="fuzz",
            force_n=0.0,
            filtered_n=0.0,
            threshold_n=8.0,
            phase="none",
            gain=1.0,
            reason="fuzz",
            estimator_names=("tracking",),
            estimator_filtered_n=(0.0,),
        )
    if m is HolderState:
        stamp = ctx.stamps.get(target.name, 0)
        return HolderState(stamp_ns=stamp, seq=int(rng.integers(0, 2**31)), deflection=0.0, force=0.0, released=False)
    if m is StopRequest:
        return StopRequest(source="fuzz", reason="fuzz", stamp_ns=ctx.stamps.get(target.name, 0))
    if m is SceneCommand:
        return SceneCommand(head_offset=(0.0, 0.0, 0.0), head_speed=0.05)
    if m is HeadPose:
        return HeadPose(
            stamp_ns=ctx.stamps.get(target.name, 0),
            center=(0.6, 0.0, 0.55),
            offset=(0.0, 0.0, 0.0),
            hand_center=None,
            quaternion=(1.0, 0.0, 0.0, 0.0),
            mouth=(0.52, 0.0, 0.5),
            facing=(-1.0, 0.0, 0.0),
            flange=(0.2, 0.1, 0.4),
            tool_axis=(1.0, 0.0, 0.0),
        )
    if m is PersonPercept:
        return PersonPercept(
            stamp_ns=ctx.stamps.get(target.name, 0),
            seq=int(rng.integers(0, 2**31)),
            face_visible=True,
            confidence=0.9,
            head_center=(0.6, 0.0, 0.55),
            head_quaternion=(1.0, 0.0, 0.0, 0.0),
            mouth=(0.52, 0.0, 0.5),
            facing=(-1.0, 0.0, 0.0),
            hand_center=None,
            camera_distance=0.3,
        )
    if m is IkRequest:
        return IkRequest(position=(0.45, 0.1, 0.3), rpy=(0.0, 0.0, 0.0), timeout_ms=50.0)
    if m is FkRequest:
        return FkRequest(positions=q)
    if m is PlannerCommand:
        return PlannerCommand(command="status")
    raise AssertionError(f"no base message for {target.name}")


def _envelope(type_name: Any, version: Any, data: Any) -> bytes:
    return msgpack.packb({"type": type_name, "v": version, "data": data}, use_bin_type=True)  # type: ignore[no-any-return]


def _pack(msg_type: type[Message], data: Any) -> bytes:
    return _envelope(msg_type.TYPE, msg_type.VERSION, data)


def _fields(cls: type[Message]) -> list[dataclasses.Field[Any]]:
    return list(dataclasses.fields(cls))  # type: ignore[arg-type]


def _required(cls: type[Message]) -> list[str]:
    return [
        f.name for f in _fields(cls) if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]


def _pick(rng: np.random.Generator, items: list[Any]) -> Any:
    return items[int(rng.integers(0, len(items)))]


# ---------------------------------------------------------------------------------------------- mutations
# Each returns a body (dict) the contract must refuse, or None when the message has no such field.


def _wrong_value(kind: str, md: Mapping[str, Any], rng: np.random.Generator) -> Any:
    """A value of the wrong type (or out of range) for a field of ``kind``."""
    length = md.get("length") or 3
    choices: dict[str, list[Any]] = {
        "int": ["7", 1.5, True, None, [1], -1 - int(rng.integers(0, 1000))],
        "float": ["1.0", True, None if not md.get("optional") else "x", [1.0], {"a": 1.0}],
        "str": [5, 2.5, ["a"], None, b"\x00bytes", {"k": "v"}],
        "bool": [1, 0, "true", None, [True]],
        "floats": ["abc", 5, {"a": 1.0}, ["x"] * length, [True] * length, [[1.0]] * length],
        "strs": ["abc", [1] * length, None, 7],
        "msgs": ["abc", {"a": 1}, [1, 2], None],
    }
    return _pick(rng, choices[kind])


def _mutate_wrong_type(cls: type[Message], body: dict[str, Any], rng: np.random.Generator) -> dict[str, Any] | None:
    f = _pick(rng, _fields(cls))
    out = dict(body)
    out[f.name] = _wrong_value(f.metadata["kind"], f.metadata, rng)
    return out


def _nonfinite(rng: np.random.Generator) -> float:
    return float(_pick(rng, [math.nan, math.inf, -math.inf]))


def _mutate_nan(cls: type[Message], body: dict[str, Any], rng: np.random.Generator) -> dict[str, Any] | None:
    cands = [f for f in _fields(cls) if f.metadata["kind"] in ("float", "floats")]
    nested = [f for f in _fields(cls) if f.metadata["kind"] == "msgs" and body.get(f.name)]
    if not cands and not nested:
        return None
    out = dict(body)
    if nested and (not cands or rng.random() < 0.5):
        f = _pick(rng, nested)
        items = list(out[f.name])
        i = int(rng.integers(0, len(items)))
        inner = message_types()[f.metadata["item"]]
        mutated = _mutate_nan(inner, dict(items[i]), rng)
        assert mutated is not None
        items[i] = mutated
        out[f.name] = items
        return out
    f = _pick(rng, cands)
    if f.metadata["kind"] == "float":
        out[f.name] = _nonfinite(rng)
    else:
        n = f.metadata.get("length") or max(len(body.get(f.name) or []), 1)
        vals = list(body.get(f.name) or [0.0] * n)
        if len(vals) < n:
            vals = [0.0] * n
        vals[int(rng.integers(0, len(vals)))] = _nonfinite(rng)
        out[f.name] = vals
    return out


def _mutate_length(cls: type[Message], body: dict[str, Any], rng: np.random.Generator) -> dict[str, Any] | None:
    fixed = [f for f in _fields(cls) if f.metadata["kind"] in ("floats", "strs") and f.metadata.get("length")]
    out = dict(body)
    if not fixed:
        if cls is SafetyStatus:  # its two lists must be as long as each other
            out["estimator_filtered_n"] = [0.0] * int(rng.integers(2, 6))
            return out
        return None
    f = _pick(rng, fixed)
    n = f.metadata["length"]
    size = int(_pick(rng, [0, n - 1, n + 1, n + int(rng.integers(2, 50)), 1000]))
    out[f.name] = [0.0] * size if f.metadata["kind"] == "floats" else ["shoulder_pan_joint"] * size
    return out


def _choice_fields(cls: type[Message]) -> list[dataclasses.Field[Any]]:
    return [f for f in _fields(cls) if f.metadata["kind"] == "str" and f.metadata.get("choices")]


def _unknown_word(rng: np.random.Generator) -> str:
    return _pick(rng, ["launch", "OK", "stop ", "fuzz", "", "hold\x00", "transport2", "ünknown"]) + str(
        int(rng.integers(0, 100))
    )


def _mutate_choice(cls: type[Message], body: dict[str, Any], rng: np.random.Generator) -> dict[str, Any] | None:
    cands = _choice_fields(cls)
    if not cands:
        return None
    f = _pick(rng, cands)
    out = dict(body)
    word = _unknown_word(rng)
    while word in f.metadata["choices"]:
        word += "x"
    out[f.name] = word
    return out


# ---------------------------------------------------------------------------------------------- generic cases


def _generic(category: str, target: Target, ctx: Context, rng: np.random.Generator) -> bytes | None:
    """Payload of a malformed case every receiver refuses at decode, or None if it does not apply."""
    cls = target.message
    if category == "random_bytes":
        return rng.bytes(int(rng.integers(1, 300)))
    if category == "not_envelope":
        shapes: list[Any] = [
            int(rng.integers(-(2**31), 2**31)),
            [1, 2, 3],
            "a string",
            None,
            {"type": "JointState"},
            {"type": "JointState", "v": 1, "data": {}, "extra": 1},
            {"t": 1, "v": 1, "d": {}},
            {1: 2},
            rng.bytes(8),
        ]
        return msgpack.packb(_pick(rng, shapes), use_bin_type=True)  # type: ignore[no-any-return]
    if category == "unknown_type":
        name = _pick(rng, ["JointStates", "Fuzz", "", "jointstate", "ErrorReport2"]) + str(int(rng.integers(0, 9)))
        return _envelope(name, 1, {})
    if category == "wrong_version":
        version = _pick(rng, [0, 2, -1, 99, "1", None, 1.0000001])
        type_name = cls.TYPE if cls is not None else "PlannerCommand"
        body = _base(target, ctx, rng).to_dict() if cls is not None else {"command": "status", "cycles": 0}
        return _envelope(type_name, version, body)
    if category == "other_type":
        other: Message = (
            RecorderStatus(file="fuzz", messages=1, channels=1, bytes_written=1, queued=0, undecodable=0)
            if cls is not PlannerCommand
            else SceneCommand()
        )
        if cls is None:
            other = PlannerCommand(command="status")
        return other.encode()
    if category == "huge":
        return _huge(target, ctx, rng)
    if cls is None:
        return None
    body = _base(target, ctx, rng).to_dict()
    if category == "missing_field":
        req = _required(cls)
        if not req:
            return None
        body.pop(_pick(rng, req))
        return _pack(cls, body)
    if category == "extra_field":
        body[f"fuzz_{int(rng.integers(0, 1000))}"] = _pick(rng, [1, "x", None, [1.0]])
        return _pack(cls, body)
    mutate: dict[str, Callable[[type[Message], dict[str, Any], np.random.Generator], dict[str, Any] | None]] = {
        "wrong_type": _mutate_wrong_type,
        "nan_inf": _mutate_nan,
        "wrong_length": _mutate_length,
        "unknown_name": _mutate_choice,
    }
    if category in mutate:
        out = mutate[category](cls, body, rng)
        return None if out is None else _pack(cls, out)
    return None


def _huge(target: Target, ctx: Context, rng: np.random.Generator) -> bytes:
    """A 10 MiB payload: random bytes, or a real envelope with a 10 MiB string or number list."""
    cls = target.message
    how = int(rng.integers(0, 3)) if cls is not None else 0
    if how == 0:
        return rng.bytes(HUGE_BYTES)
    assert cls is not None
    body = _base(target, ctx, rng).to_dict()
    if how == 1:
        strs = [f for f in _fields(cls) if f.metadata["kind"] == "str"]
        if strs:
            body[_pick(rng, strs).name] = "x" * HUGE_BYTES
            return _pack(cls, body)
    floats = [f for f in _fields(cls) if f.metadata["kind"] == "floats"]
    if floats:
        body[_pick(rng, floats).name] = [0.5] * (HUGE_BYTES // 9)
        return _pack(cls, body)
    body["padding"] = "x" * HUGE_BYTES
    return _pack(cls, body)


GENERIC = (
    "random_bytes",
    "not_envelope",
    "unknown_type",
    "wrong_version",
    "other_type",
    "missing_field",
    "extra_field",
    "wrong_type",
    "nan_inf",
    "wrong_length",
    "unknown_name",
)
"""Malformed at decode, for every target (each where it applies); 'huge' is drawn one case in HUGE_EVERY."""

# ---------------------------------------------------------------------------------------------- semantic cases


def _far_joints(ctx: Context, rng: np.random.Generator) -> np.ndarray:
    """Joint positions within the limits, one joint at least FAR_JOINT_RAD from the arm's."""
    q, lo, hi = _q(ctx), np.array(ctx.lower), np.array(ctx.upper)
    room_up, room_down = hi - q - 0.01, q - lo - 0.01
    movable = np.flatnonzero(np.maximum(room_up, room_down) >= FAR_JOINT_RAD)
    j = int(rng.choice(movable))
    up = room_up[j] >= room_down[j]
    room = room_up[j] if up else room_down[j]
    shift = rng.uniform(FAR_JOINT_RAD, min(room, 2 * FAR_JOINT_RAD))
    out = q.copy()
    out[j] += shift if up else -shift
    return out


def _out_of_limits(ctx: Context, rng: np.random.Generator) -> np.ndarray:
    q = _q(ctx).copy()
    j = int(rng.integers(0, 6))
    over = float(rng.uniform(0.1, 10.0))
    q[j] = ctx.upper[j] + over if rng.random() < 0.5 else ctx.lower[j] - over
    return q


def _far_point(rng: np.random.Generator) -> tuple[float, ...]:
    return tuple(float(x) for x in _unit(rng, 3) * FAR_M * rng.uniform(1.0, 1.5))


def _back(ctx: Context, target: Target, rng: np.random.Generator) -> int:
    latest = ctx.stamp(target.name)
    return int(rng.integers(0, latest - BACK_MIN_NS + 1))


def _semantic(category: str, target: Target, ctx: Context, rng: np.random.Generator) -> bytes:
    """Payload of a case that decodes but that ``target.semantic[category]`` must refuse."""
    m = target.message
    base = _base(target, ctx, rng)
    rep = dataclasses.replace
    tup = lambda a: tuple(float(x) for x in a)  # noqa: E731
    if m is JointState:
        assert isinstance(base, JointState)
        ahead = ctx.stamp(target.name) + 4_000_000
        if category == "backwards_time":
            return rep(base, stamp_ns=_back(ctx, target, rng)).encode()
        if category == "out_of_limits":
            return rep(base, stamp_ns=ahead, position=tup(_out_of_limits(ctx, rng))).encode()
        if category == "far_from_current":
            return rep(base, stamp_ns=ahead, position=tup(_far_joints(ctx, rng))).encode()
        if category == "unknown_joint":
            names = list(JOINT_NAMES)
            if rng.random() < 0.5:
                names[int(rng.integers(0, 6))] = f"fuzz_joint_{int(rng.integers(0, 100))}"
            else:
                names = names[::-1]  # the right names in the wrong order: positions would be misread
            return rep(base, stamp_ns=ahead, name=tuple(names)).encode()
    if m is JointTrajectory:
        assert isinstance(base, JointTrajectory)
        phase = _pick(rng, list(MOTION_PHASES))
        if category == "out_of_limits":
            pts = (TrajectoryPoint(positions=tup(_out_of_limits(ctx, rng)), time_from_start=float(rng.uniform(1, 5))),)
            return rep(base, phase=phase, points=pts).encode()
        if category == "far_from_current":
            t = 0.0 if rng.random() < 0.5 else float(rng.uniform(1e-3, 1e-2))  # at once, or far too fast
            pts = (TrajectoryPoint(positions=tup(_far_joints(ctx, rng)), time_from_start=t),)
            return rep(base, phase=phase, points=pts).encode()
        if category == "unknown_joint":
            names = list(JOINT_NAMES)
            names[int(rng.integers(0, 6))] = f"fuzz_joint_{int(rng.integers(0, 100))}"
            return rep(base, phase=phase, joint_names=tuple(names)).encode()
    if m is SimStatus and category == "backwards_time":
        return rep(base, stamp_ns=_back(ctx, target, rng)).encode()
    if m is SceneCommand:
        if category == "far_away":
            if rng.random() < 0.5:
                return SceneCommand(hand_center=_far_point(rng), hand_speed=0.3).encode()
            return SceneCommand(head_offset=_far_point(rng), head_speed=0.05).encode()
        if category == "out_of_limits":  # beyond the neck's travel (0.10 m, 1.5 rad), short of 10 km
            if rng.random() < 0.5:
                return SceneCommand(head_yaw=float(rng.choice([-1, 1]) * rng.uniform(2.0, 100.0))).encode()
            off = [0.0, 0.0, 0.0]
            off[int(rng.integers(0, 3))] = float(rng.choice([-1, 1]) * rng.uniform(0.2, 5.0))
            return SceneCommand(head_offset=tuple(off), head_speed=0.05).encode()
    if m is HeadPose:
        assert isinstance(base, HeadPose)
        if category == "backwards_time":
            return rep(base, stamp_ns=_back(ctx, target, rng)).encode()
        if category == "far_away":
            field = _pick(rng, ["center", "mouth", "hand_center", "flange"])
            return rep(base, stamp_ns=ctx.stamp(target.name) + 1_000_000, **{field: _far_point(rng)}).encode()
    if m is PersonPercept:
        assert isinstance(base, PersonPercept)
        if category == "backwards_time":
            return rep(base, stamp_ns=_back(ctx, target, rng)).encode()
        if category == "far_away":
            field = _pick(rng, ["head_center", "mouth", "hand_center"])
            return rep(base, stamp_ns=ctx.stamp(target.name) + 1_000_000, **{field: _far_point(rng)}).encode()
    if m is IkRequest:
        if category == "far_away":
            return IkRequest(position=_far_point(rng), rpy=tup(rng.uniform(-3, 3, 3)), timeout_ms=50.0).encode()
        if category == "out_of_limits":
            return IkRequest(
                position=(0.45, 0.1, 0.3), rpy=(0.0, 0.0, 0.0), seed=tup(_out_of_limits(ctx, rng))
            ).encode()
        if category == "unknown_seed":
            return IkRequest(position=(0.45, 0.1, 0.3), rpy=(0.0, 0.0, 0.0), seed_name=_unknown_word(rng)).encode()
    if m is FkRequest and category == "out_of_limits":
        return FkRequest(positions=tup(_out_of_limits(ctx, rng))).encode()
    raise AssertionError(f"no semantic case {category} for {target.name}")


# ---------------------------------------------------------------------------------------------- streams


def categories(target: Target) -> tuple[str, ...]:
    """Every category that applies to ``target``, generic (where its message has such a field) then semantic."""
    probe = Context(q=(0.0,) * 6, lower=(-6.0,) * 6, upper=(6.0,) * 6, stamps={target.name: 10**10})
    rng = np.random.default_rng(0)
    generic = tuple(c for c in GENERIC if c not in target.semantic and _generic(c, target, probe, rng) is not None)
    return generic + tuple(target.semantic)


def build(target: Target, category: str, ctx: Context, rng: np.random.Generator) -> Case:
    """One case of ``category`` for ``target``."""
    if category in target.semantic:
        payload = _semantic(category, target, ctx, rng)
        judges = target.semantic[category]
        if target.kind == "query":
            # A judge's refusal is reply_err; no judge: the queryable answers normally, saying no.
            return Case(target.name, category, payload, judges, "error" if judges else "no")
        return Case(target.name, category, payload, judges)
    payload = _generic(category, target, ctx, rng)
    if payload is None:
        raise AssertionError(f"category {category} does not apply to {target.name}")
    return Case(target.name, category, payload, target.receivers, "error" if target.kind == "query" else "")


def stream(target: Target, n: int, seed: int, context: Callable[[], Context]) -> Iterator[Case]:
    """``n`` cases for ``target``: the categories in turn, one in HUGE_EVERY huge, seeded per target.

    ``context`` is asked before each case, so time-based cases follow the live stamps.
    """
    rng = np.random.default_rng([seed, TARGETS.index(target)])
    cats = categories(target)
    k = 0
    for i in range(n):
        if i % HUGE_EVERY == HUGE_EVERY - 1:
            yield build(target, "huge", context(), rng)
            continue
        yield build(target, cats[k % len(cats)], context(), rng)
        k += 1
