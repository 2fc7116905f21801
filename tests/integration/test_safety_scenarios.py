"""The ground-truth scenarios (issue #5 item 5) over the bus: the sim, the perception stand-in and the safety service
as processes, in lockstep (every verdict on inputs of its own sim time, however busy the machine).

The default monitor (config/feeding.toml) against each scenario of tests/scenarios, with
the sim's imperfections on and the perception stand-in between the sim's truth and the
monitor (30 Hz, 60 ms, 3 mm): a perceived head leaning in and a perceived hand in the path
are held before contact (<= 25 N on the person); an unseen hand is knocked aside under 25 N
and the arm held; a waypoint edited into the table is detected <= 30 ms of sim time after
the first true contact on sim/truth/contacts; the paper's large reconfiguration trips
nothing. Ground truth is the sim's own sim/truth/contacts, read only by this test; every
figure is read from the bus.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.config import load_config
from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
    Contacts,
    JointTrajectory,
    PlannerCommand,
    PlannerReply,
    SafetyResetReply,
    SafetyStatus,
    SceneCommand,
    SimStatus,
    TrajectoryPoint,
    decode_any,
)
from common.model import build_robot_model
from services.safety.estimators import Kinematics
from tests.integration.conftest import wait_alive
from tests.integration.test_safety import (
    Timed,
    contact_onset_ns,
    latest_q,
    lockstep_perception,
    lockstep_sim,
    move,
    reset,
    sim_status,
    start_monitor,
    timed_streams,
    wait_gate_open,
)
from tests.scenarios.definitions import ABOVE_PLATE, AT_MOUTH, HOME, NEAR_PERSON, SCENARIOS
from tests.scenarios.runner import _straight_down
from tests.support import ServiceProcess, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("lockstep")]  # lockstep: one stack at a time
KEYS = Keys()
LATENCY_TARGET_MS = 30.0  # issue #5: first true contact to hold (sim time)
FORCE_TARGET_N = 25.0  # issue #5: peak true force on the person
KIN = Kinematics(build_robot_model(load_config()))


@pytest.fixture(scope="module")
def sim(hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """The sim in lockstep with its imperfections on (sensor noise, friction, a heavier spoon): what is judged here
    is in sim time (a latency from the first true contact, forces), not the wall clock's."""
    yield from lockstep_sim(hub, logdir, "--imperfect")


@pytest.fixture(scope="module")
def perception(sim: ServiceProcess, hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    yield from lockstep_perception(hub, logdir)


@pytest.fixture(scope="module")
def streams(sim: ServiceProcess, bus: zenoh.Session, safety: ServiceProcess) -> Iterator[dict[str, Timed]]:
    """Once the monitor is up: the lockstep sim's first step waits for it."""
    yield from timed_streams(sim, bus, "js", "status", "safety", "contacts", "traj")


@pytest.fixture(scope="module")
def safety(sim: ServiceProcess, perception: ServiceProcess, hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """The default monitor, one process for the module (a trip is reset between scenarios)."""
    proc = start_monitor(hub, logdir, "--lockstep", name="safety_default")
    try:
        yield proc
    finally:
        proc.stop()


def _done(s: SimStatus, ident: str) -> bool:
    return s.trajectory_id == ident and s.state in ("idle", "rejected")


def goto(
    sim: ServiceProcess,
    bus: zenoh.Session,
    streams: dict[str, Timed],
    ident: str,
    *points: tuple[tuple[float, ...], float],
    phase: str = "transport",
) -> None:
    """Command ``points`` ((q, t), ...) and wait until the sim has finished them (idle on that id), or until the
    safety service's hold took the arm (a failure, with the monitor's reason)."""
    traj = JointTrajectory(
        id=ident,
        source="test",
        phase=phase,
        joint_names=JOINT_NAMES,
        points=tuple(
            TrajectoryPoint(
                positions=tuple(q), velocities=(0.0,) * 6 if i == len(points) - 1 else None, time_from_start=t
            )
            for i, (q, t) in enumerate(points)
        ),
    )
    t0 = time.monotonic()
    bus.put(KEYS.trajectory, traj.encode())
    _, st = wait_alive(
        sim,
        lambda: sim_status(streams, t0, lambda s: _done(s, ident) or s.trajectory_id.startswith("safety")),
        30,
        f"{ident} done",
    )
    assert st.trajectory_id == ident and st.state == "idle", (
        f"{ident}: {st.trajectory_id} {st.state} ({st.reason}); safety {streams['safety'].last()}"
    )


def ready_at(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed], safety: ServiceProcess, q: tuple[float, ...]
) -> None:
    """Safety ok (a reset if it is latched), the sim's gate open, the arm at ``q``."""
    t0 = time.monotonic()
    beat = wait_alive(safety, lambda: next(iter(streams["safety"].since(t0)), None), 30, "a safety heartbeat")[1]
    if beat.state != "ok":
        wait_for(
            lambda: (r := reseat_and_reset(bus)).ok and r, 15, f"safety reset granted (was {beat.state}: {beat.reason})"
        )
    wait_gate_open(sim, bus, streams, safety)
    far = float(np.abs(latest_q(streams) - np.array(q)).max())
    if far > 1e-3:
        goto(sim, bus, streams, f"to-start-{time.monotonic_ns()}", (q, max(2.0, 2.5 * far)))


def reseat_and_reset(bus: zenoh.Session) -> SafetyResetReply:
    """The caregiver's check before a reset: a spoon that came off is put back on its holder (a no-op while it is
    on), then the reset. Put back while the hand that knocked it off is still leaving, it comes off again: the
    caregiver puts it back until it stays, and the monitor refuses the reset until the holder reads it seated."""
    bus.put(KEYS.scene_command, SceneCommand(reseat_spoon=True).encode())
    return reset(bus)


def first_trip(streams: dict[str, Timed], t0: float) -> SafetyStatus | None:
    for _, m in streams["safety"].since(t0):
        if isinstance(m, SafetyStatus) and m.state == "tripped":
            return m
    return None


def safety_holds(streams: dict[str, Timed], t0: float) -> list[JointTrajectory]:
    return [m for _, m in streams["traj"].since(t0) if isinstance(m, JointTrajectory) and m.source == "safety"]


def contacts(streams: dict[str, Timed], t0: float) -> list[Contacts]:
    return [m for _, m in streams["contacts"].since(t0) if isinstance(m, Contacts)]


def contact_to_hold_ms(truth: list[Contacts], hold: JointTrajectory, group: str) -> float:
    """Sim time from the first true contact (> 0.5 N on ``group``: person | table) to the hold's stamp, ms: from the
    earliest the contact can have begun (:func:`contact_onset_ns`), so at most one truth period over the true one."""
    onset = contact_onset_ns(truth, (lambda c: c.table_n) if group == "table" else (lambda c: c.person_n))
    assert onset is not None, f"no true contact on the {group}"
    return (hold.stamp_ns - onset) * 1e-6


def wait_trip(safety: ServiceProcess, streams: dict[str, Timed], t0: float, what: str) -> SafetyStatus:
    return wait_alive(safety, lambda: first_trip(streams, t0), 15, what)  # type: ignore[no-any-return]


def settle(sim: ServiceProcess, streams: dict[str, Timed], seconds: float) -> None:
    """Wait ``seconds`` of sim time (joint_states stamps), so the ground truth after the hold is in."""
    start = streams["js"].last()
    assert start is not None
    stamp0 = start.stamp_ns  # type: ignore[attr-defined]
    wait_alive(
        sim,
        lambda: (m := streams["js"].last()) is not None and m.stamp_ns >= stamp0 + seconds * 1e9,  # type: ignore[attr-defined]
        10 + 2 * seconds,
        f"{seconds} s of sim time",
    )


def hand_point(fraction: float) -> tuple[float, ...]:
    """The tool position the sim's rest-to-rest cubic reaches at ``fraction`` of ABOVE_PLATE -> NEAR_PERSON."""
    q0, q1 = np.array(ABOVE_PLATE), np.array(NEAR_PERSON)
    blend = 3 * fraction**2 - 2 * fraction**3
    return tuple(KIN.tool_position(q0 + (q1 - q0) * blend))


def test_large_initial_error_trips_nothing(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed], safety: ServiceProcess
) -> None:
    """(d) Paper §3.3's large reconfiguration, home to the person: no contact, so no trip of the default."""
    ready_at(sim, bus, streams, safety, HOME)
    t0 = time.monotonic()
    mv = SCENARIOS["large_initial_error"].moves[0]
    goto(sim, bus, streams, "large-initial-error", (mv.positions, mv.duration))
    assert first_trip(streams, t0) is None
    assert max(c.person_n for c in contacts(streams, t0)) == 0.0


@pytest.mark.parametrize("tracked", [True, False], ids=["tracked", "unseen"])
def test_hand_across_the_path(
    tracked: bool,
    sim: ServiceProcess,
    bus: zenoh.Session,
    streams: dict[str, Timed],
    safety: ServiceProcess,
    record_property: Callable[[str, object], None],
) -> None:
    """(b) A hand across the plate-to-mouth line: tracked, the guard holds (or the holder, where the spoon touches
    first); unseen, the spoon knocks the free hand aside under 25 N and the monitor holds the arm."""
    sc = SCENARIOS["hand_across" if tracked else "hand_unseen"]
    ready_at(sim, bus, streams, safety, ABOVE_PLATE)
    bus.put(
        KEYS.scene_command,
        SceneCommand(hand_center=hand_point(sc.hand_at_fraction), hand_untracked=not tracked).encode(),
    )
    try:
        t0 = time.monotonic()
        move(bus, f"hand-{sc.name}", np.array(sc.moves[0].positions), sc.moves[0].duration, phase="approach")
        trip = wait_trip(safety, streams, t0, f"trip on the hand ({sc.name})")
        settle(sim, streams, 0.3)
        hold = safety_holds(streams, t0)[0]
        truth = contacts(streams, t0)
        peak = max(c.person_n for c in truth)
        record_property("peak_true_n", round(peak, 1))
        if tracked:
            # The guard, or, where the spoon met the hand before the 60 ms-late camera's track brought the guard's
            # hold, the holder: its coupling letting go (the sim's own stop) or its sensed push.
            guard = trip.estimator == "person" and "hand in the spoon's path" in trip.reason
            holder = trip.estimator in ("the spoon came off", "holder") and peak > 0.0
            assert guard or holder, trip.reason
            assert peak <= FORCE_TARGET_N, f"{peak:.1f} N ({trip.reason})"
        else:
            latency_ms = contact_to_hold_ms(truth, hold, "person")
            record_property("latency_ms", round(latency_ms, 1))
            assert trip.estimator != "person", trip.reason
            assert latency_ms >= 0.0, f"{latency_ms:.0f} ms ({trip.reason})"
            assert peak <= FORCE_TARGET_N, f"{peak:.1f} N ({trip.reason})"
    finally:
        bus.put(KEYS.scene_command, SceneCommand(park_hand=True).encode())


def test_head_leaning_in_is_outpaced_by_a_retract(
    sim: ServiceProcess,
    bus: zenoh.Session,
    streams: dict[str, Timed],
    safety: ServiceProcess,
    record_property: Callable[[str, object], None],
) -> None:
    """(a) The head leans into the waiting spoon: the guard (or the holder's sensed push at the lips) trips, the
    sim executes the safety's retract away from the face, and the person feels <= 25 N."""
    ready_at(sim, bus, streams, safety, ABOVE_PLATE)
    goto(sim, bus, streams, "to-mouth", (NEAR_PERSON, 4.0), (AT_MOUTH, 5.5))
    t0 = time.monotonic()
    x0 = KIN.tool_position(latest_q(streams))
    bus.put(KEYS.scene_command, SceneCommand(head_offset=(-0.04, 0.0, 0.0), head_speed=0.06).encode())
    try:
        trip = wait_trip(safety, streams, t0, "trip on the lean")
        # The guard on the perceived head, or the holder's sensed push once the lips touch the spoon (2.5 N: the
        # preload and 1 mm), which is quicker than a 60 ms-late camera at this lean's 0.06 m/s.
        guard = trip.estimator == "person" and "head closing on the spoon" in trip.reason
        pushed = trip.estimator == "holder" and max(c.person_n for c in contacts(streams, t0)) > 0.0
        assert guard or pushed, trip.reason
        retract = wait_for(
            lambda: next((m for m in safety_holds(streams, t0) if m.phase == "retract"), None), 5, "retract"
        )
        _, done = wait_alive(
            sim,
            lambda: sim_status(streams, t0, lambda s: s.trajectory_id == retract.id and s.state == "idle"),
            15,
            "the retract executed",
        )
        settle(sim, streams, 0.5)
        moved = float(np.linalg.norm(KIN.tool_position(latest_q(streams)) - x0))
        peak = max(c.person_n for c in contacts(streams, t0))
        record_property("peak_true_n", round(peak, 1))
        record_property("retract_mm", round(moved * 1000, 1))
        assert moved > 0.03, f"backed off {moved * 1000:.0f} mm"
        assert peak <= FORCE_TARGET_N, f"{peak:.1f} N ({trip.reason})"
    finally:
        bus.put(KEYS.scene_command, SceneCommand(head_offset=(0.0, 0.0, 0.0), head_speed=0.1).encode())


def test_approach_too_fast_for_the_face_is_held_by_the_speed_check(
    sim: ServiceProcess,
    bus: zenoh.Session,
    streams: dict[str, Timed],
    safety: ServiceProcess,
    record_property: Callable[[str, object], None],
) -> None:
    """(e) An approach edited into the face, meeting it at ~0.18 m/s: held on the body-model limit before contact."""
    sc = SCENARIOS["too_fast_to_face"]
    ready_at(sim, bus, streams, safety, ABOVE_PLATE)
    t0 = time.monotonic()
    move(bus, "too-fast", np.array(sc.moves[0].positions), sc.moves[0].duration, phase="approach")
    trip = wait_trip(safety, streams, t0, "trip on the approach speed")
    settle(sim, streams, 0.3)
    peak = max((c.person_n for c in contacts(streams, t0)), default=0.0)
    record_property("peak_true_n", round(peak, 1))
    # It comes in from the plate's side: the nearest head point is the temple (skull and forehead), or the face.
    assert trip.estimator == "speed" and re.search(r"spoon_tip towards the (face|skull)", trip.reason), trip.reason
    assert peak <= FORCE_TARGET_N, f"{peak:.1f} N ({trip.reason})"


def test_waypoint_edited_into_the_table_is_held_within_30_ms(
    sim: ServiceProcess,
    bus: zenoh.Session,
    streams: dict[str, Timed],
    safety: ServiceProcess,
    record_property: Callable[[str, object], None],
) -> None:
    """(c) A waypoint 10 cm too low drives the spoon into the plate: held <= 30 ms after the first contact.
    Last in the module: the spoon stays pressed on the plate, so no reset is possible afterwards."""
    ready_at(sim, bus, streams, safety, ABOVE_PLATE)
    sc = SCENARIOS["table_hit"]
    q_low = _straight_down(KIN, latest_q(streams), sc.moves[0].down_m)
    t0 = time.monotonic()
    move(bus, "edited-low", q_low, sc.moves[0].duration)
    trip = wait_trip(safety, streams, t0, "trip on the table")
    settle(sim, streams, 0.3)
    latency_ms = contact_to_hold_ms(contacts(streams, t0), safety_holds(streams, t0)[0], "table")
    record_property("latency_ms", round(latency_ms, 1))
    assert 0.0 <= latency_ms <= LATENCY_TARGET_MS, f"{latency_ms:.0f} ms ({trip.reason})"


def test_the_planner_cannot_move_the_arm_while_tripped(
    sim: ServiceProcess, hub: str, logdir: Path, bus: zenoh.Session, streams: dict[str, Timed], safety: ServiceProcess
) -> None:
    """With the real monitor latched (the table hit above), the real planner refuses to start and nothing moves."""
    beat = streams["safety"].last()
    assert isinstance(beat, SafetyStatus) and beat.state == "tripped", beat
    ik = ServiceProcess("services.ik", ["--connect", hub], logdir, name="ik")
    # --require-safety (the config's default too): a start before the planner has heard any heartbeat is refused.
    planner = ServiceProcess("services.planner", ["--connect", hub, "--require-safety"], logdir, name="planner")

    def control(command: str) -> PlannerReply | None:
        for reply in bus.get(KEYS.planner_control, payload=PlannerCommand(command=command).encode(), timeout=2.0):
            if reply.ok is not None:
                msg = decode_any(reply.ok.payload.to_bytes())
                assert isinstance(msg, PlannerReply)
                return msg
        return None

    try:
        wait_alive(planner, lambda: control("status"), 30, "planner/control")
        t0 = time.monotonic()
        q0 = latest_q(streams)
        refusals: list[PlannerReply] = []

        def refused_for_the_trip() -> PlannerReply | None:
            reply = control("start")
            assert reply is not None and not reply.ok, reply  # never started, whatever it has heard
            refusals.append(reply)
            return reply if "reset" in reply.message else None  # the planner has seen the tripped heartbeat

        refused = wait_alive(planner, refused_for_the_trip, 10, "start refused because the monitor is tripped")
        assert "safety" in refused.message, refusals
        settle(sim, streams, 0.5)
        assert not [m for _, m in streams["traj"].since(t0) if isinstance(m, JointTrajectory)]
        assert np.abs(latest_q(streams) - q0).max() < 2e-3
    finally:
        planner.stop()
        ik.stop()
