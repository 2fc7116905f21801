"""The project's exception hierarchy: one root, one subclass per failure kind."""

from __future__ import annotations

import reprlib

_HEAD = reprlib.Repr()
_HEAD.maxlist = _HEAD.maxtuple = _HEAD.maxset = _HEAD.maxdeque = 32
_HEAD.maxdict = 16
_HEAD.maxstring = _HEAD.maxother = 200


def shown(value: object, limit: int = 120) -> str:
    """``repr(value)`` cut to ``limit`` characters, built from the value's head only when it is large.

    A full repr of a 10 MB field (a fuzzed joint state with a million numbers) took 0.43 s, long enough
    to stall the safety monitor into a fault before the message saying why was even made.
    """
    large = isinstance(value, (str, bytes, bytearray)) and len(value) > 200
    large = large or (isinstance(value, (list, tuple, dict, set, frozenset)) and len(value) > 32)
    text = _HEAD.repr(value) if large else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class FeedingError(Exception):
    """Root of every error this project raises on purpose."""


class MessageError(FeedingError):
    """The one error type the message contract raises: catch this to refuse any bad payload."""


class ValidationError(MessageError):
    """A message or value failed validation.

    Carries the offending field, what was expected and what was received, so a
    rejection can be published with a reason a person can act on.
    """

    def __init__(self, message_type: str, field: str, expected: str, received: object) -> None:
        self.message_type = message_type
        self.field = field
        self.expected = expected
        self.received = received
        super().__init__(f"{message_type}.{field}: expected {expected}, got {shown(received)}")


class DecodeError(MessageError):
    """A payload is not a valid envelope (not msgpack, unknown type, wrong version)."""


class ConfigError(FeedingError):
    """A configuration file is missing, malformed or holds an out-of-range value."""


class TrajectoryRejected(FeedingError):
    """The sim refused a trajectory; the arm keeps holding."""


class ServiceError(FeedingError):
    """A peer service failed, timed out or answered with an error."""
