"""Which scene commands the sim takes (pure): the person moves only within its own travel.

A command that asks for more (a head offset beyond the neck's slides, a turn beyond its range, a
hand outside the cell) is refused whole, with the reason: it was clipped before, silently, so a
head sent 10 km away leaned to the end of its travel instead.
"""

from __future__ import annotations

from common.messages import SceneCommand
from common.plausible import outside_workspace

_EPS = 1e-9


def scene_command_problem(cmd: SceneCommand, *, neck_range: float, yaw_range: float) -> str | None:
    """Why the sim refuses ``cmd`` (None: it takes it). ``neck_range`` m and ``yaw_range`` rad are ± travels."""
    if cmd.head_offset is not None and max(abs(v) for v in cmd.head_offset) > neck_range + _EPS:
        shown = ", ".join(f"{v:.3f}" for v in cmd.head_offset)
        return f"SceneCommand.head_offset ({shown}) m is beyond the neck's ±{neck_range:g} m travel"
    if cmd.head_yaw is not None and abs(cmd.head_yaw) > yaw_range + _EPS:
        return f"SceneCommand.head_yaw {cmd.head_yaw:.3f} rad is beyond the neck's ±{yaw_range:g} rad turn"
    if not cmd.park_hand:
        return outside_workspace("SceneCommand", {"hand_center": cmd.hand_center})
    return None
