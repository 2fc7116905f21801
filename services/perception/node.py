"""The perception stand-in's Zenoh node: sim/truth/head in, perception/person out (on the sim's side of the line).

The camera's schedule runs on the truth's stamps (sim time), so the frames keep their
rate and latency whatever the sim's speed. One lock serialises the callback's calls into
the pure core. Bad input is logged and reported on perception/errors, never fatal.
"""

from __future__ import annotations

import logging
import threading
import time

import zenoh

from common.errors import ValidationError
from common.keys import Keys
from common.lockstep import on_grid
from common.lockstep_link import Participant
from common.messages import HeadPose
from common.plausible import StampOrder, outside_workspace
from common.rejects import Rejects
from services.perception.config import PerceptionConfig
from services.perception.core import Perception

logger = logging.getLogger(__name__)

TRUTH_RESYNC_S = 1.0  # s of wall time with no truth taken: a new sequence (a restarted sim starts again at 0)


class PerceptionNode:
    def __init__(self, cfg: PerceptionConfig, session: zenoh.Session, keys: Keys, *, lockstep_ns: int = 0) -> None:
        """``lockstep_ns``: the lockstep grid period (0: not in lockstep)."""
        self.cfg, self.session, self.keys = cfg, session, keys
        self.lockstep_ns = lockstep_ns
        self.core = Perception(cfg)
        self.lock = threading.Lock()
        self.last_stamp_ns = 0
        self.order = StampOrder(strict=True, resync_after_s=TRUTH_RESYNC_S)
        self.pub_person = session.declare_publisher(
            keys.person,
            reliability=zenoh.Reliability.RELIABLE,
            # In lockstep every frame must arrive (its readers count them): block rather than drop.
            congestion_control=zenoh.CongestionControl.BLOCK if lockstep_ns else zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self.pub_errors = session.declare_publisher(keys.errors("perception"), reliability=zenoh.Reliability.RELIABLE)
        self.rejects = Rejects(self.pub_errors, "perception", lambda: self.last_stamp_ns, logger)
        self.lockstep: Participant | None = None
        self.sub_truth = session.declare_subscriber(keys.truth_head, self._on_truth)
        # Lockstep: the frames due at a grid time go out before its acknowledgement, on the same priority. Declared
        # after the subscriber (declarations reach the sim in order): once waited for, every truth arrives.
        if lockstep_ns:
            self.lockstep = Participant(session, keys, "perception", outputs=(keys.person,))

    def _on_truth(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        truth = self.rejects.decoded(HeadPose, payload, str(sample.key_expr), "malformed head truth ignored")
        if truth is None:
            return
        with self.lock:
            # An old truth would make the camera start over (its schedule follows the stamps), a far one
            # would become a frame: neither is the sim's live person.
            why = self.order.problem(truth.stamp_ns, time.monotonic(), what="head truth") or outside_workspace(
                "HeadPose",
                {
                    "center": truth.center,
                    "mouth": truth.mouth,
                    "hand_center": truth.hand_center,
                    "flange": truth.flange,
                },
            )
            if why is not None:
                self.rejects.report(str(sample.key_expr), f"implausible head truth ignored: {why}", len(payload))
                return
            self.order.accept(truth.stamp_ns, time.monotonic())
            self.last_stamp_ns = truth.stamp_ns
            try:
                frames = self.core.on_truth(truth)
            except ValidationError as exc:  # a decodable truth no frame can come from (a zero quaternion, say)
                self.rejects.report(
                    str(sample.key_expr), f"head truth gives no valid frame, ignored: {exc}", len(payload)
                )
                return
            for frame in frames:
                if self.lockstep is None:
                    self.pub_person.put(frame.encode())
                else:
                    self.pub_person.put(frame.encode(), attachment=self.lockstep.tag(self.keys.person))
                    self.lockstep.sent(self.keys.person)
            if self.lockstep is not None and on_grid(truth.stamp_ns, self.lockstep_ns):
                # With its lookahead: the monitor and the planner judge the joint states before the next frame's
                # release as they come, not only once this grid time's ack is in (docs/reliability.md).
                self.lockstep.ack(truth.stamp_ns, quiet_until_ns=self.core.quiet_until_ns())

    def run(self, stop: threading.Event) -> None:
        c = self.cfg
        logger.info(
            "perception stand-in: %.0f Hz, %.0f ms latency, %.1f mm / %.1f deg noise, %.0f %% dropout, face lost "
            "nearer than %.2f m",
            c.rate_hz,
            c.latency_s * 1000,
            c.position_noise * 1000,
            c.orientation_noise_deg,
            c.dropout * 100,
            c.min_range,
        )
        while not stop.wait(10.0):
            with self.lock:
                n = self.core.counts
            logger.debug("frames: %s", n)
        with self.lock:
            logger.info("frames: %s", self.core.counts)

    def close(self) -> None:
        self.sub_truth.undeclare()
        if self.lockstep is not None:
            self.lockstep.close()
