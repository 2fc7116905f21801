"""feeding-viz node: Zenoh in, a Foxglove WebSocket server on localhost out.

Channels: ``/tf`` (FrameTransforms, every body), ``/scene`` (SceneUpdate: the
scene's primitives and the safety sphere; re-sent every second for late
joiners), ``/joint_states`` (JointStates), and JSON channels for the force
(estimated and true), the planner, the sim and the safety status, each the
message's own dict with its JSON schema. Transforms are rate-limited in sim
time (``--tf-rate``); the bridge never blocks a Zenoh callback for long.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time

import foxglove
import foxglove.channels as fc
import zenoh

from common.config import FeedingConfig
from common.errors import FeedingError
from common.keys import Keys
from common.messages import Contacts, JointState, Message, SafetyStatus, decode_any, message_types
from common.recording.scene3d import JOINTS_TOPIC, SCENE_TOPIC, TF_TOPIC, Scene3D

logger = logging.getLogger(__name__)

FORCE_TOPIC = "/force"
FORCE_SCHEMA = {
    "type": "object",
    "title": "Force",
    "properties": {
        "stamp_ns": {"type": "integer", "description": "sim time [ns]"},
        "estimated_n": {"type": "number", "description": "safety monitor's filtered estimate [N]"},
        "threshold_n": {"type": "number", "description": "trip threshold [N]"},
        "true_person_n": {"type": "number", "description": "ground-truth contact force on the person [N]"},
        "true_max_n": {"type": "number", "description": "largest ground-truth contact [N]"},
    },
}


class VizNode:
    def __init__(
        self, cfg: FeedingConfig, session: zenoh.Session, keys: Keys, *, host: str, port: int, tf_rate_hz: float
    ) -> None:
        self.scene = Scene3D(cfg)
        self.keys = keys
        self.server = foxglove.start_server(name="feeding-viz", host=host, port=port)
        self.tf = fc.FrameTransformsChannel(TF_TOPIC)
        self.scene_ch = fc.SceneUpdateChannel(SCENE_TOPIC)
        self.joints = fc.JointStatesChannel(JOINTS_TOPIC)
        self.force = foxglove.Channel(FORCE_TOPIC, schema=FORCE_SCHEMA)
        self.status_channels: dict[str, foxglove.Channel] = {}
        for key in (keys.sim_status, keys.safety_status, keys.planner_status):
            topic = "/" + keys.relative(key)
            cls = _type_for(keys, key)
            self.status_channels[key] = foxglove.Channel(topic, schema=cls.json_schema() if cls else None)
        self.tf_period_ns = int(1e9 / tf_rate_hz)
        self._last_tf_ns = -(10**18)
        self._force = {"estimated_n": 0.0, "threshold_n": 0.0, "true_person_n": 0.0, "true_max_n": 0.0}
        self.inbox: queue.Queue[tuple[str, bytes]] = queue.Queue(maxsize=2000)
        self.subs = [
            session.declare_subscriber(k, self._on_sample)
            for k in (keys.joint_states, keys.truth_contacts, keys.sim_status, keys.safety_status, keys.planner_status)
        ]

    @property
    def port(self) -> int:
        return int(self.server.port)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with contextlib.suppress(queue.Full):  # a live view drops rather than lag; the recorder keeps all
            self.inbox.put_nowait((str(sample.key_expr), sample.payload.to_bytes()))

    def run(self, stop: threading.Event) -> None:
        logger.info("Foxglove WebSocket server on ws://127.0.0.1:%d (open it in Foxglove: Open connection)", self.port)
        next_scene = 0.0
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_scene:
                self.scene_ch.log(self.scene.scene())
                next_scene = now + 1.0
            try:
                key, payload = self.inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            try:
                msg = decode_any(payload)
            except FeedingError as exc:
                logger.debug("%s: undecodable payload ignored: %s", key, exc)
                continue
            self._handle(key, msg)

    def _handle(self, key: str, msg: Message) -> None:
        if isinstance(msg, JointState):
            if msg.stamp_ns - self._last_tf_ns >= self.tf_period_ns:
                self._last_tf_ns = msg.stamp_ns
                self.tf.log(self.scene.transforms(msg), log_time=msg.stamp_ns)
                self.joints.log(self.scene.joint_states(msg), log_time=msg.stamp_ns)
        elif isinstance(msg, Contacts):
            self._force.update(true_person_n=msg.person_n, true_max_n=msg.max_n)
            if msg.seq % 5 == 0:
                self.force.log({"stamp_ns": msg.stamp_ns, **self._force}, log_time=msg.stamp_ns)
        elif key in self.status_channels:
            if isinstance(msg, SafetyStatus):
                self._force.update(estimated_n=msg.filtered_n, threshold_n=msg.threshold_n)
            self.status_channels[key].log(msg.to_dict(), log_time=getattr(msg, "stamp_ns", None) or None)

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.server.stop()


def _type_for(keys: Keys, key: str) -> type[Message] | None:
    """The message class each status key carries (the planner's may not exist yet)."""
    types = message_types()
    return {
        keys.sim_status: types.get("SimStatus"),
        keys.safety_status: types.get("SafetyStatus"),
        keys.planner_status: types.get("PlannerStatus"),
    }.get(key)
