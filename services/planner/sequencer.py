"""The feeding-cycle sequencer: an explicit state machine (pure; no Zenoh, no clock).

One function, :func:`transition`, takes the sequencer's state and an event
(a control command, a segment's outcome, a safety verdict) and returns the
next state, the commands for the node to carry out and whether the event was
accepted (with a message for the control reply). The node executes the
commands: plan and send a segment, hold, cancel the segment in flight.

Safety wins: a safety verdict other than ``ok`` aborts whatever runs, and the
planner sends nothing more (the safety service holds the arm); only a new
``start`` after the verdict is ``ok`` again runs a cycle.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass


class State(enum.Enum):
    IDLE = "idle"
    RUNNING = "running"
    PAUSED = "paused"
    RETURNING = "returning"  # going home slowly after an abort
    DONE = "done"
    ABORTED = "aborted"
    FAULT = "fault"  # the planner itself failed (a bug): holding, until a start or home


# -- events


@dataclass(frozen=True, slots=True)
class Start:
    cycles: int  # feeding cycles to run, >= 1


@dataclass(frozen=True, slots=True)
class Pause:
    pass


@dataclass(frozen=True, slots=True)
class Resume:
    pass


@dataclass(frozen=True, slots=True)
class Abort:
    pass


@dataclass(frozen=True, slots=True)
class Home:
    """Take the arm home slowly from rest (the caregiver's 'return home' after a stop or a trip)."""


@dataclass(frozen=True, slots=True)
class SegmentDone:
    pass


@dataclass(frozen=True, slots=True)
class SegmentFailed:
    reason: str  # why it was not executed or not completed
    preempted: bool = False  # another sender's motion took over the sim (the safety hold, say): not our failure


@dataclass(frozen=True, slots=True)
class Safety:
    ok: bool  # the safety service's verdict is ok
    reason: str = ""  # its reason when not ok


@dataclass(frozen=True, slots=True)
class GiveUp:
    reason: str  # why the cycle cannot go on (the person did not come back in time): the spoon goes home


@dataclass(frozen=True, slots=True)
class Fault:
    reason: str  # what went wrong in the planner (the exception, in words): the traceback is in its log


Event = Start | Pause | Resume | Abort | Home | SegmentDone | SegmentFailed | Safety | GiveUp | Fault

HOME_REQUESTED = "home requested"


# -- commands


@dataclass(frozen=True, slots=True)
class Execute:
    index: int  # plan and send the segment to this waypoint, from the current state


@dataclass(frozen=True, slots=True)
class ReturnHome:
    pass  # plan and send a slow PTP to the last waypoint (home)


@dataclass(frozen=True, slots=True)
class Hold:
    reason: str  # hold the arm where it is


@dataclass(frozen=True, slots=True)
class Cancel:
    pass  # forget the segment in flight (plan, wait): send nothing more for it


Command = Execute | ReturnHome | Hold | Cancel

ACTIVE = (State.RUNNING, State.PAUSED, State.RETURNING)


@dataclass(frozen=True, slots=True)
class Sequencer:
    """Everything the sequencer remembers."""

    n_waypoints: int  # waypoints in one cycle
    require_safety: bool = False  # refuse to start before a safety 'ok' was seen
    state: State = State.IDLE
    cycle: int = 0  # cycle under way, from 1
    cycles: int = 0  # cycles asked for
    index: int = 0  # waypoint under way
    reached: int = 0  # waypoints reached in this cycle
    reason: str = ""  # why it stopped ('' if it did not)
    preempted: bool = False  # it stopped because another sender's motion preempted the segment
    safety: bool | None = None  # last safety verdict ok (None: none seen)


@dataclass(frozen=True, slots=True)
class Transition:
    seq: Sequencer
    commands: tuple[Command, ...] = ()
    accepted: bool = True
    message: str = ""


def _unsafe_to_move(seq: Sequencer, then: str) -> Transition | None:
    """The refusal of a command that starts a motion while the safety verdict does not allow one (None: it does)."""
    if seq.safety is False:
        return _refuse(seq, f"the safety service reports tripped: reset it, then {then}")
    if seq.require_safety and seq.safety is None:
        return _refuse(seq, "no safety/status seen yet and require_safety is set: start the safety service")
    return None


def _refuse(seq: Sequencer, message: str) -> Transition:
    return Transition(seq, (), False, message)


def transition(seq: Sequencer, event: Event) -> Transition:  # noqa: C901 - one flat table of cases
    """The next state and the commands for ``event``."""
    s = seq.state
    replace = dataclasses.replace
    if isinstance(event, Safety):
        if event.ok:
            return Transition(replace(seq, safety=True))
        tripped = replace(seq, safety=False)
        reason = f"safety: {event.reason}" if event.reason else "safety"
        if s in ACTIVE:
            return Transition(replace(tripped, state=State.ABORTED, reason=reason), (Cancel(),), True, reason)
        if s is State.ABORTED and seq.preempted:
            # The safety service's hold preempted the segment just before its verdict arrived: say why.
            return Transition(replace(tripped, reason=reason))
        return Transition(tripped)
    if isinstance(event, Fault):
        # Whatever ran is cancelled and held: nothing the planner was doing can be trusted to end on its own.
        hold = () if seq.safety is False else (Hold(event.reason),)  # tripped: the safety service holds
        return Transition(replace(seq, state=State.FAULT, reason=event.reason), (Cancel(), *hold), True, event.reason)
    if isinstance(event, Start):
        if s in ACTIVE:
            return _refuse(seq, f"already {s.value}: pause, resume or abort it first")
        if (unsafe := _unsafe_to_move(seq, "start again")) is not None:
            return unsafe
        if event.cycles < 1:
            return _refuse(seq, f"cycles must be at least 1, got {event.cycles}")
        nxt = replace(
            seq, state=State.RUNNING, cycle=1, cycles=event.cycles, index=0, reached=0, reason="", preempted=False
        )
        return Transition(nxt, (Execute(0),), True, f"started: {event.cycles} cycle(s)")
    if isinstance(event, Pause):
        if s is not State.RUNNING:
            return _refuse(seq, f"nothing to pause: the planner is {s.value}")
        return Transition(replace(seq, state=State.PAUSED), (Cancel(), Hold("paused")), True, "paused: holding")
    if isinstance(event, Resume):
        if s is not State.PAUSED:
            return _refuse(seq, f"nothing to resume: the planner is {s.value}")
        return Transition(replace(seq, state=State.RUNNING), (Execute(seq.index),), True, "resumed")
    if isinstance(event, Abort):
        if s not in (State.RUNNING, State.PAUSED):
            return _refuse(seq, f"nothing to abort: the planner is {s.value}")
        nxt = replace(seq, state=State.RETURNING, reason="abort requested")
        return Transition(nxt, (Cancel(), Hold("abort"), ReturnHome()), True, "aborting: returning home slowly")
    if isinstance(event, Home):
        if s in ACTIVE:
            return _refuse(seq, f"the planner is {s.value}: pause or abort it first")
        if (unsafe := _unsafe_to_move(seq, "return home")) is not None:
            return unsafe
        nxt = replace(seq, state=State.RETURNING, reason=HOME_REQUESTED, preempted=False)
        return Transition(nxt, (ReturnHome(),), True, "returning home slowly")
    if isinstance(event, GiveUp):
        if s is not State.RUNNING:
            return Transition(seq)  # a late report of a cancelled segment
        nxt = replace(seq, state=State.RETURNING, reason=event.reason)
        return Transition(nxt, (Cancel(), Hold(event.reason), ReturnHome()), True, f"{event.reason}: returning home")
    if isinstance(event, SegmentDone):
        if s is State.RETURNING:
            if seq.reason == HOME_REQUESTED:
                return Transition(replace(seq, state=State.IDLE, reason="the arm is home, as asked"))
            home = "aborted on request" if seq.reason == "abort requested" else seq.reason
            return Transition(replace(seq, state=State.ABORTED, reason=f"{home}; the arm is home"))
        if s is not State.RUNNING:
            return Transition(seq)  # a late report of a cancelled segment
        reached = seq.reached + 1
        if seq.index + 1 < seq.n_waypoints:
            nxt = replace(seq, index=seq.index + 1, reached=reached)
            return Transition(nxt, (Execute(nxt.index),))
        if seq.cycle < seq.cycles:
            nxt = replace(seq, cycle=seq.cycle + 1, index=0, reached=0)
            return Transition(nxt, (Execute(0),))
        return Transition(replace(seq, state=State.DONE, reached=reached))
    if isinstance(event, SegmentFailed):
        if s not in (State.RUNNING, State.RETURNING):
            return Transition(seq)
        nxt = replace(seq, state=State.ABORTED, reason=event.reason, preempted=event.preempted)
        hold = () if seq.safety is False else (Hold(event.reason),)  # tripped: the safety service holds
        return Transition(nxt, hold, True, event.reason)
    raise AssertionError(f"unknown event {event!r}")  # a programming error
