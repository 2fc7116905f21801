"""The sim's fail-safe safety gate: hold when safety's heartbeats stop (pure: wall time passed in).

States (an explicit machine, :func:`step`):

* ``disarmed`` -- no heartbeat seen and ``--require-safety`` not given: every
  trajectory is accepted (a stack without a safety service stays usable);
* ``waiting`` -- ``--require-safety`` and no heartbeat yet: only holds accepted;
* ``ok`` -- the latest heartbeat says ok and is fresh: everything accepted;
* ``blocked`` -- the latest heartbeat says tripped/fault: only holds, and the
  safety service's own motions (source ``safety``, its retract) are accepted;
* ``lost`` -- heartbeats stopped for longer than the timeout, or the safety
  service's liveliness token vanished (a killed process, within milliseconds): the sim holds at
  once and, latched, accepts only holds until the safety service is back *and*
  has passed through a non-ok state to ok (its start-up check or a granted reset);
* ``recovering`` -- lost, and a non-ok heartbeat has arrived since: the next ok
  heartbeat leads back to ``ok``.

Once armed (first heartbeat, or required) the gate never disarms.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class GateState(enum.Enum):
    DISARMED = "disarmed"
    WAITING = "waiting"
    OK = "ok"
    BLOCKED = "blocked"
    LOST = "lost"
    RECOVERING = "recovering"


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """A SafetyStatus arrived with this state (ok | tripped | fault)."""

    state: str
    reason: str = ""


@dataclass(frozen=True, slots=True)
class Tick:
    """Wall-clock check: ``age_s`` since the last heartbeat (None: none yet)."""

    age_s: float | None


@dataclass(frozen=True, slots=True)
class Gone:
    """The safety service's liveliness token disappeared (its process died)."""


GateEvent = Heartbeat | Tick | Gone


@dataclass(frozen=True, slots=True)
class GateHold:
    """Command: hold the arm now, for ``reason``."""

    reason: str


def step(state: GateState, event: GateEvent, *, timeout_s: float) -> tuple[GateState, list[GateHold]]:
    """Next gate state and the commands (a hold when the heartbeat is lost)."""
    G = GateState  # noqa: N806 - a short alias keeps the table readable
    if isinstance(event, Gone):
        if state in (G.OK, G.BLOCKED, G.RECOVERING):
            return G.LOST, [GateHold("safety service gone (liveliness token lost): holding")]
        return state, []
    if isinstance(event, Tick):
        armed = state not in (G.DISARMED, G.WAITING, G.LOST)
        if armed and event.age_s is not None and event.age_s > timeout_s:
            ms = event.age_s * 1000
            return G.LOST, [GateHold(f"safety heartbeat lost ({ms:.0f} ms > {timeout_s * 1000:.0f} ms): holding")]
        return state, []
    ok = event.state == "ok"
    if state in (G.DISARMED, G.WAITING, G.OK, G.BLOCKED):
        return (G.OK if ok else G.BLOCKED), []
    if state is G.LOST:
        return (G.LOST if ok else G.RECOVERING), []
    # RECOVERING
    return (G.OK if ok else G.RECOVERING), []


def accepts(state: GateState, *, source: str) -> bool:
    """Whether a non-hold trajectory from ``source`` may run in this state (holds always may)."""
    if state in (GateState.DISARMED, GateState.OK):
        return True
    return state is GateState.BLOCKED and source == "safety"


def refusal(state: GateState, last_reason: str) -> str:
    """Why a non-hold trajectory is refused in this state."""
    if state is GateState.WAITING:
        return "no safety/status heartbeat yet (--require-safety): start feeding-safety"
    if state is GateState.BLOCKED:
        return f"safety is not ok ({last_reason or 'tripped/fault'}): clear it with a safety/reset request"
    if state is GateState.LOST:
        return "safety heartbeat lost: restart feeding-safety (or resume it) and reset it"
    return "safety heartbeat back but not reset yet: send a safety/reset request"
