"""The recorder's Zenoh side: subscribe to every key of the namespace, queue, write.

The subscriber callback only stamps the receive time and queues the payload, so Zenoh's thread
never waits on the disk; the thread that calls :meth:`RecorderNode.run` drains the queue into the
:class:`~services.recorder.core.McapRecorder` and closes chunks on time.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

import zenoh

from common.keys import Keys
from common.messages import ErrorReport
from services.recorder.core import McapRecorder, RecordingError

logger = logging.getLogger(__name__)

POLL_S = 0.05
"""Longest the writer waits for a sample before checking chunk age and the stop event (s)."""

BATCH = 200
"""Most samples written between two chunk-age checks (~20 ms of work)."""

PROGRESS_S = 5.0
"""Interval between progress lines at INFO (s)."""

STATUS_S = 1.0
"""Interval between RecorderStatus puts on recorder/status (s of wall time): health checks wait for one."""

REPORT_WAIT_S = 1.0
"""How long a fatal error waits for a subscriber on the errors key before giving up (s)."""

_Item = tuple[str, bytes, int]  # key, payload, receive time (ns since the Unix epoch)


class RecorderNode:
    """Records every sample under ``keys.everything``; reports write failures on the bus."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self._session = session
        self._keys = keys
        self._queue: queue.SimpleQueue[_Item] = queue.SimpleQueue()
        self._errors = session.declare_publisher(
            keys.errors("recorder"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        # Not delivered to this session's own subscriber: the recorder does not record its own health, so a
        # recording holds exactly what the other services published.
        self._status = session.declare_publisher(keys.recorder_status, allowed_destination=zenoh.Locality.REMOTE)
        self._warned_delete = False

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            # Nothing in the stack deletes keys; a delete has no payload to record or replay.
            if not self._warned_delete:
                logger.warning("ignoring a DELETE on %s (only puts are recorded)", sample.key_expr)
                self._warned_delete = True
            return
        self._queue.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def run(self, recorder: McapRecorder, stop: threading.Event) -> None:
        """Record until ``stop`` is set, then drain what was received; raises RecordingError."""
        sub = self._session.declare_subscriber(self._keys.everything, self._on_sample)
        logger.info("recording %s to %s", self._keys.everything, recorder.name)
        progress = _Progress(recorder)
        next_status = time.monotonic()
        try:
            while not stop.is_set():
                self._drain(recorder, timeout=POLL_S, limit=BATCH)
                recorder.poll(time.time_ns())
                now = time.monotonic()
                progress.maybe_log(now, self._queue.qsize())
                if now >= next_status:
                    self._status.put(recorder.status(queued=self._queue.qsize()).encode())
                    next_status = now + STATUS_S
        finally:
            sub.undeclare()
        self._drain(recorder, timeout=0.0)
        progress.log_final()

    def _drain(self, recorder: McapRecorder, *, timeout: float, limit: int | None = None) -> None:
        """Write queued samples, at most ``limit`` (None: all); wait up to ``timeout`` s for the
        first one (0: no wait)."""
        n = 0
        while limit is None or n < limit:
            try:
                wait = n == 0 and timeout > 0
                key, payload, receive_ns = self._queue.get(timeout=timeout) if wait else self._queue.get_nowait()
            except queue.Empty:
                return
            n += 1
            try:
                recorder.write(key, payload, receive_ns)
            except RecordingError as exc:
                self.report(key, exc.reason, len(payload))
                raise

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

    def maybe_log(self, now: float, queued: int) -> None:
        if now - self._last_t < PROGRESS_S:
            return
        n = self._rec.messages
        logger.info(
            "%d messages written (%.0f/s) on %d channels, %.1f MiB, %d queued",
            n,
            (n - self._last_n) / (now - self._last_t),
            len(self._rec.counts),
            self._rec.bytes_written / 2**20,
            queued,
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
