"""The mouth follower's hand-overs to the sim, and what a refused one asks for (pure: the sim's status is passed in).

Each motion the follower sends takes over the one the sim runs at its ``start_ns`` (services/planner/follow.py).
The sim refuses a hand-over that would step its commanded reference, and goes on with the motion it had
(services/sim/core.py). Only the sim's own word counts as a refusal (:func:`refused`). What a refusal asks for
is :meth:`Refusals.refused`'s:

* :class:`Replan` -- plan the next motion from the one the sim goes on with;
* :class:`Halt` -- the arm must not go on: a refused *stopping* motion (the motion the sim goes on with is the
  one the follower wanted stopped), or ``limit`` refusals in a row (the follower cannot hand over at all: 1414
  in a row were seen, the arm going on meanwhile). The follower then asks the sim for its own hold (robot/stop)
  and ends the segment with the reason, the sim's words in it.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.messages import SimStatus
from common.trajectory import Plan
from services.planner.online import JointMotion

REFUSED_AFTER_S = 0.3  # s of sim time (x the pace above real time) after its start, a trajectory not taken is refused


@dataclass(slots=True)
class Sent:
    """One motion the follower sent."""

    trajectory_id: str
    motion: JointMotion
    plan: Plan  # the joint trajectory as the sim interpolates it
    handover: float  # s of sim time the motion was planned to start
    started: float | None = None  # s of sim time the sim took it (sim/status)
    stopping: bool = False  # the motion stops the spoon where it is (the face not seen)

    @property
    def start(self) -> float:
        return self.handover if self.started is None else self.started


def refused(st: SimStatus, sent: Sent, speed: float) -> bool:
    """The sim refused ``sent``, as its status says: its reason names the refusal, or a status stamped well after
    the hand-over shows another motion. Judged on the statuses seen, not on the joint states' clock: a status late
    on its way (the planner's callbacks behind, a loaded machine) must not read as a refusal, or the next motion
    would be planned from the one the arm has left, and the hand-over would step the reference."""
    if st.reason.startswith(_refusal_prefix(sent)):
        return True
    return st.stamp_ns * 1e-9 > sent.handover + REFUSED_AFTER_S * max(speed, 1.0)


@dataclass(frozen=True, slots=True)
class Replan:
    """Plan the next motion from the one the sim goes on with."""


@dataclass(frozen=True, slots=True)
class Halt:
    """Ask the sim for its own hold and end the segment: ``reason`` says why, in the sim's words where it gave any."""

    reason: str


class Refusals:
    """The hand-overs the sim refused in a row (one segment), and what each refusal asks for."""

    def __init__(self, limit: int) -> None:
        self.limit = limit  # refusals in a row that end the segment ([planner.mouth] max_refused_handovers)
        self.in_row = 0

    def taken(self) -> None:
        """The sim took a motion over: the refusals in a row start again from none."""
        self.in_row = 0

    def refused(self, st: SimStatus, sent: Sent, waypoint: str) -> Replan | Halt:
        """The sim refused ``sent`` (:func:`refused`), ``st`` being the status that says so."""
        self.in_row += 1
        why = sim_reason(st, sent)
        if sent.stopping:
            return Halt(f"{waypoint}: the sim refused the stopping motion {sent.trajectory_id}: {why}")
        if self.in_row >= self.limit:
            return Halt(f"{waypoint}: the sim refused {self.in_row} hand-overs in a row; the last: {why}")
        return Replan()


def sim_reason(st: SimStatus, sent: Sent) -> str:
    """The sim's reason for refusing ``sent``, or (a status that shows another motion, no reason) what it shows."""
    if st.reason.startswith(_refusal_prefix(sent)):
        return st.reason
    return (
        f"{sent.trajectory_id!r} was not taken by sim time {st.stamp_ns * 1e-9:.3f} s (its start "
        f"{sent.handover:.3f} s); the sim is {st.state} with {st.trajectory_id or 'nothing'!r}"
        + (f": {st.reason}" if st.reason else "")
    )


def _refusal_prefix(sent: Sent) -> str:
    return f"hand-over of {sent.trajectory_id!r} refused"  # services/sim/core.py's wording
