"""A lockstep consumer's side on the bus (common/lockstep.py): its token, its acknowledgements, its upstream.

A node that takes part declares one :class:`Participant`: the liveliness token that makes the
sim wait for it, the publisher of its :class:`~common.messages.LockstepAck`, and the progress of
the consumers it reads (:func:`common.lockstep.upstream`), so that it judges a grid time only
once their outputs for it are in. The ack goes out on the same session and at the same priority
as the node's outputs, after them, so whoever reads both has the outputs first.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable

import zenoh

from common.errors import DecodeError, ValidationError
from common.keys import Keys
from common.lockstep import Acks, upstream
from common.messages import LockstepAck, LockstepSent
from common.session import track_token

logger = logging.getLogger(__name__)


def read_ack(sample: zenoh.Sample) -> tuple[LockstepAck | None, str]:
    """The acknowledgement in ``sample``, or None and why it is refused (undecodable, or naming another consumer
    than its key does)."""
    try:
        ack = LockstepAck.decode(sample.payload.to_bytes())
    except (DecodeError, ValidationError) as exc:
        return None, f"malformed lockstep ack ignored: {exc}"
    if ack.consumer != str(sample.key_expr).rsplit("/", 1)[-1]:
        return None, f"lockstep ack names {ack.consumer!r}, not its key: ignored"
    return ack, ""


def output_tag(consumer: str, index: int) -> bytes:
    """The attachment of ``consumer``'s output number ``index`` (1, 2, ...) on one key: what its readers count."""
    return f"{consumer}:{index}".encode()


def read_output_tag(attachment: zenoh.ZBytes | None) -> tuple[str, int] | None:
    """The (consumer, index) an output's attachment names; None for an untagged or malformed one (not counted: a
    message that is no lockstep consumer's output vouches for nothing)."""
    if attachment is None:
        return None
    name, sep, index = attachment.to_bytes().decode("ascii", "replace").rpartition(":")
    if not sep or not name or not index.isdigit():
        return None
    return name, int(index)


def sent_counts(ack: LockstepAck) -> dict[str, int]:
    """What ``ack`` says its consumer has sent, per output key."""
    return {x.key: x.count for x in ack.sent}


class Participant:
    """One lockstep consumer, ``name`` (one of :data:`common.lockstep.CONSUMERS`)."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        name: str,
        *,
        priority: zenoh.Priority = zenoh.Priority.REAL_TIME,
        on_change: Callable[[], None] | None = None,
        outputs: Iterable[str] = (),
        watched: Iterable[str] = (),
    ) -> None:
        """``outputs``: the keys whose messages its acks vouch for (each put on them is counted with :meth:`sent`);
        ``watched``: the upstream outputs this node receives (each arrival reported with :meth:`arrived`);
        ``on_change``: called (on a Zenoh thread) after an upstream consumer acknowledged, came or went."""
        self.name = name
        self._on_change = on_change
        self.acked = -1  # ns, the latest grid time acknowledged
        self._sent = dict.fromkeys(outputs, 0)
        self._upstream = Acks(upstream(name), watched=watched)
        self._alive: set[str] = set()  # touched on the liveliness callback thread only
        self.changed = threading.Condition()  # notified when an upstream consumer acknowledges or leaves
        self._pub = session.declare_publisher(
            keys.lockstep_ack(name),
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=priority,
            # Not express: an express message may overtake the batched ones before it (a trajectory the planner
            # sent was taken a grid time late), and the ack must come after every output it vouches for.
            express=False,
            allowed_destination=zenoh.Locality.REMOTE,  # for the others: never to this session's own subscribers
        )
        self._subs = []
        if self._upstream.among:
            self._subs.append(session.declare_subscriber(keys.lockstep_ack_any, self._on_ack))
            self._subs.append(
                session.liveliness().declare_subscriber(keys.lockstep_consumer_any, self._on_alive, history=True)
            )
        self._token = session.liveliness().declare_token(keys.lockstep_consumer(name))
        self._closed = False

    def tag(self, key: str) -> bytes:
        """The attachment for the next message on the output ``key`` (its index: :func:`output_tag`); put it with
        the message, then call :meth:`sent`."""
        with self.changed:
            return output_tag(self.name, self._sent[key] + 1)

    def sent(self, key: str) -> None:
        """One message was put on the output ``key`` (call it after the put, before the ack that vouches for it)."""
        with self.changed:
            self._sent[key] += 1

    def arrived(self, key: str, tag: tuple[str, int] | None) -> None:
        """A message arrived on the upstream output ``key`` with ``tag`` (:func:`read_output_tag` of its attachment;
        None: untagged, not counted). Call it once the message is where the node takes it."""
        if tag is None:
            return
        with self.changed:
            self._upstream.arrived(key, *tag)
            self.changed.notify_all()
        if self._on_change is not None:
            self._on_change()

    def ack(self, stamp_ns: int, *, quiet_until_ns: int = 0) -> None:
        """Everything up to ``stamp_ns`` is judged and its outputs sent (an older or repeated time is not sent);
        ``quiet_until_ns``: nothing this node publishes from now on is stamped before it (its lookahead)."""
        with self.changed:
            if stamp_ns <= self.acked:
                return
            self.acked = stamp_ns
            sent = tuple(LockstepSent(key=k, count=n) for k, n in self._sent.items())
        ack = LockstepAck(stamp_ns=stamp_ns, consumer=self.name, sent=sent, quiet_until_ns=quiet_until_ns)
        self._pub.put(ack.encode())

    def upstream_done(self) -> int:
        """The latest grid time every upstream consumer registered now has acknowledged, ns (none: EVERY)."""
        with self.changed:
            return self._upstream.covered()

    def upstream_missing(self, stamp_ns: int) -> list[str]:
        """The upstream consumers, registered now, that have not acknowledged ``stamp_ns`` yet."""
        with self.changed:
            return self._upstream.missing(stamp_ns)

    def wait_upstream(self, stamp_ns: int, timeout_s: float) -> list[str]:
        """Wait up to ``timeout_s`` of wall time for the upstream consumers to acknowledge ``stamp_ns``; who did not."""
        with self.changed:
            self.changed.wait_for(lambda: not self._upstream.missing(stamp_ns), timeout_s)
            return self._upstream.missing(stamp_ns)

    def _on_ack(self, sample: zenoh.Sample) -> None:
        ack, why = read_ack(sample)
        if ack is None:
            logger.warning("%s: %s", sample.key_expr, why)
            return
        with self.changed:
            self._upstream.ack(ack.consumer, ack.stamp_ns, sent_counts(ack), quiet_until_ns=ack.quiet_until_ns)
            self.changed.notify_all()
        if self._on_change is not None:
            self._on_change()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        alive = track_token(self._alive, sample)
        with self.changed:
            self._upstream.register(alive)
            self.changed.notify_all()
        if self._on_change is not None:
            self._on_change()

    def close(self) -> None:
        """Leave: the token goes (the sim stops waiting for this consumer); a second call does nothing."""
        if self._closed:
            return
        self._closed = True
        self._token.undeclare()
        for sub in self._subs:
            sub.undeclare()
