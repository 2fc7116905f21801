"""The reset after a hold near the face, over the bus: the sim (--imperfect, in lockstep), the perception stand-in and
the safety service (reaction hold) as processes; ground truth (sim/truth/contacts) read here, never by the monitor.

A reset refused while the head really presses on the held spoon must say it is a real contact, in the reply and in
the heartbeat, and be granted once the head is back, from the same monitor (no restart).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.keys import Keys
from common.messages import (
    Contacts,
    HeadPose,
    JointState,
    SafetyStatus,
    SceneCommand,
)
from tests.integration.conftest import wait_alive
from tests.integration.test_safety import (
    Timed,
    latest_q,
    lockstep_perception,
    lockstep_sim,
    reset,
    start_monitor,
    timed_streams,
    wait_gate_open,
)
from tests.integration.test_safety_scenarios import goto
from tests.scenarios.definitions import ABOVE_PLATE, AT_MOUTH, NEAR_PERSON
from tests.support import ServiceProcess, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("lockstep")]  # lockstep: one stack at a time
KEYS = Keys()


@pytest.fixture(scope="module")
def sim(hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """The sim at real time with its imperfections on (friction, payload, sensor noise), with the paper's rigid spoon:
    a head pressing 15 N on the held spoon is what the force-limited holder would let go of at 10 N. In lockstep: the
    refusal is about what the monitor knows, not how soon."""
    yield from lockstep_sim(hub, logdir, "--imperfect", "--rigid-spoon")


@pytest.fixture(scope="module")
def perception(sim: ServiceProcess, hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    yield from lockstep_perception(hub, logdir)


@pytest.fixture(scope="module")
def streams(sim: ServiceProcess, bus: zenoh.Session, safety: ServiceProcess) -> Iterator[dict[str, Timed]]:
    """Once the monitor is up: the lockstep sim's first step waits for it."""
    yield from timed_streams(sim, bus, "js", "status", "safety", "contacts", "head", "traj")


@pytest.fixture(scope="module")
def safety(sim: ServiceProcess, perception: ServiceProcess, hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """One monitor for the module, never restarted: every trip is reset through safety/reset."""
    proc = start_monitor(hub, logdir, "--lockstep", "--reaction", "hold", "--rigid-spoon", name="safety_reset")
    try:
        yield proc
    finally:
        proc.stop()


def _head(streams: dict[str, Timed]) -> HeadPose:
    h = streams["head"].last()
    assert isinstance(h, HeadPose)
    return h


def _to_the_mouth(sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed]) -> None:
    """The arm to AT_MOUTH the way the scenarios bring it: over the plate, 6 s from there to NEAR_PERSON, 2 s in (at
    most 0.44 of the body model's speed limit on the way, tests/scenarios). Straight from the folded home instead, the
    spoon swings 34 mm over the forehead at 0.6 of the skull's limit, and the monitor held it, rightly, once."""
    if float(np.abs(latest_q(streams) - np.array(AT_MOUTH)).max()) <= 1e-3:
        return
    if float(np.abs(latest_q(streams) - np.array(NEAR_PERSON)).max()) > 0.05:
        far = float(np.abs(latest_q(streams) - np.array(ABOVE_PLATE)).max())
        if far > 1e-3:
            goto(sim, bus, streams, f"to-plate-{time.monotonic_ns()}", (ABOVE_PLATE, max(2.0, 2.5 * far)))
        goto(sim, bus, streams, f"to-near-{time.monotonic_ns()}", (NEAR_PERSON, 6.0), phase="approach")
    goto(sim, bus, streams, f"to-mouth-{time.monotonic_ns()}", (AT_MOUTH, 2.0), phase="approach")


def _first(streams: dict[str, Timed], key: str, t0: float, pred: Callable[[object], bool]) -> object | None:
    return next((m for _, m in streams[key].since(t0) if pred(m)), None)


def _at_rest(streams: dict[str, Timed]) -> bool:
    js = streams["js"].last()
    return isinstance(js, JointState) and float(np.max(np.abs(js.velocity))) < 0.01


def _truth_now(streams: dict[str, Timed]) -> Contacts:
    c = streams["contacts"].last()
    assert isinstance(c, Contacts)
    return c


def test_a_reset_refused_while_the_head_presses_on_the_held_spoon_says_it_is_a_real_contact(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed], safety: ServiceProcess
) -> None:
    """The head leans slowly into the spoon and stays: the estimators hold the arm, and the reset is refused with
    a reply and a heartbeat that say a real contact holds it (the truth: the head on the spoon); granted once the
    head is back."""
    wait_gate_open(sim, bus, streams, safety)
    _to_the_mouth(sim, bus, streams)
    t0 = time.monotonic()
    bus.put(KEYS.scene_command, SceneCommand(head_offset=(-0.06, 0.0, 0.0), head_speed=0.02).encode())
    try:
        wait_for(
            lambda: _first(streams, "safety", t0, lambda m: isinstance(m, SafetyStatus) and m.state == "tripped"),
            10,
            "a trip on the lean",
        )
        # The neck goes on pressing after the hold (0.02 m/s to 6 cm, 3 cm past the lips: ~30 N on the 1 N/mm
        # neck): judged once the head presses hard and the arm is still.
        wait_alive(sim, lambda: _at_rest(streams) and _truth_now(streams).person_n > 15.0, 10, "pressed and at rest")
        refused = reset(bus)
        truth = _truth_now(streams)
        assert not refused.ok and "a real contact at rest" in refused.reason, f"{refused}; truth {truth}"
        beat = wait_for(
            lambda: (m := streams["safety"].last()) is not None and "reset refused" in m.reason and m,  # type: ignore[attr-defined]
            5,
            "the refusal in the heartbeat",
        )
        assert "a real contact at rest" in beat.reason, beat
    finally:
        bus.put(KEYS.scene_command, SceneCommand(head_offset=(0.0, 0.0, 0.0), head_speed=0.1).encode())
    wait_alive(sim, lambda: abs(_head(streams).offset[0]) < 0.002, 10, "the head back at rest")
    reply = wait_for(lambda: (r := reset(bus)).ok and r, 10, "reset granted once the head is back", 0.5)
    assert reply.state == "ok"
