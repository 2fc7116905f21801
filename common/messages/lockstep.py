"""Messages of lockstep co-simulation (common/lockstep.py): the consumers' acknowledgements."""

from __future__ import annotations

from typing import ClassVar

from common.messages.base import ERROR_KEY_MAX, Message, f_int, f_msgs, f_str, message

# --------------------------------------------------------------------------- ---- lockstep
# Lockstep co-simulation (common/lockstep.py, docs/reliability.md "Lockstep").


@message
class LockstepSent(Message):
    """How many messages a lockstep consumer has published on one of its output keys so far."""

    TYPE: ClassVar[str] = "LockstepSent"

    key: str = f_str("the output key expression", max_len=ERROR_KEY_MAX)
    count: int = f_int("messages published on it since the consumer started")


@message
class LockstepAck(Message):
    """A lockstep consumer has judged every input up to a grid time and published what it had to say about it.

    Zenoh does not keep the order of messages on different keys, so the ack counts the outputs it
    vouches for: a reader takes it as given once it has received that many on each key it reads.
    ``quiet_until_ns`` is the consumer's lookahead: it will publish nothing stamped before that sim time, so
    its readers may judge their inputs up to it without waiting for its next ack.
    """

    TYPE: ClassVar[str] = "LockstepAck"

    stamp_ns: int = f_int("the grid time (sim time) acknowledged", unit="ns")
    consumer: str = f_str("the consumer's name (perception, safety, planner, recorder)", max_len=64)
    sent: tuple[LockstepSent, ...] = f_msgs("its outputs published up to this ack, per key", "LockstepSent", max_len=16)
    quiet_until_ns: int = f_int(
        "lookahead: nothing it publishes from now on is stamped before this sim time (0: no promise past stamp_ns)",
        unit="ns",
        default=0,
    )


# ---- end lockstep
