"""common.recording.core, .files and replay's pure helpers: MCAP writing, chunks, recovery."""

from __future__ import annotations

import errno
import io
import json
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message as McapMessage

from common.messages import JOINT_NAMES, JointState, TrajectoryPoint, decode_any
from common.recording.core import (
    CHUNK_SIZE,
    MAX_CHUNK_AGE_NS,
    CutReader,
    McapRecorder,
    RecordingError,
)
from common.recording.files import (
    RecordedMessage,
    RecordingFile,
    backup_path,
    is_finished,
    read_cut_messages,
    read_messages,
    recording_info,
    recover_file,
)
from services.recorder.replay_keys import due_s, plan_replay, remap

KEY = "bed3/robot/joint_states"
T0 = 1_700_000_000_000_000_000  # a receive time, ns since the Unix epoch
PERIOD = 4_000_000  # 250 Hz


def joint_state(seq: int) -> bytes:
    return JointState(
        stamp_ns=2_000_000 * seq,
        seq=seq,
        name=JOINT_NAMES,
        position=[0.01 * seq] * 6,
        velocity=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
        effort=[1.0] * 6,
    ).encode()


def record(n: int, *, key: str = KEY, poll: bool = True) -> tuple[io.BytesIO, McapRecorder]:
    """Write ``n`` JointStates at 250 Hz of fake receive time, polling after each."""
    buf = io.BytesIO()
    rec = McapRecorder(buf, metadata={"namespace": "bed3"})
    for i in range(n):
        now = T0 + i * PERIOD
        rec.write(key, joint_state(i), now)
        if poll:
            rec.poll(now)
    return buf, rec


def finished(n: int, tmp_path: Path) -> Path:
    buf, rec = record(n)
    rec.finish()
    path = tmp_path / "run.mcap"
    path.write_bytes(buf.getvalue())
    return path


def cut_messages(data: bytes) -> list[RecordedMessage]:
    return read_cut_messages(io.BytesIO(data))


# --------------------------------------------------------------------------- writing


def test_round_trip_keeps_exact_bytes_and_json_copy(tmp_path: Path) -> None:
    """Each sample is stored raw on <key> (msgpack) and as its dict on <key>/json (jsonschema)."""
    path = finished(5, tmp_path)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        rows = list(reader.iter_messages())
    raw = [(s, c, m) for s, c, m in rows if c.topic == KEY]
    js = [(s, c, m) for s, c, m in rows if c.topic == KEY + "/json"]
    assert [m.data for _, _, m in raw] == [joint_state(i) for i in range(5)]
    assert all(s is None and c.message_encoding == "msgpack" for s, c, _ in raw)
    for i, (s, c, m) in enumerate(js):
        assert c.message_encoding == "json" and s is not None
        assert (s.name, s.encoding) == ("JointState", "jsonschema")
        assert json.loads(s.data) == JointState.json_schema()
        assert json.loads(m.data) == decode_any(joint_state(i)).to_dict()


def test_times_and_sequence_come_from_receive_time_and_message() -> None:
    """log_time is the receive time, publish_time the stamp_ns, sequence the message's seq."""
    buf, rec = record(3)
    rec.finish()
    got = [m for m in cut_messages(buf.getvalue()) if m.topic == KEY]
    assert [(m.log_time_ns, m.publish_time_ns, m.sequence) for m in got] == [
        (T0 + i * PERIOD, 2_000_000 * i, i) for i in range(3)
    ]


def test_message_without_stamp_gets_receive_time_and_channel_count() -> None:
    """A type without stamp_ns/seq is published at its receive time, numbered per channel."""
    buf = io.BytesIO()
    rec = McapRecorder(buf)
    point = TrajectoryPoint(positions=[0.0] * 6, time_from_start=1.0).encode()
    for i in range(3):
        rec.write("x/point", point, T0 + i)
    rec.finish()
    got = [m for m in cut_messages(buf.getvalue()) if m.message_encoding == "msgpack"]
    assert [(m.publish_time_ns, m.sequence) for m in got] == [(T0 + i, i) for i in range(3)]


def test_undecodable_payload_is_recorded_raw_only_and_counted() -> None:
    """Garbage is kept byte for byte on the msgpack channel, without a JSON copy, and counted."""
    buf = io.BytesIO()
    rec = McapRecorder(buf)
    assert rec.write("x/garbage", b"\xc1not msgpack", T0) is None
    rec.finish()
    got = cut_messages(buf.getvalue())
    assert [(m.topic, m.data, m.publish_time_ns) for m in got] == [("x/garbage", b"\xc1not msgpack", T0)]
    assert rec.undecodable == {"x/garbage": 1}
    assert "payload is not msgpack" in rec.last_decode_error


def test_status_counts_what_was_written() -> None:
    """RecorderStatus reports the file, messages (raw and JSON copies), topics, bytes and raw-only payloads."""
    buf = io.BytesIO()
    rec = McapRecorder(buf, name="runs/x/run.mcap")
    for i in range(3):
        rec.write(KEY, joint_state(i), T0 + i * PERIOD)
    rec.write("x/garbage", b"\xc1", T0)
    st = rec.status(queued=7)
    assert (st.file, st.messages, st.channels, st.queued, st.undecodable) == ("runs/x/run.mcap", 7, 3, 7, 1)
    assert st.bytes_written == rec.bytes_written
    assert type(st).decode(st.encode()) == st


def test_recording_metadata_names_the_namespace(tmp_path: Path) -> None:
    """The summary lists the msgpack topics and the metadata record the namespace."""
    info = recording_info(finished(10, tmp_path))
    assert info.raw_topics == (KEY,)
    assert info.metadata == {"namespace": "bed3"}
    assert info.message_count == 20 and info.duration_ns == 9 * PERIOD


def test_chunk_closes_after_max_age_not_before() -> None:
    """An open chunk is written out once its first message is MAX_CHUNK_AGE_NS old."""
    buf, rec = record(1, poll=False)
    written = rec.bytes_written
    assert not rec.poll(T0 + MAX_CHUNK_AGE_NS - 1)
    assert cut_messages(buf.getvalue()) == []
    assert rec.poll(T0 + MAX_CHUNK_AGE_NS)
    assert rec.bytes_written > written
    assert len(cut_messages(buf.getvalue())) == 2  # the sample and its JSON copy, readable
    assert not rec.poll(T0 + 10 * MAX_CHUNK_AGE_NS)  # nothing open


def test_chunk_closes_when_full_without_polling() -> None:
    """Without polls a chunk is still written once it holds CHUNK_SIZE bytes."""
    buf, rec = record(400, poll=False)
    on_disk = cut_messages(buf.getvalue())
    assert 0 < len(on_disk) < 800
    assert rec.bytes_written < 400 * 2 * 400  # zstd: well under the ~700 B/sample raw size


def test_chunk_indexes_are_kept_out_of_memory_and_the_summary_indexes_every_chunk() -> None:
    """The writer's chunk indexes live in a temporary file: a long recording's summary still lists
    every chunk with its offsets, and an indexed reader finds every message through them."""
    buf, rec = record(1000)  # 4 s at 250 Hz, polled: a chunk at least every 0.2 s (more when one fills)
    assert len(rec._chunk_indexes) >= 19
    rec.finish()  # closes the last chunk
    reader = make_reader(io.BytesIO(buf.getvalue()))
    summary = reader.get_summary()
    assert summary is not None and len(summary.chunk_indexes) == len(rec._chunk_indexes) >= 20
    assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
    raw = [m.sequence for _, ch, m in reader.iter_messages(topics=[KEY])]
    assert raw == list(range(1000))


def test_recorder_memory_does_not_grow_with_the_number_of_chunks() -> None:
    """Memory the recorder holds after 20 chunks and after 200: the same within a few kB (it held
    ~6 kB more per chunk when the writer kept its ChunkIndex objects)."""
    import tracemalloc

    tracemalloc.start()
    try:
        buf = io.BytesIO()
        rec = McapRecorder(buf)
        held = []
        for i in range(4000):  # 16 s of 250 Hz
            now = T0 + i * PERIOD
            for k in range(8):  # 8 keys: each chunk indexes 16 channels
                rec.write(f"bed3/key{k}", joint_state(i), now)
            rec.poll(now)
            if i in (400, 3999):
                buf.seek(0)
                buf.truncate()  # the file's bytes are not the recorder's memory
                held.append(tracemalloc.get_traced_memory()[0])
    finally:
        tracemalloc.stop()
    assert len(rec._chunk_indexes) >= 300
    assert held[1] - held[0] < 50_000, held  # ~270 more chunks: ~1 MB when the writer kept them


def test_a_kill_at_any_moment_loses_at_most_the_chunk_age() -> None:
    """At 250 Hz x 4 keys, what is on disk after any write lags by at most MAX_CHUNK_AGE_NS."""
    buf = io.BytesIO()
    rec = McapRecorder(buf)
    keys = [f"bed3/k{j}" for j in range(4)]
    worst = 0
    for i in range(500):
        now = T0 + i * PERIOD
        for k in keys:
            rec.write(k, joint_state(i), now)
        rec.poll(now)
        if i % 17 == 0:
            seen = cut_messages(buf.getvalue())
            newest = max((m.log_time_ns for m in seen), default=T0)
            worst = max(worst, now - newest)
    assert worst <= MAX_CHUNK_AGE_NS


def test_write_failure_raises_recording_error_naming_key_and_fix() -> None:
    """A disk error while writing becomes a RecordingError with the key and what to do."""

    class Full(io.BytesIO):
        def write(self, data: object) -> int:
            raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(RecordingError, match="cannot start the recording: .*No space left"):
        McapRecorder(Full(), name="full.mcap")
    ok = io.BytesIO()
    rec = McapRecorder(ok, name="x.mcap", chunk_size=1)  # every message closes a chunk
    ok.write = Full().write  # type: ignore[method-assign]
    with pytest.raises(RecordingError) as info:
        rec.write(KEY, joint_state(1), T0)
    assert info.value.key == KEY
    assert str(info.value).startswith(f"x.mcap: cannot write a message from {KEY}: ")
    assert "free disk space" in str(info.value) and "--recover" in str(info.value)


# --------------------------------------------------------------------------- cut files, recovery


def killed_bytes(n: int, cut_at: int | None = None) -> bytes:
    """What a SIGKILL leaves: the bytes written so far, optionally cut inside a record."""
    buf, _ = record(n)
    data = buf.getvalue()
    return data if cut_at is None else data[:cut_at]


def test_default_reader_refuses_a_killed_file(tmp_path: Path) -> None:
    """The premise of recovery: mcap's make_reader raises on a file without footer."""
    path = tmp_path / "cut.mcap"
    path.write_bytes(killed_bytes(600))
    assert not is_finished(path)
    with open(path, "rb") as f, pytest.raises(McapError):
        list(make_reader(f).iter_messages())


def test_cut_reader_returns_whole_chunks_up_to_a_cut_inside_a_record() -> None:
    """Cutting a file anywhere yields a prefix of its messages, never a broken one."""
    full = killed_bytes(600)
    everything = cut_messages(full)
    for cut in (len(full) - 1, len(full) // 2, len(full) // 3 + 7, 40):
        got = cut_messages(full[:cut])
        assert got == everything[: len(got)]
    assert len(cut_messages(full[: len(full) // 2])) > 0


def test_cut_reader_stops_at_a_corrupt_chunk(tmp_path: Path) -> None:
    """A chunk failing its CRC ends the read: the messages before it, nothing after, and why."""
    path = finished(600, tmp_path)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    second = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    data = bytearray(path.read_bytes())
    data[second.chunk_start_offset + second.chunk_length // 2] ^= 0xFF
    reader = CutReader(io.BytesIO(bytes(data)))
    got = [r for r in reader.records() if isinstance(r, McapMessage)]
    assert len(got) == len(cut_messages(path.read_bytes()[: second.chunk_start_offset]))
    assert reader.stopped.startswith("a corrupt chunk (") and not reader.complete


def test_recover_file_rewrites_in_place_and_keeps_the_cut_original(tmp_path: Path) -> None:
    """--recover gives an indexed file at the same path and keeps the original as FILE.cut."""
    path = tmp_path / "run.mcap"
    data = killed_bytes(600, cut_at=len(killed_bytes(600)) - 5)
    path.write_bytes(data)
    expected = cut_messages(data)
    result = recover_file(path)
    assert result.backup == tmp_path / "run.mcap.cut" and result.backup.read_bytes() == data
    assert is_finished(path)
    assert list(read_messages(path)) == expected
    assert result.result.messages == len(expected) and not result.result.complete
    text = result.describe()
    assert text.startswith(f"recovered {path}: {len(expected)} messages (")
    assert f"{KEY} {len(expected) // 2}" in text and "stopped: the file ends inside a record (cut by a kill)" in text


def test_recover_file_leaves_a_finished_file_alone(tmp_path: Path) -> None:
    """A finished recording is not rewritten."""
    path = finished(10, tmp_path)
    before = path.read_bytes()
    result = recover_file(path)
    assert result.backup is None and path.read_bytes() == before
    assert result.describe() == f"{path} is already finished; nothing to recover"


def test_recover_file_of_empty_file_gives_an_empty_recording(tmp_path: Path) -> None:
    """A file killed before its first write becomes a valid recording with no messages."""
    path = tmp_path / "run.mcap"
    path.write_bytes(b"")
    result = recover_file(path)
    assert result.result.messages == 0 and result.result.stopped == "the file is empty"
    assert list(read_messages(path)) == []


def test_recover_file_refuses_what_is_not_mcap(tmp_path: Path) -> None:
    """A file that is not MCAP, or none at all, is an error that says so."""
    path = tmp_path / "notes.txt"
    path.write_bytes(b"hello, this is not a recording")
    with pytest.raises(RecordingError, match="is not an MCAP file"):
        recover_file(path)
    with pytest.raises(RecordingError, match="no such file"):
        recover_file(tmp_path / "missing.mcap")


def test_backup_path_never_overwrites(tmp_path: Path) -> None:
    """Backups are FILE.cut, then FILE.cut.2, FILE.cut.3..."""
    path = tmp_path / "run.mcap"
    assert backup_path(path).name == "run.mcap.cut"
    (tmp_path / "run.mcap.cut").write_bytes(b"")
    assert backup_path(path).name == "run.mcap.cut.2"


def test_read_messages_refuses_an_unfinished_file(tmp_path: Path) -> None:
    """Replay's reader asks for --recover rather than failing deep inside mcap."""
    path = tmp_path / "run.mcap"
    path.write_bytes(killed_bytes(100))
    with pytest.raises(RecordingError, match="run feeding-recorder --recover FILE first"):
        list(read_messages(path))


# --------------------------------------------------------------------------- the output file


def test_recording_file_refuses_to_overwrite_a_finished_recording(tmp_path: Path) -> None:
    """A finished file at --output is never overwritten."""
    path = finished(3, tmp_path)
    with pytest.raises(RecordingError, match="exists and is a finished recording; choose another"):
        RecordingFile(path, metadata={})


def test_recording_file_continues_a_killed_recording(tmp_path: Path) -> None:
    """An unfinished --output is kept as .cut; its messages start the new recording."""
    path = tmp_path / "run.mcap"
    data = killed_bytes(600)
    path.write_bytes(data)
    old = cut_messages(data)
    out = RecordingFile(path, metadata={"namespace": "bed3"})
    assert out.backup == tmp_path / "run.mcap.cut" and out.backup.read_bytes() == data
    assert out.resumed is not None and out.resumed.messages == len(old)
    out.recorder.write(KEY, joint_state(9999), T0 + 10**12)
    out.close()
    got = list(read_messages(path))
    assert got[: len(old)] == old
    assert [decode_any(m.data).seq for m in got[len(old) :] if m.topic == KEY] == [9999]


def test_chunk_size_is_small() -> None:
    """Chunks are 32 KiB, not mcap's 1 MiB default that leaves a killed file empty."""
    assert CHUNK_SIZE == 32 * 1024 and MAX_CHUNK_AGE_NS == 200_000_000


# --------------------------------------------------------------------------- replay helpers


def test_remap_moves_keys_between_namespaces() -> None:
    """--namespace moves a recorded key to another namespace, or keeps it as recorded."""
    assert remap("bed3/robot/joint_states", "bed3", None) == "bed3/robot/joint_states"
    assert remap("bed3/robot/joint_states", "bed3", "bed9") == "bed9/robot/joint_states"
    assert remap("bed3/robot/joint_states", "bed3", "") == "robot/joint_states"
    assert remap("robot/joint_states", "", "bed9") == "bed9/robot/joint_states"


def test_due_time_scales_with_rate() -> None:
    """A message 2 s into the recording is due after 1 s at rate 2."""
    assert due_s(T0 + 2_000_000_000, T0, 2.0) == pytest.approx(1.0)
    assert due_s(T0, T0, 5.0) == 0.0


RECORDED = (  # the msgpack topics of a demo recording in namespace bed3, commands among them
    "bed3/robot/joint_states",
    "bed3/robot/trajectory",
    "bed3/safety/status",
    "bed3/safety/trajectory",
    "bed3/sim/scene",
    "bed3/sim/status",
    "bed3/sim/truth/head",
    "bed3/planner/status",
    "bed3/planner/control",
    "bed3/ik/errors",
)


def test_replay_withholds_commands_and_moves_observations_to_the_replay_namespace() -> None:
    """By default only observations are replayed, under replay/; every command key is withheld."""
    plan = plan_replay(RECORDED, recorded_ns="bed3", target_ns="replay", include_commands=False)
    assert plan.withheld == (
        "bed3/planner/control",
        "bed3/robot/trajectory",
        "bed3/safety/status",
        "bed3/safety/trajectory",
        "bed3/sim/scene",
    )
    assert plan.publish == {
        "bed3/ik/errors": "replay/ik/errors",
        "bed3/planner/status": "replay/planner/status",
        "bed3/robot/joint_states": "replay/robot/joint_states",
        "bed3/sim/status": "replay/sim/status",
        "bed3/sim/truth/head": "replay/sim/truth/head",
    }
    assert plan.published_commands() == []


def test_replay_withholds_commands_onto_the_recorded_namespace_too() -> None:
    """Naming the recorded namespace (or the root) still publishes no command key."""
    for target in ("bed3", None, ""):
        plan = plan_replay(RECORDED, recorded_ns="bed3", target_ns=target, include_commands=False)
        assert len(plan.withheld) == 5
        assert not any(
            "trajectory" in k or "safety" in k or "scene" in k or "control" in k for k in plan.publish.values()
        )


def test_a_recording_without_namespace_metadata_still_has_its_commands_withheld() -> None:
    """A foreign file's topics are matched on their trailing chunks, so its commands stay withheld too."""
    plan = plan_replay(RECORDED, recorded_ns="", target_ns="replay", include_commands=False)
    assert "bed3/robot/trajectory" in plan.withheld and "bed3/safety/status" in plan.withheld
    assert plan.publish["bed3/robot/joint_states"] == "replay/bed3/robot/joint_states"


def test_include_commands_publishes_everything_and_names_the_commands() -> None:
    """--include-commands replays the command keys as well, and says which of them command motion."""
    plan = plan_replay(RECORDED, recorded_ns="bed3", target_ns="", include_commands=True)
    assert plan.withheld == () and len(plan.publish) == len(RECORDED)
    assert plan.publish["bed3/robot/trajectory"] == "robot/trajectory"
    assert plan.published_commands() == [
        "planner/control",
        "robot/trajectory",
        "safety/status",
        "safety/trajectory",
        "sim/scene",
    ]
