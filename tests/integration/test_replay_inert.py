"""`feeding replay` beside a live sim: by default it moves nothing and leaves the sim's gate as it was.

The recording holds what moved the arm in the reported incident: a trajectory, the ok heartbeats
that armed the sim's gate, a scene command, and the joint states, statuses and head poses around
them. It is written with the recorder's own writer, starting at the live sim's pose, so the same
file replayed with ``--include-commands`` does move the arm (the last test: the harness sees it).

The sim is a bare one (``--no-require-safety``), as in the incident: it executes any trajectory
while its gate is disarmed, and a motion the test sends afterwards is accepted only if nothing
armed or closed the gate meanwhile, so the gate is read off the bus.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.errors import FeedingError
from common.keys import REPLAY_NAMESPACE, Keys
from common.messages import (
    JOINT_NAMES,
    HeadPose,
    JointState,
    JointTrajectory,
    Message,
    SafetyStatus,
    SceneCommand,
    SimStatus,
    TrajectoryPoint,
    decode_any,
)
from common.recording.core import McapRecorder
from tests.integration.conftest import wait_alive
from tests.integration.test_safety import real_time_sim
from tests.support import ServiceProcess, free_port, open_zenoh, wait_for

pytestmark = pytest.mark.integration

LIVE = Keys()  # the sim's namespace, and the one recorded (as `make demo` records)
REPLAYED = Keys(REPLAY_NAMESPACE)
RECORDED_MOVE = "recorded-move"
MOVE_RAD = 0.5  # the recorded trajectory turns joint 0 this far
STILL_RAD = 2e-3  # an idle sim holds its joints within this
PROBE_RAD = 0.1  # the test's own motion: beyond the sim's 0.05 rad start tolerance, so never taken for a hold
T0_NS = 1_800_000_000_000_000_000  # log times: wall clock ns, as the recorder writes them
MS = 1_000_000


@dataclass(frozen=True)
class Heard:
    t: float  # time.monotonic() on arrival
    key: str
    payload: bytes
    msg: Message | None


class Ear:
    """Every sample on a key expression, with arrival time, key, bytes and the decoded message."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._heard: list[Heard] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        try:
            msg: Message | None = decode_any(payload)
        except FeedingError:
            msg = None
        with self._lock:
            self._heard.append(Heard(time.monotonic(), str(sample.key_expr), payload, msg))

    def since(self, t0: float) -> list[Heard]:
        with self._lock:
            return [h for h in self._heard if h.t >= t0]

    def close(self) -> None:
        self._sub.undeclare()


@pytest.fixture(scope="module")
def sim(hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """A bare sim at real time: no monitor, its gate disarmed, so it executes whatever trajectory reaches it."""
    yield from real_time_sim(hub, logdir, "--no-require-safety")


@pytest.fixture(scope="module")
def tap() -> str:
    """Where the test's own session listens, for the replays to link to directly."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture(scope="module")
def bus(hub: str, tap: str) -> Iterator[zenoh.Session]:
    """The test's session, linked to the sim's hub and listening on ``tap``. A replay that met the test only
    through a link found by gossip lost its first messages on a busy machine (seen here): it connects to both."""
    session = open_zenoh("peer", connect=(hub,), listen=(tap,))
    try:
        yield session
    finally:
        session.close()


@pytest.fixture(scope="module")
def ear(sim: ServiceProcess, bus: zenoh.Session) -> Iterator[Ear]:
    """Everything on the bus, from the sim's first joint states on."""
    e = Ear(bus, "**")
    try:
        wait_alive(sim, lambda: live_states(e, 0.0, set()), 60, "the sim's joint states")
        yield e
    finally:
        e.close()


def live_states(ear: Ear, t0: float, recorded: set[bytes]) -> list[JointState]:
    """The sim's own joint states since ``t0`` (replayed ones carry recorded bytes and are left out)."""
    return [
        h.msg
        for h in ear.since(t0)
        if h.key == LIVE.joint_states and isinstance(h.msg, JointState) and h.payload not in recorded
    ]


def q_now(ear: Ear) -> np.ndarray:
    states = live_states(ear, 0.0, set())
    return np.array(states[-1].position)


@dataclass(frozen=True)
class Recording:
    path: Path
    payloads: set[bytes]  # every recorded payload
    observations: int  # recorded messages on keys that neither command nor gate motion


def _write_recording(path: Path, q0: np.ndarray) -> Recording:
    """2 s of a run starting at ``q0``: heartbeats at 50 Hz, a scene command at 0.2 s, a 1 s move at 0.3 s."""
    payloads: set[bytes] = set()
    observations = 0
    target = q0.copy()
    target[0] += MOVE_RAD
    with open(path, "wb") as f:
        rec = McapRecorder(f, name=str(path), metadata={"namespace": LIVE.namespace, "keys": LIVE.everything})

        def put(key: str, msg: Message, at_ms: int) -> None:
            nonlocal observations
            data = msg.encode()
            payloads.add(data)
            observations += not Keys.is_command(key)
            rec.write(key, data, T0_NS + at_ms * MS)

        for k in range(500):  # 250 Hz of joint states along the recorded move, as the sim published them
            ms = 4 * k
            s = float(np.clip((ms - 300) / 1000, 0.0, 1.0))
            q = q0 + s * (target - q0)
            js = JointState(
                stamp_ns=10_000 * MS + ms * MS,
                seq=100_000 + k,
                name=JOINT_NAMES,
                position=tuple(q),
                velocity=(0.0,) * 6,
                effort=(0.0,) * 6,
            )
            put(LIVE.joint_states, js, ms)
            head = HeadPose(
                stamp_ns=js.stamp_ns,
                center=(0.72, 0.0, 0.3),
                offset=(0.05, 0.0, 0.0) if ms >= 200 else (0.0, 0.0, 0.0),
            )
            put(LIVE.truth_head, head, ms)
            if k % 5 == 0:  # heartbeats and statuses at 50 Hz
                ok = SafetyStatus(
                    stamp_ns=js.stamp_ns,
                    seq=k // 5,
                    state="ok",
                    estimator="tracking",
                    force_n=0.0,
                    filtered_n=0.0,
                    threshold_n=6.0,
                    phase="transport",
                    gain=1.0,
                    reason="",
                )
                put(LIVE.safety_status, ok, ms)
                moving = 300 <= ms < 1300
                st = SimStatus(
                    stamp_ns=js.stamp_ns,
                    real_time_factor=1.0,
                    speed=1.0,
                    state="executing" if moving else "idle",
                    trajectory_id="recorded-status",
                    phase="transport" if moving else "none",
                    waypoint="",
                    progress=0.0,
                    reason="",
                )
                put(LIVE.sim_status, st, ms)
            if ms == 200:
                put(LIVE.scene_command, SceneCommand(head_offset=(0.05, 0.0, 0.0)), ms)
            if ms == 300:
                move = JointTrajectory(
                    id=RECORDED_MOVE,
                    source="planner",
                    phase="transport",
                    joint_names=JOINT_NAMES,
                    points=(TrajectoryPoint(positions=tuple(target), velocities=(0.0,) * 6, time_from_start=1.0),),
                )
                put(LIVE.trajectory, move, ms)
        rec.finish()
    return Recording(path, payloads, observations)


@pytest.fixture(scope="module")
def recording(ear: Ear, tmp_path_factory: pytest.TempPathFactory) -> Recording:
    return _write_recording(tmp_path_factory.mktemp("replay_inert") / "run.mcap", q_now(ear))


def run_replay(connect: tuple[str, ...], logdir: Path, rec: Recording, name: str, *extra: str) -> ServiceProcess:
    """Replay ``rec`` to its end (waiting for a subscriber on every key first); returns the exited process."""
    args = [str(rec.path), *(a for e in connect for a in ("--connect", e)), "--wait-subscribers", "10", *extra]
    proc = ServiceProcess("services.recorder.replay", args, logdir, name=name)
    try:
        assert proc.proc.wait(timeout=60) == 0, proc.log()
    finally:
        proc.stop()
    return proc


def wait_sim_time(sim: ServiceProcess, ear: Ear, recorded: set[bytes], seconds: float) -> None:
    """Wait until the sim has published ``seconds`` of sim time more than its latest joint state now."""
    start = live_states(ear, 0.0, recorded)[-1].stamp_ns
    wait_alive(
        sim,
        lambda: (s := live_states(ear, 0.0, recorded)) and s[-1].stamp_ns >= start + seconds * 1e9,
        30,
        f"{seconds} s of sim time",
    )


def probe(sim: ServiceProcess, bus: zenoh.Session, ear: Ear, recorded: set[bytes]) -> SimStatus:
    """Send a small motion of the test's own; the sim's status about it (accepted, or refused and why)."""
    q = q_now(ear)
    q[1] += PROBE_RAD
    ident = f"probe-{time.monotonic_ns()}"
    traj = JointTrajectory(
        id=ident,
        source="test",
        phase="transport",
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(q), velocities=(0.0,) * 6, time_from_start=0.5),),
    )
    t0 = time.monotonic()
    bus.put(LIVE.trajectory, traj.encode())

    def answer() -> SimStatus | None:
        for h in ear.since(t0):
            if h.key == LIVE.sim_status and isinstance(h.msg, SimStatus) and h.msg.trajectory_id == ident:
                return h.msg
        return None

    status: SimStatus = wait_alive(sim, answer, 20, f"the sim's answer to {ident}")
    return status


def settle(sim: ServiceProcess, ear: Ear) -> None:
    """Wait until the sim reports no motion under way (a probe's included)."""
    t0 = time.monotonic()
    wait_alive(
        sim,
        lambda: any(
            h.key == LIVE.sim_status and isinstance(h.msg, SimStatus) and h.msg.state != "executing"
            for h in ear.since(t0)
        ),
        10,
        "the sim done moving",
    )


def test_default_replay_moves_nothing_and_leaves_the_gate_as_it_was(
    sim: ServiceProcess, bus: zenoh.Session, ear: Ear, recording: Recording, hub: str, tap: str, logdir: Path
) -> None:
    """A default replay of trajectories and heartbeats beside a bare sim: still arm, still head, gate as it was."""
    q_before = q_now(ear)
    t0 = time.monotonic()
    proc = run_replay((hub, tap), logdir, recording, "replay_default")
    wait_sim_time(sim, ear, recording.payloads, 0.5)  # the recorded move would have started 1.7 s before the end

    def under_replay() -> list[Heard]:
        return [h for h in ear.since(t0) if h.key.startswith(REPLAYED.namespace + "/")]

    wait_for(lambda: len(under_replay()) >= recording.observations, 20, "every observation under replay/")
    heard = ear.since(t0)
    replayed = under_replay()
    assert len(replayed) == recording.observations
    assert not [h.key for h in replayed if Keys.is_command(h.key)]
    on_live = [h.key for h in heard if not h.key.startswith(REPLAYED.namespace + "/")]
    assert not [k for k in on_live if Keys.is_command(k)], "nothing at all on the live command keys"
    leaked = {h.key for h in heard if h.payload in recording.payloads and not h.key.startswith(REPLAYED.namespace)}
    assert not leaked, f"recorded messages on live keys: {leaked}"
    assert "not replaying 3 keys that command or gate motion" in proc.log()

    states = live_states(ear, t0, recording.payloads)
    assert len(states) > 250  # a second or more of the sim's own joint states over the replay
    drift = max(float(np.abs(np.array(s.position) - q_before).max()) for s in states)
    assert drift < STILL_RAD, f"the arm moved {drift:.4f} rad"
    statuses = [h.msg for h in heard if h.key == LIVE.sim_status and isinstance(h.msg, SimStatus)]
    live_statuses = [s for s in statuses if s.trajectory_id != "recorded-status"]
    assert live_statuses and all(s.state != "executing" for s in live_statuses)
    assert not [s for s in statuses if s.trajectory_id == RECORDED_MOVE]
    heads = [
        h.msg
        for h in heard
        if h.key == LIVE.truth_head and isinstance(h.msg, HeadPose) and h.payload not in recording.payloads
    ]
    assert heads and max(float(np.abs(h.offset).max()) for h in heads) < 1e-9, "the head moved"

    answer = probe(sim, bus, ear, recording.payloads)  # armed by a heartbeat, its silence since would refuse it
    assert answer.state == "executing", answer


def test_include_commands_replays_the_incident(
    sim: ServiceProcess, bus: zenoh.Session, ear: Ear, recording: Recording, hub: str, tap: str, logdir: Path
) -> None:
    """With --include-commands onto the live namespace the same file moves the arm as recorded, with a warning."""
    q_before = q_now(ear)
    t0 = time.monotonic()
    proc = run_replay((hub, tap), logdir, recording, "replay_commands", "--include-commands", "--namespace", "")
    wait_sim_time(sim, ear, recording.payloads, 0.5)

    assert "WARNING" in proc.log() and "--include-commands: publishing keys that command or gate motion" in proc.log()
    heard = ear.since(t0)
    executed = [
        h.msg
        for h in heard
        if h.key == LIVE.sim_status and isinstance(h.msg, SimStatus) and h.msg.trajectory_id == RECORDED_MOVE
    ]
    assert executed and executed[0].state == "executing", executed[:1]
    moved = max(abs(s.position[0] - q_before[0]) for s in live_states(ear, t0, recording.payloads))
    assert moved > 0.8 * MOVE_RAD, f"joint 0 moved only {moved:.3f} rad"


# --------------------------------------------------------------------------- beside a live monitor


@pytest.fixture(scope="module")
def monitor(sim: ServiceProcess, bus: zenoh.Session, ear: Ear, hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """The safety service on the sim, once its ok has armed the gate (a motion of the test's is accepted)."""
    proc = ServiceProcess("services.safety", ["--connect", hub], logdir, name="safety")
    try:
        t0 = time.monotonic()
        wait_alive(proc, lambda: any(s.state == "ok" for s in safety_states(ear, t0)), 60, "safety ok")
        wait_alive(proc, lambda: open_gate(sim, bus, ear), 60, "the gate open to motion")
        settle(sim, ear)
        yield proc
    finally:
        proc.stop()


def open_gate(sim: ServiceProcess, bus: zenoh.Session, ear: Ear) -> bool:
    """True once a motion of the test's is accepted; a refusal asks the monitor for a reset first (a monitor
    that faulted at start-up on a busy machine leaves the gate closed until it grants one)."""
    if probe(sim, bus, ear, set()).state == "executing":
        return True
    list(bus.get(LIVE.safety_reset, timeout=5.0))
    return False


def safety_states(ear: Ear, t0: float) -> list[SafetyStatus]:
    return [h.msg for h in ear.since(t0) if h.key == LIVE.safety_status and isinstance(h.msg, SafetyStatus)]


def test_default_replay_beside_a_live_monitor_leaves_it_ok_and_the_gate_open(
    sim: ServiceProcess,
    bus: zenoh.Session,
    ear: Ear,
    recording: Recording,
    monitor: ServiceProcess,
    hub: str,
    tap: str,
    logdir: Path,
) -> None:
    """Beside a sim and its live safety monitor a default replay leaves the monitor ok, the gate open, the arm still."""
    q_before = q_now(ear)
    t0 = time.monotonic()
    run_replay((hub, tap), logdir, recording, "replay_monitor")
    wait_sim_time(sim, ear, recording.payloads, 0.5)

    live = [s for s in safety_states(ear, t0) if s.instance]  # the recorded heartbeats name no instance
    assert live and all(s.state == "ok" for s in live), [s.reason for s in live if s.state != "ok"][:1]
    drift = max(float(np.abs(np.array(s.position) - q_before).max()) for s in live_states(ear, t0, recording.payloads))
    assert drift < STILL_RAD, f"the arm moved {drift:.4f} rad"
    answer = probe(sim, bus, ear, recording.payloads)
    assert answer.state == "executing", answer


def test_include_commands_beside_a_live_monitor_closes_the_gate(
    sim: ServiceProcess,
    bus: zenoh.Session,
    ear: Ear,
    recording: Recording,
    monitor: ServiceProcess,
    hub: str,
    tap: str,
    logdir: Path,
) -> None:
    """The control: the same file with --include-commands onto the live keys closes the sim's gate (recorded
    heartbeats are not the live monitor's), so the probe above would have seen a leak."""
    run_replay((hub, tap), logdir, recording, "replay_monitor_commands", "--include-commands", "--namespace", "")
    answer = probe(sim, bus, ear, recording.payloads)
    assert answer.state == "rejected" and "refused by the safety gate (lost)" in answer.reason, answer
