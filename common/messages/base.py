"""The message framework: fields that carry their kind, length and unit, one validator that reads them, the
registry, the msgpack envelope and the generic decoder; the joint order and the error report every service
uses. The messages themselves are in one module per domain beside this one (common.messages re-exports all).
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
