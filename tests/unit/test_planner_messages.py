"""The planner's messages: round trips, and validation errors that name the field."""

from __future__ import annotations

import pytest

from common.errors import ValidationError
from common.messages import Message, PlannerCommand, PlannerReply, PlannerStatus, decode_any

STATUS = PlannerStatus(
    stamp_ns=12_000_000,
    state="running",
    strategy="hybrid",
    cycle=1,
    cycles=2,
    index=5,
    waypoint="at_mouth",
    phase="contact",
    mode="lin",
    progress=0.25,
    reached=5,
    reached_position_error=0.0001,
    reached_orientation_error=0.0002,
    reason="",
)
SAMPLES: list[Message] = [
    STATUS,
    PlannerCommand(command="start", cycles=3),
    PlannerCommand(command="abort"),
    PlannerReply(ok=False, state="aborted", message="the safety service reports tripped: reset it, then start again"),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).TYPE)
def test_round_trip(msg: Message) -> None:
    """encode then decode gives an equal message, through the typed and the generic decoder."""
    payload = msg.encode()
    assert type(msg).decode(payload) == msg
    assert decode_any(payload) == msg


def test_validation_names_the_field() -> None:
    """Unknown commands, states and modes, and progress beyond 1, are refused with the field's name."""
    with pytest.raises(ValidationError, match=r"PlannerCommand.command: expected one of \['start'"):
        PlannerCommand(command="go")
    with pytest.raises(ValidationError, match="PlannerStatus.progress: expected a number <= 1.0"):
        PlannerStatus(**{**STATUS.to_dict(), "progress": 1.5})
    with pytest.raises(ValidationError, match="PlannerStatus.mode"):
        PlannerStatus(**{**STATUS.to_dict(), "mode": "spline"})
    assert PlannerCommand(command="pause").cycles == 0
