"""The recorder's Zenoh side: subscribe to every key of the namespace, pull, write.

Samples wait in Zenoh's own FIFO channel (Rust, no Python on the receive path), and the thread that
calls :meth:`RecorderNode.run` pulls them from it, writes them into the
:class:`~common.recording.core.McapRecorder` and closes chunks on time. So Zenoh's receive thread
never waits on the disk or on Python's GIL. With a Python callback it did: on two cores under load
the callback thread got the GIL too seldom, the samples backed up in the link, and the sim's DROP
publisher dropped thousands of joint states for the recorder alone (bench/load.py, docs/reliability.md).
The receive time is the Zenoh timestamp the recorder's session gives each sample as it arrives
(timestamping on; a router that stamps first gives its own): taken in Rust, not when Python gets to it.
"""

from __future__ import annotations

import logging
import threading
import time
from datetime import UTC, datetime

import zenoh

from common.keys import Keys
from common.lockstep import on_grid
from common.lockstep_link import Participant
from common.messages import ErrorReport, JointState, Message
from common.recording.core import McapRecorder, RecordingError

logger = logging.getLogger(__name__)

IDLE_S = 0.002
"""The writer's pause when Zenoh's FIFO is empty (s): a sample waits at most this long to be pulled."""

BATCH = 200
"""Most samples written between two chunk-age checks (~20 ms of work)."""

FIFO_CAPACITY = 200_000
"""Samples Zenoh buffers for a writer that falls behind: over 2 minutes of the stack's traffic at 1 kHz
joint states (~1500 samples/s), at most ~100 MB. Full, it blocks Zenoh's receive, as the link would."""

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_US = datetime.resolution  # one microsecond

PROGRESS_S = 5.0
"""Interval between progress lines at INFO (s)."""

STATUS_S = 1.0
"""Interval between RecorderStatus puts on recorder/status (s of wall time): health checks wait for one."""

REPORT_WAIT_S = 1.0
"""How long a fatal error waits for a subscriber on the errors key before giving up (s)."""


def receive_ns(sample: zenoh.Sample) -> int:
    """The sample's Zenoh timestamp (ns since the Unix epoch, us resolution); now if it has none."""
    ts = sample.timestamp
    if ts is None:
        return time.time_ns()
    return ((ts.get_time() - _EPOCH) // _US) * 1000


class RecorderNode:
    """Records every sample under ``keys.everything``; reports write failures on the bus."""

    def __init__(self, session: zenoh.Session, keys: Keys, *, lockstep_ns: int = 0) -> None:
        """``lockstep_ns``: the lockstep grid period (0: not in lockstep): each grid time's joint state is written
        before the sim may step past it, so a sim faster than real time never outruns the recording."""
        self._session = session
        self._keys = keys
        self._lockstep_ns = lockstep_ns
        self._lockstep: Participant | None = None  # declared with the subscriber, after it (run)
        self._queued = 0  # a lower bound of the samples waiting: Zenoh's FIFO cannot be counted
        self._errors = session.declare_publisher(
            keys.errors("recorder"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        # Not delivered to this session's own subscriber: the recorder does not record its own health, so a
        # recording holds exactly what the other services published.
        self._status = session.declare_publisher(keys.recorder_status, allowed_destination=zenoh.Locality.REMOTE)
        self._warned_delete = False

    def run(self, recorder: McapRecorder, stop: threading.Event) -> None:
        """Record until ``stop`` is set, then write what was received; raises RecordingError."""
        sub = self._session.declare_subscriber(self._keys.everything, zenoh.handlers.FifoChannel(FIFO_CAPACITY))
        if self._lockstep_ns:
            self._lockstep = Participant(self._session, self._keys, "recorder")
        logger.info("recording %s to %s", self._keys.everything, recorder.name)
        progress = _Progress(recorder)
        next_status = time.monotonic()
        try:
            while not stop.is_set():
                if self._drain(sub, recorder, limit=BATCH) == 0:
                    time.sleep(IDLE_S)
                recorder.poll(time.time_ns())
                now = time.monotonic()
                progress.maybe_log(now)
                if now >= next_status:
                    self._status.put(recorder.status(queued=self._queued).encode())
                    next_status = now + STATUS_S
            self._drain(sub, recorder, limit=None)  # what arrived before the stop
        finally:
            sub.undeclare()
        progress.log_final()

    def _drain(self, sub: zenoh.Subscriber, recorder: McapRecorder, *, limit: int | None) -> int:
        """Write the samples waiting in Zenoh's FIFO, at most ``limit`` (None: all); returns how many."""
        n = 0
        while limit is None or n < limit:
            sample = sub.try_recv()
            if sample is None:
                break
            n += 1
            if sample.kind != zenoh.SampleKind.PUT:
                # Nothing in the stack deletes keys; a delete has no payload to record or replay.
                if not self._warned_delete:
                    logger.warning("ignoring a DELETE on %s (only puts are recorded)", sample.key_expr)
                    self._warned_delete = True
                continue
            key, payload = str(sample.key_expr), sample.payload.to_bytes()
            try:
                msg = recorder.write(key, payload, receive_ns(sample))
            except RecordingError as exc:
                self.report(key, exc.reason, len(payload))
                raise
            if self._lockstep is not None and key == self._keys.joint_states:
                self._ack(msg)
        self._queued = n if limit is not None and n >= limit else 0  # a full batch: more are waiting
        return n

    def _ack(self, msg: Message | None) -> None:
        """Lockstep: acknowledge a grid time once its joint state is written (``msg``: what the write decoded; a bad
        one is recorded, not judged)."""
        assert self._lockstep is not None
        if not isinstance(msg, JointState):
            return
        if on_grid(msg.stamp_ns, self._lockstep_ns):
            self._lockstep.ack(msg.stamp_ns)

    def close(self) -> None:
        if self._lockstep is not None:
            self._lockstep.close()

    def report(self, key: str, reason: str, received_bytes: int) -> None:
        """Publish an ErrorReport on the recorder's errors key (the recorder exits next).

        Waits up to REPORT_WAIT_S for a subscriber: a report put just before the session closes,
        while nobody is matched yet, would be lost unseen.
        """
        deadline = time.monotonic() + REPORT_WAIT_S
        while not self._errors.matching_status and time.monotonic() < deadline:
            time.sleep(0.01)
        report = ErrorReport.about(service="recorder", key=key, reason=reason, received_bytes=received_bytes)
        self._errors.put(report.encode())
        logger.error("recording failed on %s: %s", key, reason)


class _Progress:
    """Logs messages written every PROGRESS_S, and warns about payloads recorded raw only."""

    def __init__(self, recorder: McapRecorder) -> None:
        self._rec = recorder
        self._last_t = time.monotonic()
        self._last_n = 0
        self._last_undecodable = 0

    def maybe_log(self, now: float) -> None:
        if now - self._last_t < PROGRESS_S:
            return
        n = self._rec.messages
        logger.info(
            "%d messages written (%.0f/s) on %d channels, %.1f MiB",
            n,
            (n - self._last_n) / (now - self._last_t),
            len(self._rec.counts),
            self._rec.bytes_written / 2**20,
        )
        self._last_t, self._last_n = now, n
        self._warn_undecodable()

    def log_final(self) -> None:
        self._warn_undecodable()
        logger.info("%d messages written on %d channels", self._rec.messages, len(self._rec.counts))

    def _warn_undecodable(self) -> None:
        total = sum(self._rec.undecodable.values())
        if total > self._last_undecodable:
            logger.warning(
                "%d payloads were not feeding messages and are recorded raw only (no JSON copy): %s; last: %s",
                total,
                dict(self._rec.undecodable),
                self._rec.last_decode_error,
            )
            self._last_undecodable = total
