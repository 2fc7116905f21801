"""The reset after a hold near the face, over the bus: the sim (--imperfect, real time), the perception stand-in and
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
    JOINT_NAMES,
    Contacts,
    HeadPose,
    JointState,
    JointTrajectory,
    SafetyStatus,
    SceneCommand,
    TrajectoryPoint,
)
from tests.integration.conftest import wait_alive
from tests.integration.test_safety import (
    Timed,
    latest_q,
    real_time_sim,
    reset,
    sim_status,
    start_safety,
    timed_streams,
    wait_gate_open,
)
from tests.scenarios.definitions import AT_MOUTH, NEAR_PERSON
from tests.support import ServiceProcess, wait_for

pytestmark = pytest.mark.integration
KEYS = Keys()


@pytest.fixture(scope="module")
def sim(hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """The sim at real time with its imperfections on (friction, payload, sensor noise), with the paper's rigid spoon:
    a head pressing 15 N on the held spoon is what the force-limited holder would let go of at 10 N."""
    yield from real_time_sim(hub, logdir, "--imperfect", "--rigid-spoon")


@pytest.fixture(scope="module")
def streams(sim: ServiceProcess, bus: zenoh.Session) -> Iterator[dict[str, Timed]]:
    yield from timed_streams(sim, bus, "js", "status", "safety", "contacts", "head", "traj")


@pytest.fixture(scope="module")
def safety(sim: ServiceProcess, perception: ServiceProcess, hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """One monitor for the module, never restarted: every trip is reset through safety/reset."""
    proc = start_safety(hub, logdir, "--reaction", "hold", "--rigid-spoon", name="safety_reset")
    try:
        yield proc
    finally:
        proc.stop()


def _head(streams: dict[str, Timed]) -> HeadPose:
    h = streams["head"].last()
    assert isinstance(h, HeadPose)
    return h


def _to_the_mouth(sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed]) -> None:
    if float(np.abs(latest_q(streams) - np.array(AT_MOUTH)).max()) <= 1e-3:
        return
    ident = f"to-mouth-{time.monotonic_ns()}"
    far = float(np.abs(latest_q(streams) - np.array(NEAR_PERSON)).max()) > 0.05
    points = ((TrajectoryPoint(positions=NEAR_PERSON, time_from_start=4.0),) if far else ()) + (
        TrajectoryPoint(positions=AT_MOUTH, velocities=(0.0,) * 6, time_from_start=5.5 if far else 2.0),
    )
    t0 = time.monotonic()
    bus.put(
        KEYS.trajectory,
        JointTrajectory(id=ident, source="test", phase="approach", joint_names=JOINT_NAMES, points=points).encode(),
    )
    _, st = wait_alive(
        sim, lambda: sim_status(streams, t0, lambda m: m.trajectory_id == ident and m.state != "executing"), 30, ident
    )
    assert st.state == "idle", f"{st.state}: {st.reason}; safety: {streams['safety'].last()}"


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
