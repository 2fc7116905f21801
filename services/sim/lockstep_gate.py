"""Lockstep as the sim's loop sees it (common/lockstep.py's Acks is the barrier itself, pure).

The Zenoh threads only queue what arrives: consumers' acknowledgements, their liveliness, and the
arrival of a watched output (a trajectory, a verdict) that an acknowledgement may vouch for. The
loop thread feeds them to the barrier at grid times and waits there until every registered consumer
has judged the grid time; one silent for longer than ``timeout_s`` of wall time is reported through
``on_silent`` once (the node holds the arm), and the sim goes on waiting.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import NamedTuple

import zenoh

from common.config import Lockstep
from common.lockstep import Acks
from common.lockstep_link import read_ack, read_output_tag, sent_counts

logger = logging.getLogger(__name__)

OnSilent = Callable[[list[str], float, int], None]
"""on_silent(the consumers missing, s of wall time waited, the grid time in ns)."""


class Arrival(NamedTuple):
    """A watched output's tag: who sent it, and what number it is among that sender's outputs on its key."""

    sender: str
    number: int  # 1, 2, ...: its place among that sender's outputs on its key


class LockstepGate:
    def __init__(self, cfg: Lockstep, *, expected: tuple[str, ...], watched: tuple[str, ...]) -> None:
        self.cfg, self.expected = cfg, expected
        self.barrier = Acks(expected=expected, watched=watched)
        # ("", consumers alive) | (consumer, (stamp, sent per key)) | (key, Arrival): a watched output arrived
        self._q: queue.SimpleQueue[tuple[str, frozenset[str] | tuple[int, dict[str, int]] | Arrival]] = (
            queue.SimpleQueue()
        )

    # -- Zenoh threads

    def ack(self, sample: zenoh.Sample) -> str | None:
        """A consumer's acknowledgement; why it was ignored (None: taken)."""
        ack, why = read_ack(sample)
        if ack is None:
            return why
        self._q.put((ack.consumer, (ack.stamp_ns, sent_counts(ack))))
        return None

    def consumers(self, alive: frozenset[str]) -> None:
        self._q.put(("", alive))

    def arrived(self, key: str, attachment: zenoh.ZBytes | None) -> None:
        """A watched output is in its queue, with its lockstep tag as attachment (an ack that vouches for it may have
        come first; an untagged one vouches for nothing)."""
        tag = read_output_tag(attachment)
        if tag is not None:
            self._q.put((key, Arrival(*tag)))

    # -- the loop thread

    def take(self, timeout: float | None) -> bool:
        """Feed what arrived to the barrier, waiting up to ``timeout`` s for a first item; whether any came."""
        try:
            item = self._q.get(timeout=timeout) if timeout else self._q.get_nowait()
        except queue.Empty:
            return False
        while True:
            name, value = item
            if isinstance(value, frozenset):
                if value != self.barrier.registered:
                    logger.info("lockstep consumers: %s", ", ".join(sorted(value)) or "none")
                self.barrier.register(value)
            elif isinstance(value, Arrival):
                self.barrier.arrived(name, *value)
            else:
                self.barrier.ack(name, *value)
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                return True

    def await_start(self, stop: threading.Event) -> None:
        """Wait for the consumers told to expect (``--lockstep-wait``) before the first step."""
        want = set(self.expected)
        deadline = time.monotonic() + self.cfg.start_timeout_s
        while not stop.is_set() and not want <= self.barrier.registered:
            if time.monotonic() > deadline:
                logger.warning(
                    "lockstep: %s not registered after %.0f s of wall time: starting without waiting for them",
                    ", ".join(sorted(want - self.barrier.registered)),
                    self.cfg.start_timeout_s,
                )
                return
            self.take(0.1)
        logger.info("lockstep: starting with %s", ", ".join(sorted(self.barrier.registered)) or "no consumer")

    def await_consumers(self, t: int, stop: threading.Event, on_silent: OnSilent) -> None:
        """At the grid time ``t`` (ns): wait until every registered consumer has acknowledged it."""
        since = time.monotonic()
        told = False
        self.take(None)
        while (missing := self.barrier.missing(t)) and not stop.is_set():
            waited = time.monotonic() - since
            if waited > self.cfg.timeout_s and not told:
                told = True
                logger.warning(
                    "lockstep: %s silent for %.1f s of wall time at sim time %.3f s: holding",
                    ", ".join(missing),
                    waited,
                    t * 1e-9,
                )
                on_silent(list(missing), waited, t)
            self.take(0.05)
