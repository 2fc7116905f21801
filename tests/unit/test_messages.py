"""Message contract: a round trip for every registered type, every validation failure."""

from __future__ import annotations

import dataclasses
import math

import msgpack
import numpy as np
import pytest

from common.docs import markdown_tables
from common.errors import DecodeError, ValidationError
from common.messages import (
    JOINT_NAMES,
    Contacts,
    ErrorReport,
    JointState,
    JointTrajectory,
    Message,
    RecorderStatus,
    SimStatus,
    TrajectoryPoint,
    decode_any,
    message_types,
)

Q = (0.1, -1.2, 1.3, -0.4, 0.5, 0.6)


def joint_state(**kw: object) -> JointState:
    base = dict(stamp_ns=2_000_000, seq=1, name=JOINT_NAMES, position=Q, velocity=(0.0,) * 6, effort=(1.0,) * 6)
    base.update(kw)
    return JointState(**base)  # type: ignore[arg-type]


def trajectory(**kw: object) -> JointTrajectory:
    base = dict(
        id="t1",
        source="test",
        phase="transport",
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=Q, time_from_start=1.0),),
    )
    base.update(kw)
    return JointTrajectory(**base)  # type: ignore[arg-type]


SAMPLES: list[Message] = [
    joint_state(),
    TrajectoryPoint(positions=Q, velocities=(0.0,) * 6, accelerations=(0.0,) * 6, time_from_start=0.5),
    trajectory(waypoint="at_plate", stamp_ns=5),
    Contacts(
        stamp_ns=1,
        seq=2,
        person_n=1.5,
        head_n=1.5,
        torso_n=0.0,
        arms_n=0.0,
        table_n=0.0,
        other_n=0.0,
        max_n=1.5,
        max_robot_body="spoon",
        max_scene_body="head",
        count=1,
    ),
    SimStatus(
        stamp_ns=1,
        real_time_factor=1.0,
        speed=1.0,
        state="executing",
        trajectory_id="t1",
        phase="transport",
        waypoint="home",
        progress=0.5,
        reason="",
    ),
    ErrorReport(stamp_ns=0, service="sim", key="robot/trajectory", reason="bad", received_bytes=3),
    RecorderStatus(
        file="runs/20260101T000000Z/run.mcap", messages=10, channels=2, bytes_written=4096, queued=0, undecodable=0
    ),
]


# Field values a generated sample of each type would get wrong (cross-field rules), by type.
SAMPLE_FIXES: dict[str, dict[str, object]] = {
    "Contacts": {"region_n": (0.5, 0.25)},  # one per region_names
    "IkPose": {"quaternion": None},  # rpy or quaternion, not both
    "IkRequest": {"position": None, "rpy": None, "quaternion": None, "seed_name": ""},  # a path; one seed
    "IkStatus": {"calls": 2},  # successes + failures
    "SafetyStatus": {"estimator_filtered_n": (1.0, 2.0)},  # one per estimator_names
    "HeadPose": {  # unit vectors
        "quaternion": (1.0, 0.0, 0.0, 0.0),
        "facing": (-1.0, 0.0, 0.0),
        "tool_axis": (1.0, 0.0, 0.0),
    },
    "PersonPercept": {"lost": ""},  # nothing lost while the face is visible
}


def _value(f: dataclasses.Field[object]) -> object:
    """A valid value of a field, from its metadata: every field set, none left at its default."""
    md = f.metadata
    kind = md["kind"]
    if kind == "int":
        return max(md["minimum"] or 0, 1)
    if kind == "float":
        lo, hi = md["minimum"], md["maximum"]
        return (lo + hi) / 2 if lo is not None and hi is not None else lo + 0.5 if lo is not None else 0.25
    if kind == "str":
        return md["choices"][-1] if md["choices"] else f"{f.name}-1"
    if kind == "bool":
        return True
    if kind == "floats":
        return tuple(0.125 * (i + 1) for i in range(md["length"] or 3))
    if kind == "strs":
        n = md["length"] or 2
        return JOINT_NAMES if n == len(JOINT_NAMES) else tuple(f"{f.name}-{i}" for i in range(n))
    if kind == "msgs":
        return (generated(message_types()[md["item"]]),) * max(md["min_len"], 1)
    raise AssertionError(f"no sample for a {kind} field")


def generated(cls: type[Message]) -> Message:
    """A sample of ``cls`` with every field set (SAMPLE_FIXES where fields depend on each other)."""
    kw = {f.name: _value(f) for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kw.update(SAMPLE_FIXES.get(cls.TYPE, {}))
    return cls(**kw)


@pytest.mark.parametrize("name", sorted(message_types()))
def test_every_registered_type_round_trips(name: str) -> None:
    """Every message type of the contract, every field set: encode then decode gives an equal message."""
    msg = generated(message_types()[name])
    payload = msg.encode()
    assert type(msg).decode(payload) == msg
    assert decode_any(payload) == msg
    assert type(msg).from_dict(msg.to_dict()) == msg


def test_sample_fixes_name_only_registered_types_and_fields() -> None:
    types = message_types()
    for name, fix in SAMPLE_FIXES.items():
        assert name in types, name
        assert set(fix) <= {f.name for f in dataclasses.fields(types[name])}, (name, fix)  # type: ignore[arg-type]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).TYPE)
def test_round_trip(msg: Message) -> None:
    """Hand-written samples (realistic values, defaults left out): the same round trip."""
    payload = msg.encode()
    assert type(msg).decode(payload) == msg
    assert decode_any(payload) == msg
    assert type(msg).from_dict(msg.to_dict()) == msg


def test_numpy_arrays_are_accepted_and_normalised() -> None:
    """Arrays become tuples of floats, so messages stay hashable and immutable."""
    js = joint_state(position=np.array(Q), seq=np.int64(3))
    assert js.position == Q and isinstance(js.position, tuple) and js.seq == 3


@pytest.mark.parametrize(
    ("kwargs", "field", "expected"),
    [
        ({"position": Q[:5]}, "position", "6 numbers"),
        ({"position": (math.nan,) + Q[1:]}, "position[0]", "a finite number"),
        ({"velocity": (math.inf,) * 6}, "velocity[0]", "a finite number"),
        ({"effort": ("a",) * 6}, "effort[0]", "a number"),
        ({"name": JOINT_NAMES[:5]}, "name", "6 strings"),
        ({"stamp_ns": -1}, "stamp_ns", "an integer >= 0"),
        ({"stamp_ns": 1.5}, "stamp_ns", "an integer"),
        ({"seq": True}, "seq", "an integer"),
        ({"position": "abcdef"}, "position", "a list of numbers"),
    ],
)
def test_joint_state_validation(kwargs: dict[str, object], field: str, expected: str) -> None:
    """Each bad field raises ValidationError naming the field and what was expected."""
    with pytest.raises(ValidationError) as err:
        joint_state(**kwargs)
    assert err.value.field == field
    assert expected in str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"phase": "dancing"}, "phase"),
        ({"points": ()}, "points"),
        ({"joint_names": ("a",) * 6, "points": "x"}, "points"),
        ({"id": 5}, "id"),
        ({"id": "x" * 200}, "id"),
    ],
)
def test_trajectory_validation(kwargs: dict[str, object], field: str) -> None:
    """Bad trajectory fields are refused with the field named."""
    with pytest.raises(ValidationError) as err:
        trajectory(**kwargs)
    assert err.value.field == field


def test_trajectory_times_must_increase() -> None:
    """Points must be strictly increasing in time_from_start."""
    pts = (TrajectoryPoint(positions=Q, time_from_start=1.0), TrajectoryPoint(positions=Q, time_from_start=1.0))
    with pytest.raises(ValidationError, match=r"points\[1\].time_from_start: expected strictly more than 1.0"):
        trajectory(points=pts)


def test_point_needs_velocities_with_accelerations() -> None:
    """Accelerations without velocities are refused (quintic needs both)."""
    with pytest.raises(ValidationError, match="velocities"):
        TrajectoryPoint(positions=Q, accelerations=(0.0,) * 6, time_from_start=1.0)


def test_negative_time_refused() -> None:
    with pytest.raises(ValidationError, match="time_from_start"):
        TrajectoryPoint(positions=Q, time_from_start=-0.1)


def test_nested_point_error_names_the_path() -> None:
    """A bad point inside a dict payload is reported as points[i].field."""
    data = trajectory().to_dict()
    data["points"][0]["positions"] = [0.0] * 5
    with pytest.raises(ValidationError) as err:
        JointTrajectory.from_dict(data)
    assert err.value.field == "points[0].positions"


def test_hold_detection() -> None:
    """One point with zero velocity is a hold; a moving point is not."""
    hold = trajectory(points=(TrajectoryPoint(positions=Q, velocities=(0.0,) * 6, time_from_start=0.5),))
    assert hold.is_hold
    assert not trajectory().is_hold


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"\xc1", "not msgpack"),
        (msgpack.packb([1, 2]), "not an envelope"),
        (msgpack.packb({"type": "Nope", "v": 1, "data": {}}), "unknown message type"),
        (msgpack.packb({"type": "JointState", "v": 99, "data": {}}), "version"),
    ],
)
def test_decode_errors(payload: bytes, match: str) -> None:
    """Garbage, non-envelopes, unknown types and versions raise DecodeError."""
    with pytest.raises(DecodeError, match=match):
        decode_any(payload)


def test_decode_wrong_type() -> None:
    """A typed decode refuses another message type."""
    with pytest.raises(DecodeError, match="expected a JointTrajectory"):
        JointTrajectory.decode(joint_state().encode())


def test_unknown_and_missing_fields() -> None:
    """from_dict refuses unknown fields and names a missing required one."""
    d = joint_state().to_dict()
    with pytest.raises(ValidationError, match="bogus"):
        JointState.from_dict({**d, "bogus": 1})
    del d["position"]
    with pytest.raises(ValidationError, match="position"):
        JointState.from_dict(d)


def test_json_schema_covers_fields() -> None:
    """Every field appears in the JSON schema with a JSON type."""
    for cls in message_types().values():
        schema = cls.json_schema()
        assert schema["type"] == "object"
        for name, prop in schema["properties"].items():
            assert "type" in prop, (cls.TYPE, name)


def test_markdown_tables_document_units() -> None:
    """The generated tables name every type and show units."""
    md = markdown_tables()
    assert "### JointState" in md and "| `position` | float[6] | rad |" in md


def test_interfaces_doc_is_current() -> None:
    """docs/interfaces.md holds the tables the message classes generate (run python -m common.docs)."""
    from common.docs import DOC, render

    text = DOC.read_text(encoding="utf-8")
    assert render(text) == text


@pytest.mark.parametrize("payload", [b"\xc1", msgpack.packb({"type": "JointState", "v": 1, "data": {"seq": -1}})])
def test_one_error_type_for_any_bad_payload(payload: bytes) -> None:
    """Garbage and invalid fields both raise MessageError, the contract's one error type."""
    from common.errors import MessageError

    with pytest.raises(MessageError):
        JointState.decode(payload)


def test_error_report_about_cuts_to_the_field_limits() -> None:
    """A report about a huge key or reason is cut, never refused: reporting bad input cannot fail."""
    r = ErrorReport.about(service="sim", key="k" * 600, reason="r" * 5000, received_bytes=1)
    assert len(r.key) == 512 and len(r.reason) == 2048 and r.stamp_ns == 0
    assert ErrorReport.decode(r.encode()) == r


def test_a_huge_bad_value_is_refused_fast_and_shown_short() -> None:
    """A million-number field is refused in milliseconds, its value shown in at most 120 characters."""
    import time

    t0 = time.perf_counter()
    with pytest.raises(ValidationError) as err:
        joint_state(position=[0.5] * 1_200_000)
    assert time.perf_counter() - t0 < 0.05  # a full repr took 0.43 s here
    assert str(err.value).startswith("JointState.position: expected 6 numbers, got [0.5, 0.5,")
    assert len(str(err.value).split(", got ", 1)[1]) <= 120


def test_a_payload_over_the_limit_is_refused_unread() -> None:
    """A payload over MAX_PAYLOAD_BYTES is refused with its size before msgpack sees it, even a valid envelope."""
    from common.messages import MAX_PAYLOAD_BYTES

    body = joint_state().to_dict()
    body["name"] = ["x" * MAX_PAYLOAD_BYTES] + list(JOINT_NAMES[1:])
    payload = msgpack.packb({"type": "JointState", "v": 1, "data": body})
    with pytest.raises(DecodeError, match=rf"payload of {len(payload)} bytes is over the {MAX_PAYLOAD_BYTES} bytes"):
        JointState.decode(payload)
    assert JointState.decode(joint_state().encode()) == joint_state()
