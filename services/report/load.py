"""Read a recording, finished or cut, ours or someone else's, into decoded messages per key.

A path that holds no recording at all (missing, not a file, 0 bytes, not MCAP) raises
:class:`RecordingError`: there is nothing to report on. Anything else gives a :class:`Recording`,
and whatever in it cannot be read becomes a note, never an exception:

* a cut file (SIGKILL) is read record by record as far as it is intact;
* a finished file whose index or chunks cannot be read is read the same way;
* a valid file with no messages, or none of the stack's keys, says so and names what it holds;
* a key recorded in another encoding (JSON, protobuf, ...) is named and skipped, except the
  recorder's own JSON copies (``<key>/json``, schema named by the message type), which are read
  when the key's msgpack channel is missing;
* undecodable payloads, and messages of another type than the key carries, are counted and skipped;
* keys of several namespaces: the one with the most messages is read, the others are named.
"""

from __future__ import annotations

import json
import logging
import struct
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.writer import MCAP0_MAGIC

from common.errors import FeedingError
from common.keys import Keys
from common.messages import (
    Contacts,
    HeadPose,
    IkStatus,
    JointState,
    JointTrajectory,
    Message,
    PersonPercept,
    PlannerStatus,
    SafetyStatus,
    SceneCommand,
    SimStatus,
    decode_any,
)
from common.recording.core import JSON_SUFFIX, RecordingError
from common.recording.files import RecordedMessage, is_finished, read_intact, read_messages

logger = logging.getLogger(__name__)

_KEYS = Keys()
KNOWN = {
    "joint_states": _KEYS.joint_states,
    "trajectory": _KEYS.trajectory,
    "safety_trajectory": _KEYS.safety_trajectory,
    "contacts": _KEYS.truth_contacts,
    "sim_status": _KEYS.sim_status,
    "safety_status": _KEYS.safety_status,
    "planner_status": _KEYS.planner_status,
    "ik_status": _KEYS.ik_status,
    "head": _KEYS.truth_head,
    "person": _KEYS.person,
    "scene_command": _KEYS.scene_command,
}
"""The keys a report or a render reads, by short name."""

EXPECTED: dict[str, type[Message]] = {
    "joint_states": JointState,
    "trajectory": JointTrajectory,
    "safety_trajectory": JointTrajectory,
    "contacts": Contacts,
    "sim_status": SimStatus,
    "safety_status": SafetyStatus,
    "planner_status": PlannerStatus,
    "ik_status": IkStatus,
    "head": HeadPose,
    "person": PersonPercept,
    "scene_command": SceneCommand,
}
"""The message type each key carries (one per KNOWN key; a unit test holds them equal)."""

NOTED_IF_MISSING = ("joint_states", "trajectory", "contacts", "sim_status", "safety_status")
"""Keys whose absence gets a note of its own (the others' figures say so in the table)."""

# What mcap's readers raise on a file they cannot read: their own errors, and those of struct, zstd and
# lz4 (RuntimeError) underneath, or a KeyError/IndexError from an index that names a record not there.
_READ_ERRORS = (
    McapError,
    FeedingError,
    OSError,
    EOFError,
    struct.error,
    zstandard.ZstdError,
    RuntimeError,
    ValueError,
    KeyError,
    IndexError,
    TypeError,
)
_DECODE_ERRORS = (FeedingError, ValueError, TypeError)  # decode_any / from_dict on someone else's bytes
_LISTED = 8  # most topics named in one note


@dataclass
class Recording:
    """Decoded messages by short name (joint_states, trajectory, ...), with their log times in ns."""

    path: Path
    messages: dict[str, list[Message]] = field(default_factory=lambda: defaultdict(list))
    log_ns: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    notes: list[str] = field(default_factory=list)  # everything worth saying: problems, then missing keys
    problems: list[str] = field(default_factory=list)  # what could not be read, and why (a part of notes)
    finished: bool = True

    def get(self, name: str) -> list[Message]:
        return self.messages.get(name, [])


def _short(topic: str) -> tuple[str, str] | None:
    """(short name, namespace) of a topic that is one of the KNOWN keys under some namespace."""
    for name, key in KNOWN.items():
        if topic == key:
            return name, ""
        if topic.endswith("/" + key):
            return name, topic[: -len(key) - 1]
    return None


def check_recording(path: Path) -> None:
    """RecordingError unless ``path`` is a file that starts as an MCAP file does (it may be cut anywhere)."""
    where = str(path)
    if not path.exists():
        raise RecordingError("no such file; give the path of a recording (.mcap)", path=where)
    if not path.is_file():
        raise RecordingError("is not a file; give the path of a recording (.mcap)", path=where)
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP0_MAGIC))
    except OSError as exc:
        raise RecordingError(f"cannot be read ({exc}); check its permissions", path=where) from exc
    if not head:
        raise RecordingError("is empty (0 bytes): there is no recording in it", path=where)
    if head != MCAP0_MAGIC[: len(head)]:
        raise RecordingError(
            "is not an MCAP file (it does not start with the MCAP magic bytes): give a recording", path=where
        )


def load_recording(path: Path) -> Recording:
    """Everything readable in ``path``; problems become ``notes``. RecordingError if it is no MCAP file at all."""
    check_recording(path)
    rec = Recording(path=path)
    raw = _read(path, rec)
    _decode(raw, rec)
    rec.problems = list(rec.notes)
    for name in NOTED_IF_MISSING:
        if not rec.get(name):
            rec.notes.append(f"no {KNOWN[name]} in the recording: figures that need it are missing")
    return rec


def _read(path: Path, rec: Recording) -> list[RecordedMessage]:
    if is_finished(path):
        try:
            return list(read_messages(path))
        except _READ_ERRORS as exc:
            rec.notes.append(
                f"the recording's index or chunks could not be read ({type(exc).__name__}: {exc}): "
                "read record by record, as far as it is intact"
            )
    else:
        rec.finished = False
        rec.notes.append(
            "the recording is not finished (cut by a kill?): read what is intact; "
            "`feeding-recorder --recover FILE` makes it an indexed file"
        )
    try:
        with open(path, "rb") as f:
            intact = read_intact(f)
    except _READ_ERRORS as exc:
        rec.notes.append(f"could not read {path}: {type(exc).__name__}: {exc}")
        return []
    if intact.stopped:
        rec.notes.append(f"reading stopped: {intact.stopped}; the {len(intact.messages)} messages before it were read")
    return intact.messages


@dataclass
class _Tally:
    """What the decoding pass saw besides the messages it kept."""

    undecodable: Counter[str] = field(default_factory=Counter)  # topic -> payloads that did not decode
    wrong_type: Counter[tuple[str, str]] = field(default_factory=Counter)  # (topic, type found) -> count
    other_encoding: dict[str, set[str]] = field(default_factory=lambda: defaultdict(set))  # name -> "topic (enc)"


def _decode(raw: list[RecordedMessage], rec: Recording) -> None:
    tally = _Tally()
    # (name, namespace) -> [(log_ns, message)], msgpack first; JSON copies only where msgpack is missing
    found: dict[tuple[str, str], list[tuple[int, Message]]] = defaultdict(list)
    json_copies: dict[tuple[str, str], list[RecordedMessage]] = defaultdict(list)
    for m in raw:
        hit = _short(m.topic)
        if m.message_encoding == "msgpack" and hit is not None:
            msg = _decode_one(m, EXPECTED[hit[0]], tally)
            if msg is not None:
                found[hit].append((m.log_time_ns, msg))
            continue
        copy_of = _short(m.topic[: -len(JSON_SUFFIX)]) if m.topic.endswith(JSON_SUFFIX) else None
        if m.message_encoding == "json" and copy_of is not None:
            json_copies[copy_of].append(m)
        elif hit is not None:
            tally.other_encoding[hit[0]].add(f"{m.topic} ({m.message_encoding or 'no encoding'})")
    from_json: set[str] = set()
    for where, copies in json_copies.items():
        if where in found:
            continue
        for m in copies:
            msg = _decode_json(m, EXPECTED[where[0]], tally)
            if msg is not None:
                found[where].append((m.log_time_ns, msg))
                from_json.add(m.topic)
    _keep_one_namespace(found, rec)
    _note(raw, rec, tally, from_json)


def _decode_one(m: RecordedMessage, want: type[Message], tally: _Tally) -> Message | None:
    try:
        msg = decode_any(m.data)
    except _DECODE_ERRORS:
        tally.undecodable[m.topic] += 1
        return None
    if not isinstance(msg, want):
        tally.wrong_type[(m.topic, msg.TYPE)] += 1
        return None
    return msg


def _decode_json(m: RecordedMessage, want: type[Message], tally: _Tally) -> Message | None:
    if m.schema_name != want.TYPE:
        tally.wrong_type[(m.topic, m.schema_name or "no schema")] += 1
        return None
    try:
        return want.from_dict(json.loads(m.data))
    except _DECODE_ERRORS:
        tally.undecodable[m.topic] += 1
        return None


def _keep_one_namespace(found: dict[tuple[str, str], list[tuple[int, Message]]], rec: Recording) -> None:
    """Per key the namespace with the most messages in the whole recording (one robot's run); the rest noted."""
    per_ns: Counter[str] = Counter()
    for (_, ns), items in found.items():
        per_ns[ns] += len(items)
    rank = {ns: i for i, (ns, _) in enumerate(sorted(per_ns.items(), key=lambda kv: (-kv[1], kv[0])))}
    chosen: dict[str, str] = {}
    for name, ns in found:
        if name not in chosen or rank[ns] < rank[chosen[name]]:
            chosen[name] = ns
    left_out = sorted({ns for name, ns in found if chosen[name] != ns})
    if left_out:
        read = ", ".join(repr(ns) for ns in sorted(set(chosen.values())))
        rec.notes.append(
            f"the recording holds keys of several namespaces: read {read}, left out "
            + ", ".join(repr(ns) for ns in left_out)
        )
    for name, ns in sorted(chosen.items()):
        items = sorted(found[(name, ns)], key=lambda item: item[0])  # stable: file order within a log time
        rec.log_ns[name] = [t for t, _ in items]
        rec.messages[name] = [msg for _, msg in items]


def _listed(items: list[str]) -> str:
    more = f" and {len(items) - _LISTED} more" if len(items) > _LISTED else ""
    return ", ".join(items[:_LISTED]) + more


def _note(raw: list[RecordedMessage], rec: Recording, tally: _Tally, from_json: set[str]) -> None:
    if not raw:
        rec.notes.append("the recording holds no messages")
    elif not any(rec.messages.values()):
        held = Counter(f"{m.topic} ({m.message_encoding or 'no encoding'})" for m in raw)
        rec.notes.append(
            "none of the stack's keys could be read (a recording by another tool?); it holds "
            + _listed([f"{t}: {n} messages" for t, n in sorted(held.items())])
        )
    for name, where in sorted(tally.other_encoding.items()):
        if not rec.get(name):
            rec.notes.append(
                f"{KNOWN[name]} is recorded only as {_listed(sorted(where))}, not as the stack's msgpack: not read"
            )
    if from_json:
        rec.notes.append("read from the JSON copies (no msgpack channel): " + _listed(sorted(from_json)))
    if tally.undecodable:
        total = sum(tally.undecodable.values())
        on = _listed([f"{t} ({n})" for t, n in sorted(tally.undecodable.items())])
        rec.notes.append(f"{total} recorded payloads could not be decoded and were skipped: {on}")
    for (topic, found_type), n in sorted(tally.wrong_type.items()):
        hit = _short(topic.removesuffix(JSON_SUFFIX))
        want = EXPECTED[hit[0]].TYPE if hit else "?"
        rec.notes.append(f"{n} messages on {topic} were {found_type}, not {want}: skipped")
