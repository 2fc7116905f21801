"""MCAP writing, channel registry and recovery for the recorder: pure, no Zenoh.

Each received sample becomes up to two MCAP messages:

* topic ``<key>``, message encoding ``msgpack``, no schema (id 0, as the MCAP registry has it for
  self-describing encodings): the exact bytes received, what replay republishes;
* topic ``<key>/json``, message encoding ``json``, a ``jsonschema`` schema named by the message
  type: the decoded body (``Message.to_dict()``), what Foxglove plots. Undecodable payloads have
  no JSON copy but are still recorded raw.

log_time is the receive time (ns, passed in by the caller), publish_time the message's
``stamp_ns`` (sim time) when its type has that field, else the receive time; sequence is the
message's ``seq`` when it has one, else a per-channel count.

A chunk is closed when it holds ``chunk_size`` bytes or ``max_chunk_age_ns`` after its first
message, whichever comes first, and every byte the MCAP writer emits goes to the OS at once, so
a SIGKILL loses only the open chunk. The writer's chunk indexes wait for the summary in a temporary
file, not in memory (:class:`SpilledChunkIndexes`), so memory does not grow with the recording.

Recovery reads a cut file record by record (the default
readers refuse it), stops at the first record that is cut or fails its CRC, and copies what came
before into a new, indexed file (``common.recording.files`` does that for files on disk).
"""

from __future__ import annotations

import json
import logging
import struct
import tempfile
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field
from typing import IO, BinaryIO, cast

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, ChunkIndex, Footer, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from common.errors import FeedingError
from common.messages import Message, RecorderStatus, decode_any

logger = logging.getLogger(__name__)

CHUNK_SIZE = 32 * 1024
"""Uncompressed bytes after which a chunk is closed (mcap's default is 1 MiB)."""

MAX_CHUNK_AGE_NS = 200_000_000
"""A chunk is closed at most this long (ns, 0.2 s) after its first message."""

JSON_SUFFIX = "/json"
"""Topic of a key's JSON copy: ``<key>/json``."""

METADATA_NAME = "feeding"
"""Name of the MCAP metadata record the recorder writes (namespace, start time, ...)."""

LIBRARY = "feeding-recorder (mcap-python)"

RAW_CHANNEL_METADATA = {"envelope": "feeding msgpack envelope {type, v, data}, common/messages/base.py"}

_SEQ_MASK = 0xFFFF_FFFF  # MCAP sequence numbers are uint32


class RecordingError(FeedingError):
    """A recording cannot be opened, written, read or recovered; names the file and the key."""

    def __init__(self, reason: str, *, path: str = "", key: str = "") -> None:
        self.reason = reason
        self.path = path
        self.key = key
        where = f"{path}: " if path else ""
        super().__init__(f"{where}{reason}")


# --------------------------------------------------------------------------- writing


class _WriteThrough:
    """The stream the MCAP writer sees: every write goes to the OS at once, and is counted.

    mcap's Writer only writes whole records (a chunk and its indexes at once), so this costs a few
    syscalls per chunk and leaves nothing in Python buffers for a kill to lose. Pass an unbuffered
    file (``buffering=0``); a buffered one is flushed after each write.
    """

    def __init__(self, stream: BinaryIO) -> None:
        self._stream = stream
        self.written = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = self._stream.write(view)
            view = view[n:]
        self._stream.flush()
        self.written += len(data)
        return len(data)

    def tell(self) -> int:
        return self._stream.tell()


def _chunk_closer(writer: Writer) -> Callable[[], None]:
    # mcap-python's Writer closes a chunk only when it is full; its name-mangled __finalize_chunk
    # is the one way to close it early. pyproject pins mcap<2 and a unit test guards this.
    close = getattr(writer, "_Writer__finalize_chunk", None)
    if close is None:
        raise RecordingError("this mcap version cannot close a chunk early; install mcap 1.6 (pyproject pins >=1.6,<2)")
    return close  # type: ignore[no-any-return]


class _RawRecord:
    """A record already serialised: what the writer's summary loop calls ``write`` on."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def write(self, builder: RecordBuilder) -> None:
        builder.write(self.data)


class SpilledChunkIndexes:
    """The MCAP writer's list of chunk indexes, kept serialised in an anonymous temporary file.

    mcap-python's Writer keeps one ``ChunkIndex`` object per chunk (a dict of offsets per channel)
    until ``finish`` writes them into the summary: with a chunk closed every 0.2 s that was ~38 kB
    of recorder memory per second of recording (bench/soak.py: +0.9 MB per feeding cycle, ~140 MB
    an hour). Here each index is serialised when the chunk closes (the bytes the summary will hold)
    and read back one record at a time by ``finish``, so the recorder's memory no longer grows with
    the length of the recording and the file is the same. The file is unlinked from the start: a
    killed recorder leaves nothing behind (its cut file is recovered by scanning, not from this).
    """

    def __init__(self) -> None:
        self._file = tempfile.TemporaryFile(prefix="feeding-chunk-index-")  # noqa: SIM115 - closed by close()
        self._count = 0

    def append(self, index: ChunkIndex) -> None:
        builder = RecordBuilder()
        index.write(builder)
        self._file.seek(0, 2)
        self._file.write(builder.end())
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[_RawRecord]:
        offset = 0
        for _ in range(self._count):
            self._file.seek(offset)
            header = self._file.read(9)  # opcode (1 byte) and length (8, little-endian)
            (length,) = struct.unpack_from("<Q", header, 1)
            body = self._file.read(length)
            offset += 9 + length
            yield _RawRecord(header + body)

    def close(self) -> None:
        self._file.close()


def _spill_chunk_indexes(writer: Writer) -> SpilledChunkIndexes:
    # As for _chunk_closer: the name-mangled list is the one place the Writer keeps its chunk indexes.
    if not isinstance(getattr(writer, "_Writer__chunk_indices", None), list):
        raise RecordingError(
            "this mcap version keeps its chunk indexes elsewhere; install mcap 1.6 (pyproject pins >=1.6,<2)"
        )
    spilled = SpilledChunkIndexes()
    writer._Writer__chunk_indices = spilled  # type: ignore[attr-defined]
    return spilled


@dataclass(frozen=True, slots=True)
class Derived:
    """An extra message written beside a recorded one (e.g. Foxglove's typed 3D channels)."""

    topic: str
    schema_name: str
    schema_encoding: str  # e.g. "protobuf"
    schema_data: bytes
    message_encoding: str  # e.g. "protobuf"
    data: bytes


Derive = Callable[[str, Message], Iterable[Derived]]
"""Given a recorded key and its decoded message, the extra messages to write with the same times."""


class ChannelRegistry:
    """Schemas and channels of one MCAP writer, registered once each and found again by content."""

    def __init__(self, writer: Writer) -> None:
        self._writer = writer
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[tuple[str, str, int, tuple[tuple[str, str], ...]], int] = {}
        self._json_schemas: dict[str, int] = {}
        self.topics: dict[int, str] = {}

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        if key not in self._schemas:
            self._schemas[key] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return self._schemas[key]

    def channel(self, topic: str, encoding: str, schema_id: int, metadata: Mapping[str, str]) -> int:
        key = (topic, encoding, schema_id, tuple(sorted(metadata.items())))
        if key not in self._channels:
            cid = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema_id, metadata=dict(metadata)
            )
            self._channels[key] = cid
            self.topics[cid] = topic
        return self._channels[key]

    def raw(self, key: str) -> int:
        """The msgpack channel of ``key``."""
        return self.channel(key, MessageEncoding.MessagePack, 0, RAW_CHANNEL_METADATA)

    def json(self, key: str, cls: type[Message]) -> int:
        """The JSON channel of ``key`` for messages of ``cls`` (schema: ``cls.json_schema()``)."""
        if cls.TYPE not in self._json_schemas:
            data = json.dumps(cls.json_schema(), sort_keys=True).encode()
            self._json_schemas[cls.TYPE] = self.schema(cls.TYPE, SchemaEncoding.JSONSchema, data)
        return self.channel(key + JSON_SUFFIX, MessageEncoding.JSON, self._json_schemas[cls.TYPE], {})


@dataclass(slots=True)
class ImportResult:
    """What :meth:`McapRecorder.import_recording` copied from a (possibly cut) file."""

    counts: Counter[str] = field(default_factory=Counter)  # messages per topic
    complete: bool = False  # the source ended with its footer
    stopped: str = ""  # why reading stopped before the footer ('' when complete)

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def describe(self) -> str:
        per_topic = ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items())) or "no channels"
        end = "file complete" if self.complete else f"stopped: {self.stopped}"
        return f"{self.messages} messages ({per_topic}); {end}"


class McapRecorder:
    """Writes samples to one MCAP stream: raw msgpack and JSON copies, small time-bounded chunks.

    ``write`` and ``poll`` take times in ns from the caller; nothing here reads a clock.
    """

    def __init__(
        self,
        stream: BinaryIO,
        *,
        name: str = "",
        chunk_size: int = CHUNK_SIZE,
        max_chunk_age_ns: int = MAX_CHUNK_AGE_NS,
        metadata: Mapping[str, str] | None = None,
        derive: Derive | None = None,
    ) -> None:
        self.name = name
        self._derive = derive
        self._out = _WriteThrough(stream)
        self._max_age = max_chunk_age_ns
        self._open_since: int | None = None  # log_time of the first message of the open chunk
        self._per_channel: Counter[int] = Counter()
        self.counts: Counter[str] = Counter()  # messages written per topic
        self.undecodable: Counter[str] = Counter()  # payloads per key recorded without a JSON copy
        self.last_decode_error = ""
        self._finished = False
        with self._io("cannot start the recording"):
            sink = cast(IO[bytes], self._out)  # the Writer only calls write() and tell()
            self._writer = Writer(sink, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_crcs=True)
            self._close_chunk = _chunk_closer(self._writer)
            self._chunk_indexes = _spill_chunk_indexes(self._writer)
            self._writer.start(profile="", library=LIBRARY)
            if metadata:
                self._writer.add_metadata(METADATA_NAME, dict(metadata))
        self.channels = ChannelRegistry(self._writer)

    @property
    def bytes_written(self) -> int:
        return self._out.written

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def status(self, *, queued: int) -> RecorderStatus:
        """What is written so far, for recorder/status; ``queued``: samples received, not yet written."""
        return RecorderStatus(
            file=self.name[:1024],
            messages=self.messages,
            channels=len(self.counts),
            bytes_written=self.bytes_written,
            queued=queued,
            undecodable=sum(self.undecodable.values()),
        )

    def write(self, key: str, payload: bytes, receive_ns: int) -> Message | None:
        """Record one sample; returns the decoded message, or None if it was recorded raw only."""
        try:
            msg: Message | None = decode_any(payload)
        except (FeedingError, ValueError, TypeError) as exc:
            # decode_any raises FeedingError on bad input; the others guard the recorder against
            # garbage it did not foresee: the raw bytes are recorded either way.
            msg = None
            self.undecodable[key] += 1
            self.last_decode_error = f"{key}: {exc}"
        publish_ns = getattr(msg, "stamp_ns", receive_ns)
        seq = getattr(msg, "seq", None)
        with self._io("cannot write a message", key=key):
            raw = self.channels.raw(key)
            self._add(raw, receive_ns, publish_ns, payload, seq)
            if msg is not None:
                body = json.dumps(msg.to_dict(), separators=(",", ":"), allow_nan=False).encode()
                self._add(self.channels.json(key, type(msg)), receive_ns, publish_ns, body, seq)
        if msg is not None and self._derive is not None:
            for d in self._derive(key, msg):
                with self._io("cannot write a derived message", key=d.topic):
                    sid = self.channels.schema(d.schema_name, d.schema_encoding, d.schema_data)
                    cid = self.channels.channel(d.topic, d.message_encoding, sid, {})
                    self._add(cid, receive_ns, publish_ns, d.data, None)
        return msg

    def poll(self, now_ns: int) -> bool:
        """Close the open chunk if its first message is ``max_chunk_age_ns`` old; True if closed."""
        if self._open_since is None or now_ns - self._open_since < self._max_age:
            return False
        with self._io("cannot write a chunk"):
            self._close_chunk()
        self._open_since = None
        return True

    def import_recording(self, src: BinaryIO) -> ImportResult:
        """Copy every message, channel, schema, metadata and attachment of ``src`` that is intact.

        ``src`` may be a finished file or one cut by a kill; reading stops at the first record that
        is cut or corrupt. The copied data is in closed chunks when this returns.
        """
        result = ImportResult()
        reader = CutReader(src)
        schemas: dict[int, Schema] = {}
        channels: dict[int, int] = {}  # source channel id -> our channel id
        with self._io("cannot write recovered data"):
            for rec in reader.records():
                if isinstance(rec, Schema):
                    schemas.setdefault(rec.id, rec)
                elif isinstance(rec, Channel) and rec.id not in channels:
                    channels[rec.id] = self._import_channel(rec, schemas)
                elif isinstance(rec, McapMessage):
                    if rec.channel_id not in channels:
                        raise RecordingError(f"message on unknown channel {rec.channel_id}; the file is corrupt")
                    cid = channels[rec.channel_id]
                    self._add(cid, rec.log_time, rec.publish_time, rec.data, rec.sequence)
                    result.counts[self.channels.topics[cid]] += 1
                elif isinstance(rec, Metadata):
                    self._writer.add_metadata(rec.name, rec.metadata)
                elif isinstance(rec, Attachment):
                    self._writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
            self._close_chunk()
        self._open_since = None
        result.complete = reader.complete
        result.stopped = reader.stopped
        return result

    def finish(self) -> None:
        """Close the last chunk and write the summary and footer (idempotent)."""
        if self._finished:
            return
        self._finished = True
        try:
            with self._io("cannot finish the recording"):
                self._writer.finish()
        finally:
            self._chunk_indexes.close()

    # -- internals

    def _import_channel(self, rec: Channel, schemas: Mapping[int, Schema]) -> int:
        schema_id = 0
        if rec.schema_id:
            if rec.schema_id not in schemas:
                raise RecordingError(f"channel {rec.topic!r} names unknown schema {rec.schema_id}; the file is corrupt")
            s = schemas[rec.schema_id]
            schema_id = self.channels.schema(s.name, s.encoding, s.data)
        return self.channels.channel(rec.topic, rec.message_encoding, schema_id, rec.metadata)

    def _add(self, cid: int, log_ns: int, publish_ns: int, data: bytes, seq: int | None) -> None:
        if seq is None:
            seq = self._per_channel[cid]
        self._per_channel[cid] += 1
        before = self._out.written
        self._writer.add_message(
            channel_id=cid,
            log_time=log_ns,
            data=data,
            publish_time=publish_ns,
            sequence=seq & _SEQ_MASK,
        )
        self.counts[self.channels.topics[cid]] += 1
        if self._out.written != before:
            self._open_since = None  # the writer closed the chunk that holds this message
        elif self._open_since is None:
            self._open_since = log_ns

    def _io(self, what: str, *, key: str = "") -> AbstractContextManager[None]:
        return _io_errors(what, path=self.name, key=key)


@contextmanager
def _io_errors(what: str, *, path: str, key: str) -> Iterator[None]:
    """Turn an OSError from the MCAP writer into a RecordingError naming the file and the key."""
    try:
        yield
    except OSError as exc:
        on = f" from {key}" if key else ""
        raise RecordingError(
            f"{what}{on}: {exc}; free disk space or fix permissions, then restart the recorder "
            "(what was written so far can be recovered with feeding-recorder --recover FILE)",
            path=path,
            key=key,
        ) from exc


# --------------------------------------------------------------------------- reading


class CutReader:
    """Reads an MCAP stream's records in file order and stops quietly where it is cut.

    After :meth:`records` is exhausted, ``complete`` says whether the footer was reached and
    ``stopped`` why reading ended early. A chunk is yielded whole or not at all.
    """

    def __init__(self, stream: BinaryIO) -> None:
        self._stream = stream
        self.complete = False
        self.stopped = ""

    def records(self) -> Iterator[object]:
        start = self._stream.tell()
        if not self._stream.read(len(MCAP0_MAGIC)):
            self.stopped = "the file is empty"
            return
        self._stream.seek(start)
        reader = StreamReader(self._stream, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Footer):
                    self.complete = True
                yield rec
        # lz4 (a foreign file's chunks) raises RuntimeError on a corrupt chunk
        except (McapError, ValueError, struct.error, EOFError, zstandard.ZstdError, RuntimeError) as exc:
            if self.complete:
                return  # only the closing magic is missing; everything is there
            self.stopped = f"{_why_stopped(exc)} near byte {self._stream.tell()}"


def _why_stopped(exc: Exception) -> str:
    if isinstance(exc, (EndOfFile, struct.error)):
        return "the file ends inside a record (cut by a kill)"
    if isinstance(exc, (CRCValidationError, zstandard.ZstdError, RuntimeError)):
        return f"a corrupt chunk ({exc})"
    return f"an unreadable record ({type(exc).__name__}: {exc})"
