"""Recordings on disk: finished or cut, read, recovered in place, or continued.

A recording is *finished* when it ends with its footer and magic (the recorder was stopped by a
signal); otherwise a kill cut it, and :func:`recover_file` rewrites it as an indexed file at the
same path, keeping the original as ``FILE.cut``. :class:`RecordingFile` is the recorder's output:
it never overwrites a finished recording and continues a cut one.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Schema
from mcap.records import Message as McapMessage
from mcap.well_known import MessageEncoding
from mcap.writer import MCAP0_MAGIC

from common.recording.core import (
    CHUNK_SIZE,
    METADATA_NAME,
    CutReader,
    Derive,
    ImportResult,
    McapRecorder,
    RecordingError,
)

_FOOTER_RECORD_LEN = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc


def is_finished(path: Path) -> bool:
    """True if ``path`` is an MCAP file that ends with its footer and magic (was finalised)."""
    size = path.stat().st_size
    tail_len = _FOOTER_RECORD_LEN + len(MCAP0_MAGIC)
    if size < len(MCAP0_MAGIC) + tail_len:
        return False
    with open(path, "rb") as f:
        head = f.read(len(MCAP0_MAGIC))
        f.seek(size - tail_len)
        tail = f.read(tail_len)
    opcode, length = struct.unpack_from("<BQ", tail)
    return head == MCAP0_MAGIC and tail.endswith(MCAP0_MAGIC) and opcode == Opcode.FOOTER and length == 20


def _require_finished(path: Path) -> None:
    if not path.is_file():
        raise RecordingError("no such file; give the path of a recording", path=str(path))
    if not is_finished(path):
        raise RecordingError(
            "is not a finished recording (recorder killed?); run feeding-recorder --recover FILE first",
            path=str(path),
        )


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One message as stored: topic, encodings, times in ns and the bytes."""

    topic: str
    message_encoding: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


def read_messages(path: Path, topics: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
    """Messages of a finished recording in log-time order, CRCs checked (mcap's default reader).

    ``topics``: only these (default: all, JSON copies included).
    """
    _require_finished(path)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, m in reader.iter_messages(topics=topics, log_time_order=True):
            yield RecordedMessage(
                channel.topic,
                channel.message_encoding,
                schema.name if schema else "",
                m.log_time,
                m.publish_time,
                m.sequence,
                m.data,
            )


@dataclass(frozen=True, slots=True)
class IntactRead:
    """What a record-by-record read of a (possibly cut) recording found."""

    messages: list[RecordedMessage]  # every intact message, in file order
    complete: bool  # the footer was reached
    stopped: str  # why reading ended before the footer ('' when complete)


def read_intact(stream: BinaryIO) -> IntactRead:
    """Every intact message of a possibly cut (or still growing) recording, and where reading stopped."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    out: list[RecordedMessage] = []
    reader = CutReader(stream)
    for rec in reader.records():
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, McapMessage) and rec.channel_id in channels:
            ch = channels[rec.channel_id]
            s = schemas.get(ch.schema_id)
            out.append(
                RecordedMessage(
                    ch.topic,
                    ch.message_encoding,
                    s.name if s else "",
                    rec.log_time,
                    rec.publish_time,
                    rec.sequence,
                    rec.data,
                )
            )
    return IntactRead(out, reader.complete, reader.stopped)


def read_cut_messages(stream: BinaryIO) -> list[RecordedMessage]:
    """Every intact message of a possibly cut (or still growing) recording, in file order."""
    return read_intact(stream).messages


@dataclass(frozen=True, slots=True)
class RecordingInfo:
    """What the summary of a finished recording says."""

    raw_topics: tuple[str, ...]  # topics of the msgpack channels: the recorded keys
    metadata: dict[str, str]  # the recorder's metadata record ({} if none)
    message_count: int  # all channels, JSON copies included
    duration_ns: int  # last log time minus first


def recording_info(path: Path) -> RecordingInfo:
    """Summary of a finished recording; RecordingError if it is not finished."""
    _require_finished(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata: dict[str, str] = {}
        for rec in reader.iter_metadata():
            if rec.name == METADATA_NAME:
                metadata = dict(rec.metadata)
    if summary is None or summary.statistics is None:
        raise RecordingError("has no summary statistics; rewrite it with --recover", path=str(path))
    stats = summary.statistics
    topics = sorted({c.topic for c in summary.channels.values() if c.message_encoding == MessageEncoding.MessagePack})
    return RecordingInfo(
        tuple(topics),
        metadata,
        stats.message_count,
        stats.message_end_time - stats.message_start_time,
    )


def backup_path(path: Path) -> Path:
    """Where a cut file is kept after recovery: ``FILE.cut``, else ``FILE.cut.2``, ..."""
    candidate = path.with_name(path.name + ".cut")
    n = 2
    while candidate.exists():
        candidate = path.with_name(f"{path.name}.cut.{n}")
        n += 1
    return candidate


@dataclass(frozen=True, slots=True)
class Recovery:
    """Outcome of :func:`recover_file`."""

    path: Path
    backup: Path | None  # None when the file was already finished
    result: ImportResult

    def describe(self) -> str:
        if self.backup is None:
            return f"{self.path} is already finished; nothing to recover"
        return f"recovered {self.path}: {self.result.describe()}; original kept as {self.backup}"


def recover_file(path: Path, *, chunk_size: int = CHUNK_SIZE) -> Recovery:
    """Rewrite a cut recording as an indexed one at the same path; the original becomes FILE.cut."""
    if not path.is_file():
        raise RecordingError("no such file; give the path of a recording to recover", path=str(path))
    if is_finished(path):
        return Recovery(path, None, ImportResult(complete=True))
    tmp = path.with_name(path.name + ".recovering")
    try:
        with open(path, "rb") as src, open(tmp, "wb", buffering=0) as dst:
            _check_magic(src, path)
            rec = McapRecorder(dst, name=str(tmp), chunk_size=chunk_size)
            result = rec.import_recording(src)
            rec.finish()
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    backup = backup_path(path)
    os.replace(path, backup)
    os.replace(tmp, path)
    return Recovery(path, backup, result)


def _check_magic(src: BinaryIO, path: Path) -> None:
    head = src.read(len(MCAP0_MAGIC))
    src.seek(0)
    if head and head != MCAP0_MAGIC[: len(head)]:
        raise RecordingError("is not an MCAP file (bad magic); nothing recovered", path=str(path))


class RecordingFile:
    """The recorder's output file: created, or continued after a kill.

    A finished file at ``path`` is never overwritten (RecordingError). An unfinished one (a
    recorder was killed) is moved to ``FILE.cut`` and its intact messages are copied to the start
    of the new recording, which then goes on at the same path.
    """

    def __init__(
        self,
        path: Path,
        *,
        metadata: Mapping[str, str],
        chunk_size: int = CHUNK_SIZE,
        derive: Derive | None = None,
    ) -> None:
        self.path = path
        self.backup: Path | None = None
        self.resumed: ImportResult | None = None
        name = str(path)
        if path.is_file():
            if is_finished(path):
                raise RecordingError(
                    "exists and is a finished recording; choose another --output or --output-dir",
                    path=name,
                )
            with open(path, "rb") as src:
                _check_magic(src, path)
            self.backup = backup_path(path)
            os.replace(path, self.backup)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            # Unbuffered: a failed write is not retried by close(), and nothing waits in Python.
            self._file: BinaryIO = open(path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(
                f"cannot create the recording: {exc}; check the path and permissions", path=name
            ) from exc
        try:
            self.recorder = McapRecorder(self._file, name=name, chunk_size=chunk_size, metadata=metadata, derive=derive)
            if self.backup is not None:
                with open(self.backup, "rb") as src:
                    self.resumed = self.recorder.import_recording(src)
        except BaseException:
            self._file.close()
            raise

    def close(self) -> None:
        """Finish the recording and close the file."""
        try:
            self.recorder.finish()
        finally:
            self._file.close()
