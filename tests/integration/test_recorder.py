"""feeding-recorder and feeding replay as real processes on a real Zenoh bus (loopback).

The test's own session listens; the services connect to it. Readiness is a condition, never a
sleep: the test publishes warm-up messages until one of them is in the recording on disk (chunks
are flushed within 0.2 s), and only the burst published after that is counted exactly.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader

from common.keys import REPLAY_NAMESPACE, Keys
from common.messages import JOINT_NAMES, ErrorReport, JointState, decode_any
from common.recording.files import RecordedMessage, read_cut_messages, read_messages
from tests.support import (
    REPO,
    Collector,
    ServiceProcess,
    free_port,
    open_listening_session,
    wait_for,
)

pytestmark = pytest.mark.integration

NS = "rectest"
KEYS = Keys(NS)
RATE_HZ = 500.0
BURST = 2000  # messages counted exactly at full rate
KILL_BURST = 1000


def joint_state(seq: int) -> JointState:
    q = [0.001 * seq + 0.1 * j for j in range(6)]
    return JointState(
        stamp_ns=2_000_000 * seq,
        seq=seq,
        name=JOINT_NAMES,
        position=q,
        velocity=[0.5] * 6,
        effort=[1.0, -2.0, 3.0, 0.0, 0.1, 0.2],
    )


@dataclass
class Bus:
    endpoint: str
    session: zenoh.Session


@pytest.fixture(scope="module")
def bus() -> Iterator[Bus]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_listening_session(endpoint)
    try:
        yield Bus(endpoint, session)
    finally:
        session.close()


def zenoh_args(bus: Bus) -> list[str]:
    return ["--connect", bus.endpoint, "--listen", f"tcp/127.0.0.1:{free_port()}"]


def start_recorder(bus: Bus, output: Path, log_dir: Path, name: str) -> ServiceProcess:
    args = ["--namespace", NS, "--output", str(output), "--no-3d", *zenoh_args(bus)]  # raw + JSON only
    return ServiceProcess("services.recorder", args, log_dir, name=name)


def log_of(proc: ServiceProcess) -> str:
    """The service's output so far, also after stop() closed its log."""
    return proc.log_path.read_text(errors="replace")


def on_disk(path: Path) -> list[RecordedMessage]:
    """What a reader sees in the (growing or cut) file right now."""
    if not path.exists():
        return []
    with open(path, "rb") as f:
        return read_cut_messages(f)


def seqs(messages: list[RecordedMessage], topic: str) -> list[int]:
    return [JointState.decode(m.data).seq for m in messages if m.topic == topic]


def decode_json_seq(m: RecordedMessage) -> int:
    return int(json.loads(m.data)["seq"])


class Feeder:
    """Publishes numbered JointStates on one key, reliable with BLOCK congestion control."""

    def __init__(self, session: zenoh.Session, key: str, first_seq: int = 0) -> None:
        self.key = key
        self.seq = first_seq
        self._pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)

    def put(self) -> int:
        self._pub.put(joint_state(self.seq).encode())
        self.seq += 1
        return self.seq - 1

    def warm_up(self, path: Path, proc: ServiceProcess, timeout: float = 20.0) -> None:
        """Publish every 20 ms until one of these is recorded: from then on nothing is missed."""
        first = self.seq
        deadline = time.monotonic() + timeout
        next_check = 0.0
        while True:
            assert proc.alive(), f"recorder exited early:\n{log_of(proc)}"
            self.put()
            now = time.monotonic()
            if now >= next_check:
                if any(s >= first for s in seqs(on_disk(path), self.key)):
                    return
                next_check = now + 0.1
            if now > deadline:
                raise AssertionError(f"recorder recorded nothing in {timeout} s:\n{log_of(proc)}")
            time.sleep(0.02)  # pacing the warm-up, not synchronisation

    def burst(self, n: int, hz: float, *, also: zenoh.Publisher | None = None) -> range:
        """Publish ``n`` messages paced at ``hz``; every 10th step also puts on ``also``."""
        start_seq = self.seq
        t_next = time.monotonic()
        for i in range(n):
            self.put()
            if also is not None and i % 10 == 0:
                also.put(joint_state(i).encode())
            t_next += 1.0 / hz
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing the publisher at hz
        return range(start_seq, self.seq)


def stop_and_time(proc: ServiceProcess, sig: int = signal.SIGINT) -> tuple[int, float]:
    """Send ``sig``; returns the exit code and the seconds from signal to exit."""
    t0 = time.monotonic()
    proc.signal(sig)
    rc = proc.proc.wait(timeout=10)
    return rc, time.monotonic() - t0


# --------------------------------------------------------------------------- full rate, SIGINT


@dataclass
class FullRate:
    path: Path
    burst: range
    rc: int
    stop_s: float
    log: str


@pytest.fixture(scope="module")
def full_rate(bus: Bus, tmp_path_factory: pytest.TempPathFactory) -> FullRate:
    d = tmp_path_factory.mktemp("full_rate")
    path = d / "run.mcap"
    rec = start_recorder(bus, path, d, "recorder")
    try:
        feeder = Feeder(bus.session, KEYS.joint_states)
        other = bus.session.declare_publisher(Keys("otherns").joint_states)
        feeder.warm_up(path, rec)
        burst = feeder.burst(BURST, RATE_HZ, also=other)
        wait_for(
            lambda: burst[-1] in seqs(on_disk(path), KEYS.joint_states),
            10,
            "the last message on disk",
        )
        rc, stop_s = stop_and_time(rec)
    finally:
        rec.stop()
    return FullRate(path, burst, rc, stop_s, log_of(rec))


def test_sigint_ends_recorder_within_a_second(full_rate: FullRate) -> None:
    """SIGINT makes the recorder finish its file, close its session and exit 0 within 1 s."""
    assert full_rate.rc == 0, full_rate.log
    assert full_rate.stop_s < 1.0, f"took {full_rate.stop_s:.2f} s"


def test_sigint_leaves_a_file_the_default_reader_opens(full_rate: FullRate) -> None:
    """After SIGINT, mcap's make_reader (CRCs checked) reads an indexed file in small chunks."""
    with open(full_rate.path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n = sum(1 for _ in reader.iter_messages())
    assert n == summary.statistics.message_count > 2 * BURST
    assert summary.statistics.chunk_count > 10  # 32 KiB / 0.2 s chunks, not one 1 MiB chunk


def test_every_message_published_at_full_rate_is_recorded(full_rate: FullRate) -> None:
    """All BURST messages sent at 500 Hz once the recorder was ready are recorded, in order."""
    messages = list(read_messages(full_rate.path))
    raw = [s for s in seqs(messages, KEYS.joint_states) if s >= full_rate.burst.start]
    json_copies = [decode_json_seq(m) for m in messages if m.topic == KEYS.joint_states + "/json"]
    assert raw == list(full_rate.burst)
    assert [s for s in json_copies if s >= full_rate.burst.start] == list(full_rate.burst)


def test_json_copy_matches_msgpack_bytes(full_rate: FullRate) -> None:
    """Each msgpack message has a JSON twin with the same times and the same content."""
    messages = list(read_messages(full_rate.path))
    raw = [m for m in messages if m.message_encoding == "msgpack"]
    js = [m for m in messages if m.message_encoding == "json"]
    assert len(raw) == len(js)
    for r, j in zip(raw, js, strict=True):
        msg = decode_any(r.data)
        assert j.topic == r.topic + "/json" and j.schema_name == "JointState"
        assert json.loads(j.data) == msg.to_dict()
        assert (j.log_time_ns, j.publish_time_ns) == (r.log_time_ns, r.publish_time_ns)
        assert r.publish_time_ns == msg.stamp_ns  # type: ignore[attr-defined]


def test_records_only_its_own_namespace(full_rate: FullRate) -> None:
    """Keys of another namespace published meanwhile are not recorded."""
    topics = {m.topic for m in read_messages(full_rate.path)}
    assert topics == {KEYS.joint_states, KEYS.joint_states + "/json"}


# --------------------------------------------------------------------------- SIGKILL, recovery


@dataclass
class Killed:
    cut: Path  # a pristine copy of the file as the kill left it
    burst: range  # seqs published after the recorder was ready; the kill came right after
    dir: Path


@pytest.fixture(scope="module")
def killed(bus: Bus, tmp_path_factory: pytest.TempPathFactory) -> Killed:
    d = tmp_path_factory.mktemp("killed")
    path = d / "run.mcap"
    key = KEYS.joint_states
    rec = start_recorder(bus, path, d, "killed")
    try:
        feeder = Feeder(bus.session, key)
        feeder.warm_up(path, rec)
        burst = feeder.burst(KILL_BURST, RATE_HZ)
        rc, _ = stop_and_time(rec, signal.SIGKILL)
        assert rc == -signal.SIGKILL
    finally:
        rec.stop()
    pristine = d / "pristine.mcap"
    shutil.copy(path, pristine)
    return Killed(pristine, burst, d)


def copy_of(killed: Killed, name: str) -> Path:
    out = killed.dir / name / "run.mcap"
    out.parent.mkdir()
    shutil.copy(killed.cut, out)
    return out


def test_killed_file_defeats_the_default_reader(killed: Killed) -> None:
    """The premise: mcap's default reader raises on a file cut by SIGKILL."""
    with open(killed.cut, "rb") as f, pytest.raises(McapError):
        list(make_reader(f).iter_messages())


def test_recover_rewrites_a_killed_file_losing_well_under_a_second(killed: Killed) -> None:
    """--recover turns the cut file into an indexed one holding all but < 0.5 s of messages."""
    path = copy_of(killed, "recover")
    out = subprocess.run(
        [sys.executable, "-m", "services.recorder", "--recover", str(path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert f"recovered {path}:" in out.stdout and "original kept as" in out.stdout
    assert path.with_name("run.mcap.cut").read_bytes() == killed.cut.read_bytes()
    recovered = [s for s in seqs(list(read_messages(path)), KEYS.joint_states) if s in killed.burst]
    assert recovered == list(killed.burst[: len(recovered)])  # a prefix, nothing missing inside
    lost = len(killed.burst) - len(recovered)
    print(f"SIGKILL at {RATE_HZ:.0f} Hz lost {lost} messages = {lost / RATE_HZ * 1000:.0f} ms")
    assert 0 <= lost < 0.5 * RATE_HZ


def test_recorder_started_on_a_killed_file_recovers_and_continues_it(bus: Bus, killed: Killed) -> None:
    """A recorder whose --output was cut keeps it as .cut, continues it; SIGTERM finishes it."""
    path = copy_of(killed, "resume")
    rec = start_recorder(bus, path, path.parent, "resume")
    try:
        feeder = Feeder(bus.session, KEYS.joint_states, first_seq=100_000)
        feeder.warm_up(path, rec)
        burst = feeder.burst(50, RATE_HZ)
        wait_for(lambda: burst[-1] in seqs(on_disk(path), KEYS.joint_states), 10, "the last message")
        rc, _ = stop_and_time(rec, signal.SIGTERM)
        assert rc == 0, log_of(rec)
    finally:
        rec.stop()
    assert "was unfinished" in log_of(rec)
    assert path.with_name("run.mcap.cut").read_bytes() == killed.cut.read_bytes()
    got = seqs(list(read_messages(path)), KEYS.joint_states)
    old = [s for s in got if s in killed.burst]
    assert old == list(killed.burst[: len(old)]) and len(killed.burst) - len(old) < 0.5 * RATE_HZ
    assert [s for s in got if s >= burst.start] == list(burst)


# --------------------------------------------------------------------------- write failure


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux /dev/full")
def test_unwritable_output_is_reported_on_the_errors_key(bus: Bus, tmp_path: Path) -> None:
    """A recording that cannot be written is reported as an ErrorReport; the recorder exits 2."""
    errors = Collector(bus.session, KEYS.errors("recorder"))
    try:
        rec = start_recorder(bus, Path("/dev/full"), tmp_path, "full")
        try:
            assert rec.proc.wait(timeout=20) == 2, log_of(rec)
        finally:
            rec.stop()
        report = wait_for(errors.last, 5, "an ErrorReport")
    finally:
        errors.close()
    assert isinstance(report, ErrorReport)
    assert report.service == "recorder" and report.key == KEYS.everything
    assert "No space left on device" in report.reason and "free disk space" in report.reason


# --------------------------------------------------------------------------- replay


class TimedCollector:
    """Keeps (monotonic receive time, key, payload) of every sample on a key expression."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.samples: list[tuple[float, str, bytes]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.samples.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))

    def count(self) -> int:
        with self._lock:
            return len(self.samples)

    def close(self) -> None:
        self._sub.undeclare()


def replay(bus: Bus, path: Path, log_dir: Path, name: str, *extra: str) -> ServiceProcess:
    args = [str(path), "--wait-subscribers", "10", *zenoh_args(bus), *extra]
    return ServiceProcess("services.recorder.replay", args, log_dir, name=name)


def replay_span(bus: Bus, full_rate: FullRate, tmp_path: Path, rate: float, ns: str) -> float:
    """Replay the full-rate recording at ``rate`` into namespace ``ns``; returns its span (s)."""
    expected = [m for m in read_messages(full_rate.path) if m.message_encoding == "msgpack"]
    got = TimedCollector(bus.session, Keys(ns).everything)
    try:
        proc = replay(
            bus,
            full_rate.path,
            tmp_path,
            f"replay{rate:g}",
            "--rate",
            f"{rate:g}",
            "--namespace",
            ns,
        )
        try:
            assert proc.proc.wait(timeout=60) == 0, log_of(proc)
        finally:
            proc.stop()
        wait_for(lambda: got.count() >= len(expected), 10, "every replayed message")
    finally:
        got.close()
    assert [p for _, _, p in got.samples] == [m.data for m in expected]  # exact bytes, in order
    assert {k for _, k, _ in got.samples} == {Keys(ns).joint_states}  # no JSON copies
    return got.samples[-1][0] - got.samples[0][0]


def test_replay_republishes_at_recorded_pace_scaled_by_rate(bus: Bus, full_rate: FullRate, tmp_path: Path) -> None:
    """Replay sends every recorded msgpack message once, in order, over duration/rate."""
    messages = [m for m in read_messages(full_rate.path) if m.message_encoding == "msgpack"]
    recorded_s = (messages[-1].log_time_ns - messages[0].log_time_ns) / 1e9
    slow = replay_span(bus, full_rate, tmp_path, 2.0, NS)
    fast = replay_span(bus, full_rate, tmp_path, 8.0, "bed9")  # and remapped to another namespace
    print(f"recorded {recorded_s:.2f} s; replayed at 2x in {slow:.2f} s, at 8x in {fast:.2f} s")
    assert 0.7 * recorded_s / 2 < slow < 1.5 * recorded_s / 2
    assert 0.7 * recorded_s / 8 < fast < 1.5 * recorded_s / 8 + 0.2
    assert 2.0 < slow / fast < 6.0


def test_sigint_ends_replay_within_a_second(bus: Bus, full_rate: FullRate, tmp_path: Path) -> None:
    """A looping replay (under the default replay namespace) stops within 1 s of SIGINT and exits 0."""
    got = Collector(bus.session, Keys(REPLAY_NAMESPACE).everything)
    try:
        proc = replay(bus, full_rate.path, tmp_path, "loop", "--loop")
        try:
            wait_for(got.count, 20, "the first replayed message")
            rc, stop_s = stop_and_time(proc)
        finally:
            proc.stop()
    finally:
        got.close()
    assert rc == 0, log_of(proc)
    assert stop_s < 1.0, f"took {stop_s:.2f} s"
