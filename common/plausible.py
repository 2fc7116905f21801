"""Whether a received state message can be a measurement of this cell (pure: wall time passed in).

A message that decodes can still be no measurement at all: a joint state from before the last one,
joints outside the arm's limits or further from the last state than the arm can move in the time
between them, joints named in another order, a head 10 km away. Taken as the latest, such a state
would trip the safety monitor, seed the IK from nowhere or plan a segment from where the arm is not.
Each receiver runs its inputs through these checks and reports what they refuse.

Stamps must go forward; a new sequence is taken only after ``resync_after_s`` of wall time in which
nothing was accepted (a restarted sim starts again at 0, a replay from its own start), so a stream of
old stamps cannot take over while the live one runs. A joint state that comes forward after such a
silence is still judged against the last one (a far one is refused: it could be the first of a forgery).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from common.messages import JOINT_NAMES, JointState

Array = npt.NDArray[np.float64]

UR5E_JOINT_VELOCITY = 3.14
"""rad/s, every joint (UR5e datasheet; the sim's sim.velocity_limits)."""

LIMIT_MARGIN_RAD = 0.05
"""rad a measured joint may be outside its limit (encoder noise, the servo's overshoot at a limit)."""

JUMP_MARGIN_RAD = 0.05
"""rad a joint may move beyond what its velocity limit allows between two states (noise, timing)."""

JUMP_SPEED_FACTOR = 1.25
"""The sim never commands a joint faster than its limit and its servo tracks the reference with feed-forward;
over any interval a measured joint moving a quarter faster than the limit (plus the margin) is not this arm."""

WORKSPACE_RADIUS_M = 3.0
"""m from the robot's base: the arm (0.85 m reach and the spoon), the person, the table and the chair all lie
within it; a position beyond is no part of this cell."""


class StampOrder:
    """The stamps of one input stream: forward only (``strict``: never equal), a new sequence after silence."""

    def __init__(self, *, strict: bool, resync_after_s: float, max_ahead_s: float | None = None) -> None:
        self.strict = strict
        self.resync_after_s = resync_after_s  # s of wall time without an accepted message: a new sequence is taken
        self.max_ahead_ns = None if max_ahead_s is None else round(max_ahead_s * 1e9)  # largest forward step
        self.last_ns: int | None = None
        self.last_wall: float | None = None

    def resyncing(self, wall: float) -> bool:
        """Nothing accepted for ``resync_after_s`` (or ever): the next message starts a new sequence."""
        return self.last_wall is None or wall - self.last_wall > self.resync_after_s

    def problem(self, stamp_ns: int, wall: float, *, what: str) -> str | None:
        """Why ``stamp_ns`` cannot follow the last accepted stamp (None: it can). Changes nothing."""
        if self.resyncing(wall) or self.last_ns is None:
            return None
        back = stamp_ns < self.last_ns or (self.strict and stamp_ns == self.last_ns)
        if back:
            return (
                f"stamp {stamp_ns * 1e-9:.6f} s is not after the last {what}'s {self.last_ns * 1e-9:.6f} s "
                "(an old or replayed message)"
            )
        if self.max_ahead_ns is not None and stamp_ns - self.last_ns > self.max_ahead_ns:
            return (
                f"stamp {stamp_ns * 1e-9:.6f} s is {(stamp_ns - self.last_ns) * 1e-9:.3f} s after the last {what}'s, "
                f"more than {self.max_ahead_ns * 1e-9:g} s (not the live stream)"
            )
        return None

    def accept(self, stamp_ns: int, wall: float) -> None:
        self.last_ns, self.last_wall = stamp_ns, wall


class JointStateFilter:
    """Joint states that can be measurements of the arm: UR order, inside the limits, reachable from the last one.

    ``check`` remembers an accepted state and returns None, or returns why the state is refused and
    forgets nothing (a refused state never becomes the one the next is compared with).
    """

    def __init__(
        self,
        lower: Sequence[float] | Array,
        upper: Sequence[float] | Array,
        *,
        velocity: Sequence[float] | Array | float = UR5E_JOINT_VELOCITY,
        resync_after_s: float,
        max_ahead_s: float | None = None,
    ) -> None:
        # Plain tuples: six joints at up to 2 kHz (the sim at --speed 8) are checked faster without numpy.
        self.lower = tuple(float(x) - LIMIT_MARGIN_RAD for x in lower)
        self.upper = tuple(float(x) + LIMIT_MARGIN_RAD for x in upper)
        v = np.broadcast_to(np.asarray(velocity, dtype=np.float64), (len(JOINT_NAMES),))
        self.speed = tuple(JUMP_SPEED_FACTOR * float(x) for x in v)  # rad/s, the fastest a measurement may move
        self.stamps = StampOrder(strict=True, resync_after_s=resync_after_s, max_ahead_s=max_ahead_s)
        self.last_q: tuple[float, ...] | None = None

    def check(self, js: JointState, wall: float) -> str | None:
        """None if ``js`` (received at wall time ``wall`` s) is plausible, and it becomes the last; else why not."""
        if js.name != JOINT_NAMES:
            return f"JointState.name: expected the UR order {list(JOINT_NAMES)}, got {list(js.name)}"
        q = js.position
        for j, (x, lo, hi) in enumerate(zip(q, self.lower, self.upper, strict=True)):
            if not lo <= x <= hi:
                return f"{JOINT_NAMES[j]} = {x:.4f} rad is outside its limits [{lo:.4f}, {hi:.4f}] (margin included)"
        last_ns = self.stamps.last_ns
        # After a silence a stream that starts again from an earlier stamp (a restarted sim) is a new sequence;
        # one that goes on forward is still judged against the last state, only not on how far ahead it is (a
        # real gap): a state from nowhere that happens to come first after a stall is no new sequence.
        restart = self.last_q is None or last_ns is None or (self.stamps.resyncing(wall) and js.stamp_ns <= last_ns)
        if not restart:
            assert last_ns is not None and self.last_q is not None
            if not self.stamps.resyncing(wall):
                why = self.stamps.problem(js.stamp_ns, wall, what="joint state")
                if why is not None:
                    return why
            dt = (js.stamp_ns - last_ns) * 1e-9
            for j, (x, x0, speed) in enumerate(zip(q, self.last_q, self.speed, strict=True)):
                allowed = speed * dt + JUMP_MARGIN_RAD
                if abs(x - x0) > allowed:
                    return (
                        f"{JOINT_NAMES[j]} moved {abs(x - x0):.4f} rad in {dt:.4f} s since the last joint state, "
                        f"more than {allowed:.4f} rad ({speed:g} rad/s + {JUMP_MARGIN_RAD:g}): "
                        "not a measurement of this arm"
                    )
        self.stamps.accept(js.stamp_ns, wall)
        self.last_q = q
        return None


def outside_workspace(what: str, points: Mapping[str, Sequence[float] | None]) -> str | None:
    """Why one of ``points`` (m, robot base frame; None: absent) lies outside the cell, or None."""
    for name, p in points.items():
        if p is None:
            continue
        r = math.sqrt(sum(float(x) * float(x) for x in p))
        if r > WORKSPACE_RADIUS_M:
            return f"{what}.{name} is {r:.1f} m from the robot's base, outside the {WORKSPACE_RADIUS_M:g} m cell"
    return None
