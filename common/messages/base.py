"""The message framework: fields that carry their kind, length and unit, one validator that reads them, the
registry, the msgpack envelope and the generic decoder; the joint order and the error report every service
uses. The messages themselves are in one module per domain beside this one (common.messages re-exports all).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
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


_FLOATS, _PLAIN_FLOAT = {float, np.float64}, {float}  # a tuple of a numpy array holds np.float64 (a float)
_PLAIN_SEQUENCES = (tuple, list)  # what a message is made of and decoded into: checked without the ABCs' cost

Checker = Callable[[Any], Any]
"""Validates one field's value and returns the value to store; raises ValidationError."""


def _checker(cls_name: str, f: dataclasses.Field[Any]) -> Checker:  # noqa: C901 - one branch per field kind
    """The checker of field ``f`` of message ``cls_name``, built once per class from the field's metadata.

    Every message is checked when it is made and when it is decoded, hundreds of times a sim second per key:
    the metadata is read here, once, not on every value."""
    md = f.metadata
    kind, name = md["kind"], f.name

    def bad(expected: str, value: Any) -> ValidationError:
        return ValidationError(cls_name, name, expected, value)

    if kind == "int":
        lo = md["minimum"]

        def check_int(value: Any) -> Any:
            if type(value) is not int and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
                raise bad("an integer", value)
            v = int(value)
            if lo is not None and v < lo:
                raise bad(f"an integer >= {lo}", value)
            return v

        return check_int
    if kind == "float":
        lo, hi, optional = md["minimum"], md["maximum"], md.get("optional")

        def check_float(value: Any) -> Any:
            if value is None and optional:
                return None
            x = value if type(value) is float and math.isfinite(value) else _finite(cls_name, name, value)
            if lo is not None and x < lo:
                raise bad(f"a number >= {lo}", value)
            if hi is not None and x > hi:
                raise bad(f"a number <= {hi}", value)
            return x

        return check_float
    if kind == "str":
        max_len, choices = md["max_len"], md["choices"]

        def check_str(value: Any) -> Any:
            if not isinstance(value, str):
                raise bad("a string", value)
            if len(value) > max_len:
                raise bad(f"at most {max_len} characters", value)
            if choices is not None and value not in choices:
                raise bad(f"one of {list(choices)}", value)
            return value

        return check_str
    if kind == "bool":

        def check_bool(value: Any) -> Any:
            if not isinstance(value, (bool, np.bool_)):
                raise bad("true or false", value)
            return bool(value)

        return check_bool
    if kind == "floats":
        length, max_len, optional = md["length"], md["max_len"], md["optional"]

        def check_floats(value: Any) -> Any:
            if value is None:
                if optional:
                    return None
                raise bad("a list of numbers", value)
            if type(value) not in _PLAIN_SEQUENCES and (
                isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray))
            ):
                raise bad("a list of numbers", value)
            n = len(value)
            if length is not None and n != length:
                raise bad(f"{length} numbers", value)
            if n > max_len:
                raise bad(f"at most {max_len} numbers", value)
            vals = tuple(value)
            kinds = set(map(type, vals))
            if kinds <= _FLOATS and math.isfinite(sum(vals)):  # fast path (every joint state): finite floats
                return vals if kinds <= _PLAIN_FLOAT else tuple(map(float, vals))
            return tuple(_finite(cls_name, f"{name}[{i}]", x) for i, x in enumerate(vals))

        return check_floats
    if kind == "strs":
        length = md["length"]

        def check_strs(value: Any) -> Any:
            if type(value) not in _PLAIN_SEQUENCES and (
                isinstance(value, (str, bytes)) or not isinstance(value, Sequence)
            ):
                raise bad("a list of strings", value)
            if length is not None and len(value) != length:
                raise bad(f"{length} strings", value)
            vals = tuple(value)
            if set(map(type, vals)) <= {str}:
                return vals
            for i, s in enumerate(vals):
                if not isinstance(s, str):
                    raise ValidationError(cls_name, f"{name}[{i}]", "a string", s)
            return vals

        return check_strs
    if kind == "msgs":
        item, lo_n, hi_n = md["item"], md["min_len"], md["max_len"]

        def check_msgs(value: Any) -> Any:
            item_cls = _REGISTRY[item]
            if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
                raise bad(f"a list of {item}", value)
            if not lo_n <= len(value) <= hi_n:
                raise bad(f"{lo_n} to {hi_n} items", f"{len(value)} items")
            out = []
            for i, x in enumerate(value):
                if isinstance(x, Mapping):
                    try:
                        x = item_cls.from_dict(x)
                    except ValidationError as exc:
                        raise ValidationError(cls_name, f"{name}[{i}].{exc.field}", exc.expected, exc.received) from exc
                if not isinstance(x, item_cls):
                    raise ValidationError(cls_name, f"{name}[{i}]", item, x)
                out.append(x)
            return tuple(out)

        return check_msgs
    raise AssertionError(f"unknown field kind {kind}")  # a programming error, not bad input


@dataclass(frozen=True, slots=True)
class _Spec:
    """What the framework reads of a message class on every message, worked out once when it is registered."""

    checks: tuple[tuple[str, Checker], ...]  # each field's name and checker, in declaration order
    known: frozenset[str]  # the field names
    required: tuple[str, ...]  # the fields without a default
    nested: frozenset[str]  # the fields of nested messages (to_dict recurses into them)


def _spec_of(cls: type[Message]) -> _Spec:
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    return _Spec(
        checks=tuple((f.name, _checker(cls.TYPE, f)) for f in fields),
        known=frozenset(f.name for f in fields),
        required=tuple(
            f.name for f in fields if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        ),
        nested=frozenset(f.name for f in fields if f.metadata["kind"] == "msgs"),
    )


class Message:
    """Base of every message class. Subclasses are registered by ``TYPE``."""

    TYPE: ClassVar[str]
    VERSION: ClassVar[int] = 1
    DOC: ClassVar[str] = ""

    __slots__ = ()

    _SPEC: ClassVar[_Spec]  # set by @message

    def __post_init__(self) -> None:
        for name, check in self._SPEC.checks:
            value = getattr(self, name)
            checked = check(value)
            if checked is not value:  # normalised (a list to a tuple, an int to a float): store what was checked
                object.__setattr__(self, name, checked)
        self.check()

    def check(self) -> None:
        """Cross-field checks; subclasses override and raise ValidationError."""

    # -- dict / wire forms

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of builtins (lists, not tuples): the JSON and msgpack body."""
        out: dict[str, Any] = {}
        nested = self._SPEC.nested
        for name, _ in self._SPEC.checks:
            v = getattr(self, name)
            if name in nested:
                out[name] = [item.to_dict() for item in v]
            elif type(v) is tuple:
                out[name] = list(v)
            else:
                out[name] = v
        return out

    @classmethod
    def from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
        if not isinstance(data, Mapping):
            raise ValidationError(cls.TYPE, "<body>", "a map of fields", data)
        spec = cls._SPEC
        if not spec.known.issuperset(data):
            unknown = next(k for k in data if k not in spec.known)
            raise ValidationError(cls.TYPE, str(unknown), f"one of the fields {sorted(spec.known)}", data[unknown])
        for name in spec.required:
            if name not in data:
                raise ValidationError(cls.TYPE, name, "a value (field is required)", None)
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
    out._SPEC = _spec_of(out)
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
