"""What the feeding app says, in plain words, from the latest statuses (pure: the ages are passed in).

The page shows only what :func:`view` returns. A status older than ``STALE_S`` of wall time is not
shown as it was: the robot's state, the safety state and the forces then read "unknown", never a
stale "ok" (issue 16 req. 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.messages import Contacts, PlannerStatus, SafetyStatus, SimStatus

STALE_S = 1.0
"""s of wall time: a status older than this is not shown as current (planner 10 Hz, safety 50 Hz, sim 20 Hz)."""

WAYPOINT_WORDS = {
    "home": "going to the rest position",
    "safe_height": "moving over the plate",
    "at_plate": "taking food from the plate",
    "pre_person": "bringing the spoon towards you",
    "near_person": "coming up to your mouth",
    "at_mouth": "at your mouth: take the bite",
    "retract": "moving the spoon back",
    "return_home": "going back to the rest position",
}
"""Each of the paper's waypoints (§2.6) as the person hears it; another name is shown as it is."""


@dataclass(frozen=True, slots=True)
class Inputs:
    """The latest of each status and its age (s of wall time since it arrived; None: none yet)."""

    planner: PlannerStatus | None = None
    planner_age: float | None = None
    safety: SafetyStatus | None = None
    safety_age: float | None = None
    sim: SimStatus | None = None
    sim_age: float | None = None
    contacts: Contacts | None = None
    contacts_age: float | None = None


def _fresh(age: float | None) -> bool:
    return age is not None and age <= STALE_S


def robot_words(p: PlannerStatus | None, age: float | None, sim: SimStatus | None, sim_age: float | None) -> str:
    """The robot's state in a sentence."""
    if p is None or not _fresh(age):
        return "Robot state unknown: no word from the planner"
    holding = sim is not None and _fresh(sim_age) and sim.state == "holding"
    doing = WAYPOINT_WORDS.get(p.waypoint, p.waypoint or "starting")
    if p.state == "running":
        if p.waiting:
            return f"Waiting for you: {p.waiting}"
        return f"Taking a bite: {doing} ({round(p.progress * 100)} %)"
    if p.state == "paused":
        return "Paused: the spoon holds still. Press Resume to go on"
    if p.state == "returning":
        return f"Going back to the rest position ({round(p.progress * 100)} %)"
    if p.state == "done":
        return "Bite done. Press Next bite when you are ready"
    if p.state == "aborted":
        why = f": {p.reason}" if p.reason else ""
        return f"Stopped{why}" + (" (holding still)" if holding else "")
    if p.state == "fault":
        why = f" ({p.reason})" if p.reason else ""
        return f"The robot has a fault and holds still{why}. Ask your caregiver: Return home starts again"
    return "Ready. Press Next bite when you are ready"


def safety_words(s: SafetyStatus | None, age: float | None) -> tuple[str, str]:
    """(state, sentence): ok | stopped | unknown, and what it means."""
    if s is None or not _fresh(age):
        return "unknown", "Safety state unknown: no word from the safety monitor"
    if s.state == "ok":
        return "ok", "Safety monitor: all clear"
    what = "stopped the robot" if s.state == "tripped" else "has a fault and holds the robot"
    return "stopped", f"Safety monitor {what}: {s.reason or s.estimator}"


def view(inp: Inputs) -> dict[str, Any]:
    """Everything the page shows, as JSON-ready values."""
    p = inp.planner if _fresh(inp.planner_age) else None
    safety_state, safety_text = safety_words(inp.safety, inp.safety_age)
    s = inp.safety if safety_state != "unknown" else None
    c = inp.contacts if _fresh(inp.contacts_age) else None
    return {
        "robot": robot_words(inp.planner, inp.planner_age, inp.sim, inp.sim_age),
        "state": p.state if p else "unknown",
        "waypoint": p.waypoint if p else "",
        "progress": round(p.progress, 3) if p else None,
        "waiting": p.waiting if p else "",
        "safety": safety_state,
        "safety_text": safety_text,
        "force_estimated": round(s.filtered_n, 2) if s else None,
        "force_threshold": round(s.threshold_n, 2) if s else None,
        "force_true": round(c.person_n, 2) if c else None,
        "speed_scale": round(p.speed_scale, 2) if p else None,
        "mouth_distance": round(p.mouth_distance, 3) if p else None,
        "holding": bool(inp.sim and _fresh(inp.sim_age) and inp.sim.state == "holding"),
    }
