"""`feeding report` and `feeding render` on what they may be handed: any subset of the keys, a cut file,
someone else's MCAP, an empty one, and files that are no recording at all. Written what can be, a note
for what cannot, never an exception; RecordingError (exit 2) only where there is no recording."""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from common.errors import ConfigError
from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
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
    TrajectoryPoint,
)
from common.recording.core import RecordingError
from services.launcher.__main__ import recorded_frames
from services.report import write_report
from services.report.dashboard import HEIGHT_PX, WIDTH_PX
from services.report.load import EXPECTED, KNOWN, NOTED_IF_MISSING, load_recording

KEYS = Keys()
MOUTH = np.array([-3.7073, -1.8555, 2.4236, -0.568, -5.2781, 1.5708])
MS = 1_000_000
ALL = frozenset(KNOWN)

NEEDS = {  # metric -> the keys it is computed from
    "total_time_s": {"joint_states"},
    "peak_joint_velocity": {"joint_states"},
    "peak_jerk": {"joint_states"},
    "peak_estimated_force": {"safety_status"},
    "mean_estimated_force": {"safety_status"},
    "safety_violations": {"safety_status"},
    "feeding_orientation_deviation": {"joint_states", "sim_status"},
    "lin_line_deviation_mm": {"joint_states", "planner_status"},
    "peak_true_person_force": {"contacts"},
    "ik_calls": {"ik_status"},
    "ik_failures": {"ik_status"},
}


def _messages() -> list[tuple[str, Message, int]]:
    """(short name, message, log time in ms) of 4 s of a run with every key the report and render read."""
    out: list[tuple[str, Message, int]] = []
    q = MOUTH.copy()
    for k in range(400):  # 100 Hz; joint 0 at 0.1 rad/s from 1 s to 3 s, a contact segment in LIN mode
        ms = 10 * k
        moving = 1000 <= ms < 3000
        v = np.zeros(6)
        if moving:
            v[0] = 0.1
            q[0] += 0.1 * 0.01
        js = JointState(
            stamp_ns=ms * MS, seq=k, name=JOINT_NAMES, position=tuple(q), velocity=tuple(v), effort=(0.0,) * 6
        )
        out.append(("joint_states", js, ms))
        person = 7.5 if k == 240 else 0.0
        c = Contacts(
            stamp_ns=ms * MS,
            seq=k,
            person_n=person,
            head_n=person,
            torso_n=0.0,
            arms_n=0.0,
            table_n=0.0,
            other_n=0.0,
            max_n=person,
            max_robot_body="spoon" if person else "",
            max_scene_body="head" if person else "",
            count=1 if person else 0,
        )
        out.append(("contacts", c, ms))
        if k % 2 == 0:
            offset = (-0.02, 0.0, 0.0) if ms >= 2000 else (0.0, 0.0, 0.0)
            out.append(("head", HeadPose(stamp_ns=ms * MS, center=(0.7, 0.0, 0.3), offset=offset), ms))
        if k % 10 == 0:
            i = k // 10
            st = SimStatus(
                stamp_ns=ms * MS,
                real_time_factor=1.0,
                speed=1.0,
                state="executing" if moving else "idle",
                trajectory_id="seg",
                phase="contact" if moving else "none",
                waypoint="at_mouth",
                progress=0.0,
                reason="",
            )
            out.append(("sim_status", st, ms))
            ss = SafetyStatus(
                stamp_ns=ms * MS,
                seq=i,
                state="tripped" if i in (30, 31) else "ok",
                estimator="tracking",
                force_n=float(i % 4),
                filtered_n=float(i % 4),
                threshold_n=25.0,
                phase="contact",
                gain=0.5,
                reason="",
            )
            out.append(("safety_status", ss, ms))
            ps = PlannerStatus(
                stamp_ns=ms * MS,
                state="running" if moving else "idle",
                strategy="hybrid",
                cycle=1,
                cycles=1,
                index=1,
                waypoint="at_mouth",
                phase="contact",
                mode="lin" if moving else "ptp",
                progress=0.0,
                reached=0,
                reached_position_error=0.0,
                reached_orientation_error=0.0,
                reason="",
            )
            out.append(("planner_status", ps, ms))
            percept = PersonPercept(stamp_ns=ms * MS, seq=i, face_visible=False, lost="no_face", confidence=0.0)
            out.append(("person", percept, ms))
        if k % 100 == 0:
            n = k // 100
            ik = IkStatus(
                stamp_ns=ms * MS,
                seq=n,
                calls=5 * n,
                successes=4 * n,
                failures=n,
                rejected=0,
                poses=50 * n,
                fk_calls=0,
                mean_solve_ms=1.5,
                max_solve_ms=4.0,
                last_error="",
            )
            out.append(("ik_status", ik, ms))
        if ms == 1000:
            traj = JointTrajectory(
                id="seg",
                source="planner",
                phase="contact",
                joint_names=JOINT_NAMES,
                points=(TrajectoryPoint(positions=tuple(MOUTH), time_from_start=2.0),),
            )
            out.append(("trajectory", traj, ms))
        if ms == 3000:  # the monitor's hold at its trip, on its own key
            hold = JointTrajectory(
                id="safety-hold-1",
                source="safety",
                phase="hold",
                joint_names=JOINT_NAMES,
                points=(TrajectoryPoint(positions=tuple(q), time_from_start=0.0),),
            )
            out.append(("safety_trajectory", hold, ms))
        if ms == 2400:
            out.append(("scene_command", SceneCommand(hand_center=(0.5, 0.1, 0.6)), ms))
    return out


MESSAGES = _messages()


def recording(path: Path, keys: frozenset[str] = ALL, *, namespace: str = "", finish: bool = True) -> Path:
    """A recording by the recorder's own writer holding only ``keys`` (short names), and an error report."""
    ns = Keys(namespace)
    with open(path, "wb") as f:
        from common.recording.core import McapRecorder

        rec = McapRecorder(f, name=str(path), chunk_size=4096, metadata={"namespace": namespace})
        for name, msg, ms in MESSAGES:
            if name in keys:
                rec.write(ns.join(KNOWN[name]), msg.encode(), 10**18 + ms * MS)
        if finish:
            rec.finish()
    return path


def metrics_of(out: Path) -> dict[str, dict]:
    data = json.loads((out / "metrics.json").read_text())
    return {m["key"]: m for m in data["metrics"]}


def assert_report_written(out: Path) -> dict[str, dict]:
    head = (out / "dashboard.png").read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and struct.unpack(">II", head[16:24]) == (WIDTH_PX, HEIGHT_PX)
    assert (out / "metrics.md").read_text().startswith("# Metrics:")
    return metrics_of(out)


def test_every_key_read_has_its_message_type_and_a_message_here() -> None:
    """The loader knows the type of every key it reads, and this module's recording holds every one of them."""
    assert set(EXPECTED) == set(KNOWN)
    assert {name for name, _, _ in MESSAGES} == set(KNOWN)


SUBSETS = (
    [pytest.param(frozenset({k}), id=f"only-{k}") for k in sorted(ALL)]
    + [pytest.param(ALL - {k}, id=f"without-{k}") for k in sorted(ALL)]
    + [pytest.param(ALL, id="all")]
)


@pytest.mark.parametrize("keys", SUBSETS)
def test_any_subset_of_the_keys_gives_a_report_with_a_note_per_missing_figure(
    keys: frozenset[str], tmp_path: Path
) -> None:
    """Each metric has a value exactly when its keys are recorded, else a note; each missing key is noted."""
    path = recording(tmp_path / "run.mcap", keys)
    out, rep = write_report(path, tmp_path / "report")
    m = assert_report_written(out)
    for metric, needs in NEEDS.items():
        if needs <= keys:
            assert m[metric]["value"] is not None, (metric, m[metric])
        else:
            assert m[metric]["value"] is None and m[metric]["note"], (metric, m[metric])
    for name in NOTED_IF_MISSING:
        assert any(f"no {KNOWN[name]} in the recording" in n for n in rep.notes) == (name not in keys)
    assert not [n for n in rep.notes if "could not" in n or "skipped" in n]  # nothing was unreadable


@pytest.mark.parametrize("keys", SUBSETS)
def test_any_subset_with_joint_states_renders_and_says_what_it_lacks(keys: frozenset[str], tmp_path: Path) -> None:
    """`feeding render --at` draws whenever joint states are recorded, notes a missing head, else refuses."""
    path = recording(tmp_path / "run.mcap", keys)
    if "joint_states" not in keys:
        with pytest.raises(ConfigError, match="holds no robot/joint_states to draw"):
            recorded_frames(path, at=[2.5], strip=0)
        return
    frames, notes = recorded_frames(path, at=[2.5, 99.0], strip=0)
    assert [label for label, _ in frames] == ["t0002.500"]
    assert frames[0][1].q[0] == pytest.approx(MOUTH[0] + 0.15, abs=1e-3)
    assert any("no sim/truth/head" in n for n in notes) == ("head" not in keys)
    assert any(n.startswith("not drawn: t = 99 s") for n in notes)
    if "head" in keys:
        assert frames[0][1].head_offset is not None and frames[0][1].head_offset[0] == pytest.approx(-0.02)


@pytest.mark.parametrize("fraction", [0.0, 0.001, 0.1, 0.5, 0.9, 0.999])
def test_a_recording_cut_anywhere_gives_a_report_of_what_is_intact(fraction: float, tmp_path: Path) -> None:
    """A recording cut at any byte (a kill, a copy cut short) gives a report noting the cut, from what is intact."""
    whole = recording(tmp_path / "whole.mcap").read_bytes()
    path = tmp_path / "cut.mcap"
    path.write_bytes(whole[: max(1, int(len(whole) * fraction))])
    out, rep = write_report(path, tmp_path / "report")
    m = assert_report_written(out)
    assert any("not finished" in n for n in rep.notes) and any("reading stopped" in n for n in rep.notes)
    if fraction >= 0.5:
        assert m["peak_joint_velocity"]["value"] == pytest.approx(0.1)
    if fraction < 0.01:
        assert any("holds no messages" in n for n in rep.notes)


def test_an_unfinished_recording_whose_writer_never_closed_it_is_read(tmp_path: Path) -> None:
    """A recording whose writer was killed between chunks (no summary, no footer) is read in full."""
    path = recording(tmp_path / "run.mcap", finish=False)
    out, rep = write_report(path, tmp_path / "report")
    assert metrics_of(out)["peak_joint_velocity"]["value"] == pytest.approx(0.1)
    assert any("not finished" in n for n in rep.notes)


def test_a_finished_recording_with_a_corrupt_chunk_is_read_up_to_it(tmp_path: Path) -> None:
    """Flipped bytes inside a chunk of a finished file: read record by record up to that chunk, with notes."""
    whole = recording(tmp_path / "whole.mcap")
    with open(whole, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    bad = chunks[len(chunks) // 2]
    data = bytearray(whole.read_bytes())
    mid = bad.chunk_start_offset + bad.chunk_length // 2
    data[mid : mid + 64] = bytes(b ^ 0xFF for b in data[mid : mid + 64])
    path = tmp_path / "corrupt.mcap"
    path.write_bytes(bytes(data))
    out, rep = write_report(path, tmp_path / "report")
    m = assert_report_written(out)
    assert any("index or chunks could not be read" in n for n in rep.notes)
    assert any(n.startswith("reading stopped: a corrupt chunk") for n in rep.notes)
    assert m["peak_joint_velocity"]["value"] is not None  # the chunks before it were read


def test_an_empty_mcap_gives_a_report_saying_it_holds_nothing(tmp_path: Path) -> None:
    """A valid MCAP with no messages: every figure missing, each with a note, and the file said to be empty."""
    path = tmp_path / "empty.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    out, rep = write_report(path, tmp_path / "report")
    m = assert_report_written(out)
    assert all(v["value"] is None and v["note"] for v in m.values())
    assert "the recording holds no messages" in rep.notes


def foreign(path: Path, *, compression: CompressionType = CompressionType.ZSTD) -> Path:
    """An MCAP by another tool: JSON poses, a protobuf-ish and a JSON channel on the stack's joint-state key."""
    with open(path, "wb") as f:
        w = Writer(f, compression=compression)
        w.start(profile="", library="someone else")
        pose = w.register_schema(name="geometry.Pose", encoding="jsonschema", data=b'{"type": "object"}')
        proto = w.register_schema(name="other.JointState", encoding="protobuf", data=b"\x0a\x00")
        c_pose = w.register_channel(topic="/pose", message_encoding="json", schema_id=pose)
        c_json = w.register_channel(topic=KEYS.joint_states, message_encoding="json", schema_id=pose)
        c_proto = w.register_channel(topic=KEYS.joint_states, message_encoding="protobuf", schema_id=proto)
        for i in range(20):
            w.add_message(c_pose, log_time=i, publish_time=i, data=json.dumps({"x": i}).encode())
            w.add_message(c_json, log_time=i, publish_time=i, data=json.dumps({"position": [0.0] * 6}).encode())
            w.add_message(c_proto, log_time=i, publish_time=i, data=b"\x08\x01\x12\x02\x00\x00")
        w.finish()
    return path


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
def test_a_foreign_mcap_gives_a_report_naming_what_it_holds(compression: CompressionType, tmp_path: Path) -> None:
    """Someone else's MCAP: a report of missing figures that names its channels and the encodings not read."""
    path = foreign(tmp_path / "foreign.mcap", compression=compression)
    out, rep = write_report(path, tmp_path / "report")
    m = assert_report_written(out)
    assert all(v["value"] is None for v in m.values())
    held = next(n for n in rep.notes if n.startswith("none of the stack's keys could be read"))
    assert "/pose (json): 20 messages" in held and "robot/joint_states (protobuf): 20 messages" in held
    assert any(n.startswith("robot/joint_states is recorded only as") and "protobuf" in n for n in rep.notes)
    with pytest.raises(ConfigError, match="holds no robot/joint_states to draw"):
        recorded_frames(path, at=[0.0], strip=0)


def test_a_key_kept_only_as_its_json_copy_is_read_from_it(tmp_path: Path) -> None:
    """A file holding only the recorder's JSON copies (msgpack channels stripped) still gives the figures."""
    src = recording(tmp_path / "run.mcap", frozenset({"joint_states", "safety_status"}))
    path = tmp_path / "json_only.mcap"
    with open(src, "rb") as f_in, open(path, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(f_out)
        w.start()
        ids: dict[int, int] = {}
        for schema, channel, m in reader.iter_messages():
            if channel.message_encoding != "json":
                continue
            if channel.id not in ids:
                assert schema is not None
                sid = w.register_schema(name=schema.name, encoding=schema.encoding, data=schema.data)
                ids[channel.id] = w.register_channel(topic=channel.topic, message_encoding="json", schema_id=sid)
            w.add_message(ids[channel.id], log_time=m.log_time, publish_time=m.publish_time, data=m.data)
        w.finish()
    out, rep = write_report(path, tmp_path / "report")
    m = metrics_of(out)
    assert m["peak_joint_velocity"]["value"] == pytest.approx(0.1) and m["safety_violations"]["value"] == 1
    assert any(n.startswith("read from the JSON copies") and "robot/joint_states/json" in n for n in rep.notes)


def test_undecodable_and_mistyped_payloads_are_counted_and_skipped(tmp_path: Path) -> None:
    """Garbage bytes and a message of the wrong type on a key are skipped with a note each; the rest is read."""
    path = tmp_path / "run.mcap"
    from common.recording.core import McapRecorder

    with open(path, "wb") as f:
        rec = McapRecorder(f, name=str(path))
        for name, msg, ms in MESSAGES:
            if name == "joint_states":
                rec.write(KEYS.joint_states, msg.encode(), 10**18 + ms * MS)
            if name == "sim_status":
                rec.write(KEYS.joint_states, msg.encode(), 10**18 + ms * MS + 1)  # the wrong type on the key
        for i in range(3):
            rec.write(KEYS.safety_status, b"\xc1 not msgpack", 10**18 + i)
        rec.finish()
    out, rep = write_report(path, tmp_path / "report")
    assert metrics_of(out)["peak_joint_velocity"]["value"] == pytest.approx(0.1)
    assert any(n.startswith("3 recorded payloads could not be decoded") and "safety/status (3)" in n for n in rep.notes)
    assert "40 messages on robot/joint_states were SimStatus, not JointState: skipped" in rep.notes


def test_two_namespaces_read_the_larger_and_name_the_other(tmp_path: Path) -> None:
    """Keys of two robots in one file: the one with more messages is read, the other named in a note."""
    path = tmp_path / "run.mcap"
    from common.recording.core import McapRecorder

    with open(path, "wb") as f:
        rec = McapRecorder(f, name=str(path))
        for name, msg, ms in MESSAGES:
            if name == "joint_states":
                rec.write(Keys("bed3").joint_states, msg.encode(), 10**18 + ms * MS)
            elif name == "safety_status":
                rec.write(Keys("bed3").safety_status, msg.encode(), 10**18 + ms * MS)
                rec.write(Keys("bed4").joint_states, MESSAGES[0][1].encode(), 10**18 + ms * MS)
        rec.finish()
    loaded = load_recording(path)
    assert len(loaded.get("joint_states")) == 400 and len(loaded.get("safety_status")) == 40
    assert "the recording holds keys of several namespaces: read 'bed3', left out 'bed4'" in loaded.notes


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (None, "no such file"),
        (b"", "is empty (0 bytes)"),
        (b"hello, this is not a recording\n", "is not an MCAP file"),
        (b"PK\x03\x04" + bytes(100), "is not an MCAP file"),
        ("dir", "is not a file"),
    ],
    ids=["missing", "zero-bytes", "text", "zip", "directory"],
)
def test_no_recording_at_all_is_refused_and_nothing_is_written(
    content: bytes | str | None, reason: str, tmp_path: Path
) -> None:
    """A path that holds no MCAP at all: RecordingError naming it and why (the CLI's exit 2), no report written."""
    path = tmp_path / "run.mcap"
    if content == "dir":
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    with pytest.raises(RecordingError, match=re.escape(reason)) as exc:
        write_report(path, tmp_path / "report")
    assert str(path) in str(exc.value)
    assert not (tmp_path / "report").exists()
    with pytest.raises(RecordingError, match=re.escape(reason)):
        recorded_frames(path, at=[1.0], strip=0)
