"""Messages of the planner: its status, its control commands and their replies."""

from __future__ import annotations

from typing import ClassVar

from common.messages.base import Message, f_bool, f_float, f_floats, f_int, f_str, message
from common.messages.robot import PHASES

# --------------------------------------------------------------------------- ---- planner
# The planner's state on planner/status and its control queryable planner/control
# (services/planner, docs/planner.md).

PLANNER_STATES: tuple[str, ...] = ("idle", "running", "paused", "returning", "done", "aborted", "fault")
"""Sequencer states: returning = going home slowly after an abort; fault = the planner itself failed (an
unexpected error, its traceback in the planner's log): the arm holds, the reason says what failed, and only a
start or home moves it again."""

PLANNER_COMMANDS: tuple[str, ...] = ("start", "pause", "resume", "abort", "home", "set", "status")
"""Commands on planner/control: home takes the arm home slowly from rest (idle, done or aborted); set changes
the person's preferences (speed_scale, mouth_distance) for the segments planned next; status only asks for the
current state."""

PLANNER_MODES: tuple[str, ...] = ("", "ptp", "lin")
"""Motion modes: ptp (joint space, paper §2.4.1), lin (Cartesian line, §2.4.2); '' when none."""


@message
class PlannerStatus(Message):
    """The planner's sequencer state, published at its status rate and on every change."""

    TYPE: ClassVar[str] = "PlannerStatus"

    stamp_ns: int = f_int("sim time of the latest joint state the planner saw (0 before any)", unit="ns")
    state: str = f_str("sequencer state", choices=PLANNER_STATES)
    strategy: str = f_str("planning strategy: hybrid, joint or cartesian (paper §3.4)", max_len=16)
    cycle: int = f_int("feeding cycle under way, from 1 (0 before the first start)")
    cycles: int = f_int("cycles asked for by the last start")
    index: int = f_int("index of the waypoint under way in the task, from 0")
    waypoint: str = f_str("waypoint under way (or last reached)", max_len=64)
    phase: str = f_str("phase of that segment (paper Table 1)", choices=PHASES)
    mode: str = f_str("motion mode of that segment", choices=PLANNER_MODES)
    progress: float = f_float("fraction of the segment's duration elapsed (sim time)", minimum=0.0, maximum=1.0)
    reached: int = f_int("waypoints reached in this cycle")
    reached_position_error: float = f_float(
        "actual tool position's distance to the last waypoint reached, when reached (0 before any)",
        unit="m",
        minimum=0.0,
    )
    reached_orientation_error: float = f_float(
        "actual tool orientation's angle to the last waypoint reached, when reached (0 before any)",
        unit="rad",
        minimum=0.0,
    )
    reason: str = f_str("why it stopped or aborted ('' if none); 'safety: ...' after a trip", max_len=1024)
    waiting: str = f_str(
        "what the planner waits for before the spoon goes on, e.g. the person to face the spoon ('' if it does not)",
        max_len=1024,
        default="",
    )
    mouth_target: tuple[float, ...] | None = f_floats(
        "where the spoon tip is going now, carried along with the perceived mouth (absent: not a mouth segment)",
        unit="m",
        length=3,
        optional=True,
    )
    speed_scale: float = f_float(
        "the person's speed preference: every segment's joint and tool limits times this (at most 1: the safe limits)",
        minimum=0.0,
        maximum=1.0,
        default=1.0,
    )
    mouth_distance: float = f_float(
        "the person's preference: how far before the lips the spoon stops at the mouth (at_mouth, along the face's "
        "facing direction: the person's choice, else the configured waypoint's; 0: no such waypoint)",
        unit="m",
        minimum=0.0,
        default=0.0,
    )


@message
class PlannerCommand(Message):
    """A request on planner/control."""

    TYPE: ClassVar[str] = "PlannerCommand"

    command: str = f_str("what to do", choices=PLANNER_COMMANDS)
    cycles: int = f_int("for start: feeding cycles to run (0: the planner's --cycles)", default=0)
    speed_scale: float | None = f_float(
        "for set: the speed preference, within [planner] speed_scale_min..1 (absent: unchanged)",
        minimum=0.0,
        maximum=1.0,
        optional=True,
    )
    mouth_distance: float | None = f_float(
        "for set: how far before the lips the spoon stops, within [planner] mouth_distance_min..max (absent: "
        "unchanged)",
        unit="m",
        minimum=0.0,
        optional=True,
    )


@message
class PlannerReply(Message):
    """The answer on planner/control: accepted or not, the resulting state, and why."""

    TYPE: ClassVar[str] = "PlannerReply"

    ok: bool = f_bool("the command was accepted")
    state: str = f_str("sequencer state after the command", choices=PLANNER_STATES)
    message: str = f_str("what happened, or why the command was refused", max_len=1024)
