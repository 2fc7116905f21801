"""services/sim/scene_command.py: the sim takes scene commands within the person's travel, and says why not."""

from __future__ import annotations

import pytest

from common.messages import SceneCommand
from services.sim.scene_command import scene_command_problem


def problem(cmd: SceneCommand) -> str | None:
    return scene_command_problem(cmd, neck_range=0.10, yaw_range=1.5)


@pytest.mark.parametrize(
    "cmd",
    [
        SceneCommand(head_offset=(-0.10, 0.0, 0.0), head_speed=0.3),  # a full lunge
        SceneCommand(head_yaw=-1.5),
        SceneCommand(hand_center=(0.55, -0.2, 0.3)),
        SceneCommand(park_hand=True, hand_center=(1e4, 0.0, 0.0)),  # parking wins: the target is not used
        SceneCommand(),
    ],
)
def test_commands_within_the_travel_are_taken(cmd: SceneCommand) -> None:
    """A head within the neck's travel, a turn within its range, a hand inside the cell: taken."""
    assert problem(cmd) is None


@pytest.mark.parametrize(
    ("cmd", "expected"),
    [
        (SceneCommand(head_offset=(0.0, 0.12, 0.0)), "SceneCommand.head_offset (0.000, 0.120, 0.000) m is beyond"),
        (SceneCommand(head_offset=(1e4, 0.0, 0.0)), "SceneCommand.head_offset (10000.000, 0.000, 0.000) m"),
        (SceneCommand(head_yaw=3.0), "SceneCommand.head_yaw 3.000 rad is beyond the neck's ±1.5 rad turn"),
        (SceneCommand(hand_center=(0.0, 1e4, 0.0)), "SceneCommand.hand_center is 10000.0 m from the robot's base"),
    ],
)
def test_commands_beyond_it_are_refused_with_the_reason(cmd: SceneCommand, expected: str) -> None:
    """Beyond the neck's travel or outside the cell: refused, the reason naming the field and the travel."""
    why = problem(cmd)
    assert why is not None and why.startswith(expected), why
