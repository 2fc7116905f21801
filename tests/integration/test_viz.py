"""feeding-viz: a Foxglove WebSocket client sees the advertised channels and receives transforms."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest
from websockets.sync.client import connect

from tests.integration.conftest import wait_alive
from tests.support import ServiceProcess, free_port

pytestmark = pytest.mark.integration

EXPECTED = {
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/joint_states": "foxglove.JointStates",
    "/force": "Force",
    "/sim/status": "SimStatus",
    "/safety/status": "SafetyStatus",
}


def test_foxglove_client_gets_channels_and_transforms(sim: ServiceProcess, hub: str, logdir: Path) -> None:
    """The server advertises the typed channels; a /tf subscription delivers transforms of the arm and
    spoon frames, and /scene the primitives with the safety sphere."""
    port = free_port()
    viz = ServiceProcess("services.viz", ["--connect", hub, "--ws-port", str(port)], logdir, name="viz")
    try:

        def try_connect():  # type: ignore[no-untyped-def]
            try:
                return connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=1)
            except OSError:
                return None

        ws = wait_alive(viz, try_connect, 30, "the WebSocket server")
        with ws:
            channels: dict[str, dict] = {}
            while not set(EXPECTED) <= set(channels):
                msg = json.loads(ws.recv(timeout=10))
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            assert {t: channels[t]["schemaName"] for t in EXPECTED} == EXPECTED
            ws.send(
                json.dumps(
                    {
                        "op": "subscribe",
                        "subscriptions": [
                            {"id": 1, "channelId": channels["/tf"]["id"]},
                            {"id": 2, "channelId": channels["/scene"]["id"]},
                        ],
                    }
                )
            )
            got: dict[int, bytes] = {}
            while len(got) < 2:
                frame = ws.recv(timeout=10)
                if isinstance(frame, bytes) and frame[0] == 0x01:  # message data: op, sub id, log time, payload
                    sub, _log_time = struct.unpack_from("<IQ", frame, 1)
                    got[sub] = frame[13:]
        for frame_name in (b"world", b"shoulder_link", b"wrist_3_link", b"spoon", b"head"):
            assert frame_name in got[1]
        assert b"safety_sphere" in got[2] and b"table" in got[2]
    finally:
        viz.stop()
    assert viz.proc.returncode == 0, viz.log()[-2000:]
