"""Sim and recorder together: a trajectory sent over Zenoh is executed and every message lands in the MCAP."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.keys import Keys
from common.messages import JOINT_NAMES, JointState, JointTrajectory, SimStatus, TrajectoryPoint, decode_any
from common.recording.files import read_cut_messages, read_messages
from tests.integration.conftest import wait_alive
from tests.support import Collector, ServiceProcess

pytestmark = pytest.mark.integration
KEYS = Keys()


def on_disk_js(path: Path) -> int:
    if not path.exists():
        return 0
    with open(path, "rb") as f:
        return sum(1 for m in read_cut_messages(f) if m.topic == KEYS.joint_states)


def test_trajectory_executed_and_everything_recorded(
    sim: ServiceProcess, bus: zenoh.Session, hub: str, logdir: Path, tmp_path: Path
) -> None:
    """The MCAP holds every joint state between its first and last (no gap), byte for byte what the
    bus carried, the trajectory the test sent, the sim's status through the motion, and Foxglove's
    typed 3D channels (/tf at 50 Hz, /joint_states, /scene) derived from the joint states."""
    js = Collector(bus, KEYS.joint_states)
    status = Collector(bus, KEYS.sim_status)
    wait_alive(sim, lambda: js.count() > 0, 30, "joint states")
    path = tmp_path / "run.mcap"
    rec = ServiceProcess("services.recorder", ["--connect", hub, "--output", str(path)], logdir, name="rec_stack")
    try:
        wait_alive(rec, lambda: on_disk_js(path) > 0, 30, "the recorder's first joint state on disk")
        q0 = np.array(js.last().position)  # type: ignore[union-attr]
        traj = JointTrajectory(
            id="stack",
            source="test",
            phase="transport",
            joint_names=JOINT_NAMES,
            points=(TrajectoryPoint(positions=tuple(q0 + 0.25), time_from_start=1.0),),
        )
        payload = traj.encode()
        bus.put(KEYS.trajectory, payload)
        wait_alive(
            sim,
            lambda: any(
                isinstance(s, SimStatus) and s.trajectory_id == "stack" and s.state == "idle" for s in status.snapshot()
            ),
            20,
            "the trajectory to finish",
        )
        seen = wait_alive(rec, lambda: js.count() and js.last(), 5, "a joint state after the motion")
        wait_alive(rec, lambda: _recorded_seq(path) >= seen.seq, 10, "the recorder to catch up")
        rec.signal(signal.SIGINT)
        rec.proc.wait(10)
        assert rec.proc.returncode == 0, rec.log()
    finally:
        rec.stop()

    messages = list(read_messages(path))
    raw_js = [m for m in messages if m.topic == KEYS.joint_states]
    recorded = [JointState.decode(m.data) for m in raw_js]
    seqs = [m.seq for m in recorded]
    assert seqs == list(range(seqs[0], seqs[-1] + 1)), "a joint state is missing from the recording"
    on_bus = {m.seq: raw for m, raw in zip(js.snapshot(), js.raw, strict=False) if isinstance(m, JointState)}
    by_seq = {JointState.decode(m.data).seq: m.data for m in raw_js}
    common = [s for s in on_bus if seqs[0] <= s <= seqs[-1]]
    assert len(common) > 250
    assert all(by_seq[s] == on_bus[s] for s in common)
    assert [m.data for m in messages if m.topic == KEYS.trajectory] == [payload]
    states = {decode_any(m.data).state for m in messages if m.topic == KEYS.sim_status}  # type: ignore[attr-defined]
    assert {"executing", "idle"} <= states
    typed = {m.topic: (m.message_encoding, m.schema_name) for m in messages if m.topic.startswith("/")}
    assert typed == {
        "/tf": ("protobuf", "foxglove.FrameTransforms"),
        "/joint_states": ("protobuf", "foxglove.JointStates"),
        "/scene": ("protobuf", "foxglove.SceneUpdate"),
    }
    n_tf = sum(1 for m in messages if m.topic == "/tf")
    assert n_tf == pytest.approx(len(raw_js) / 5, abs=2)  # 50 Hz of the 250 Hz joint states
    for key in (KEYS.joint_states, KEYS.truth_contacts, KEYS.sim_status, KEYS.trajectory):
        raw = sum(1 for m in messages if m.topic == key)
        assert raw > 0 and raw == sum(1 for m in messages if m.topic == key + "/json"), key


def _recorded_seq(path: Path) -> int:
    with open(path, "rb") as f:
        msgs = [m for m in read_cut_messages(f) if m.topic == KEYS.joint_states]
    return JointState.decode(msgs[-1].data).seq if msgs else -1
