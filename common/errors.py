"""The project's exception hierarchy: one root, one subclass per failure kind."""

from __future__ import annotations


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
        shown = repr(received)
        if len(shown) > 120:
            shown = shown[:117] + "..."
        super().__init__(f"{message_type}.{field}: expected {expected}, got {shown}")


class DecodeError(MessageError):
    """A payload is not a valid envelope (not msgpack, unknown type, wrong version)."""


class ConfigError(FeedingError):
    """A configuration file is missing, malformed or holds an out-of-range value."""


class TrajectoryRejected(FeedingError):
    """The sim refused a trajectory; the arm keeps holding."""


class ServiceError(FeedingError):
    """A peer service failed, timed out or answered with an error."""
