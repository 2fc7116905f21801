"""The safety service as a process with the sim: heartbeat, fail-safe holds on SIGKILL/SIGSTOP, latched trips.

Wall-clock figures are measured from the signal to the arrival of the sim's status
saying it holds (the sim publishes its status at once on every state change).
"""

from __future__ import annotations

import dataclasses
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.config import load_config
from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
    Contacts,
    JointState,
    JointTrajectory,
    Message,
    SafetyResetReply,
    SafetyStatus,
    SceneCommand,
    SimStatus,
    TrajectoryPoint,
)
from tests.integration.conftest import wait_alive
from tests.scenarios.definitions import AT_MOUTH, NEAR_PERSON
from tests.scenarios.runner import CONTACT_ONSET_N
from tests.support import Collector, ServiceProcess, wait_for

pytestmark = pytest.mark.integration
KEYS = Keys()
HOLD_BUDGET_S = 0.25  # issue #5: a hold within 250 ms of wall time
_SIM = load_config().sim
TRUTH_PERIOD_NS = round(1e9 / (_SIM.truth_rate_hz or _SIM.publish_rate_hz))  # sim/truth/contacts: every 4 ms


def contact_onset_ns(truth: Sequence[Contacts], force: Callable[[Contacts], float]) -> int | None:
    """The earliest sim time, ns, the first true contact (``force`` > CONTACT_ONSET_N) can have begun; None: none.

    Each sim/truth/contacts message carries the largest contact of the steps since the previous one, stamped at its
    own publication: a contact first seen in one message began after the stamp of the one before it (one truth
    period before it, for the first message collected). A latency measured from here is an upper bound, at most one
    truth period (4 ms) over the true one, and a hold stamped before it came before the contact.
    """
    for i, c in enumerate(truth):
        if force(c) > CONTACT_ONSET_N:
            return truth[i - 1].stamp_ns if i > 0 else c.stamp_ns - TRUTH_PERIOD_NS
    return None


class Timed(Collector):
    """A collector that also keeps each message's wall arrival time (time.monotonic)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.times: list[float] = []
        self._tlock = threading.Lock()
        super().__init__(session, key)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._tlock:
            self.times.append(time.monotonic())
        super()._on_sample(sample)

    def since(self, t0: float) -> list[tuple[float, Message]]:
        with self._tlock, self._lock:
            return [(t, m) for t, m in zip(self.times, self.messages, strict=False) if t >= t0]


def running(proc: ServiceProcess) -> Iterator[ServiceProcess]:
    """A module fixture's body: ``proc``, stopped at the end."""
    try:
        yield proc
    finally:
        proc.stop()


def real_time_sim(hub: str, logdir: Path, *extra: str) -> Iterator[ServiceProcess]:
    """A module fixture's body: the sim at real time with ``extra`` flags, stopped at the end."""
    yield from running(ServiceProcess("services.sim", ["--listen", hub, "--speed", "1", *extra], logdir, name="sim"))


def lockstep_sim(hub: str, logdir: Path, *extra: str) -> Iterator[ServiceProcess]:
    """A module fixture's body: the sim in lockstep (common/lockstep.py) with ``extra`` flags, stopped at the end.

    It steps as fast as its consumers, the perception stand-in and the monitor (:func:`lockstep_perception`,
    :func:`start_monitor` with ``--lockstep``), have judged each 20 ms grid time: every verdict is on inputs of its own
    sim time, however busy the machine, so a test of what the monitor decides (not of how soon on the wall clock)
    cannot fail for a starved host. Its first step waits for both (``--lockstep-wait``), so that every state from the
    first is judged: start them before waiting for a joint state."""
    args = ["--listen", hub, "--lockstep", "--lockstep-wait", "perception,safety", *extra]
    yield from running(ServiceProcess("services.sim", args, logdir, name="sim"))


def lockstep_perception(hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """A module fixture's body: the perception stand-in as a lockstep consumer of :func:`lockstep_sim`."""
    args = ["--connect", hub, "--lockstep"]
    yield from running(ServiceProcess("services.perception", args, logdir, name="perception"))


def timed_streams(sim: ServiceProcess, bus: zenoh.Session, *names: str) -> Iterator[dict[str, Timed]]:
    """A module fixture's body: a :class:`Timed` on each of ``names`` (STREAM_KEYS), once the sim publishes."""
    cols = {name: Timed(bus, STREAM_KEYS[name]) for name in names}
    wait_alive(sim, lambda: cols["js"].count() > 5, 30, "sim joint_states")
    yield cols
    for c in cols.values():
        c.close()


STREAM_KEYS = {
    "js": KEYS.joint_states,
    "status": KEYS.sim_status,
    "safety": KEYS.safety_status,
    "contacts": KEYS.truth_contacts,
    "head": KEYS.truth_head,
    "traj": KEYS.all_trajectories,
}


@pytest.fixture(scope="module")
def sim(hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """The sim at real time (the watchdog is on wall time); it refuses motion until a monitor says ok."""
    yield from real_time_sim(hub, logdir)


@pytest.fixture(scope="module")
def streams(sim: ServiceProcess, bus: zenoh.Session) -> Iterator[dict[str, Timed]]:
    yield from timed_streams(sim, bus, "js", "status", "safety")


def start_monitor(hub: str, logdir: Path, *extra: str, name: str = "safety") -> ServiceProcess:
    """The safety service as configured (the person guard on, as by default), with ``extra`` flags."""
    return ServiceProcess("services.safety", ["--connect", hub, *extra], logdir, name=name)


def start_safety(hub: str, logdir: Path, *extra: str, name: str = "safety") -> ServiceProcess:
    """This module's monitor: no perception runs here (the gate, the heartbeat, the contact estimators), and without
    the person guard a monitor that never sees the person does not hold a moving arm for that. The modules with the
    perception stand-in (test_safety_scenarios, test_person_profiles) run :func:`start_monitor`."""
    return start_monitor(hub, logdir, "--no-person-guard", *extra, name=name)


def latest_q(streams: dict[str, Timed]) -> np.ndarray:
    msg = streams["js"].last()
    assert isinstance(msg, JointState)
    return np.array(msg.position)


def safety_ok(streams: dict[str, Timed], t0: float) -> bool:
    return any(isinstance(m, SafetyStatus) and m.state == "ok" for _, m in streams["safety"].since(t0))


def move(
    bus: zenoh.Session, ident: str, q: np.ndarray, duration: float, phase: str = "transport", source: str = "test"
) -> None:
    traj = JointTrajectory(
        id=ident,
        source=source,
        phase=phase,
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(q), velocities=(0.0,) * 6, time_from_start=duration),),
    )
    bus.put(KEYS.trajectory, traj.encode())


def sim_status(streams: dict[str, Timed], t0: float, pred) -> tuple[float, SimStatus] | None:  # type: ignore[no-untyped-def]
    for t, m in streams["status"].since(t0):
        if isinstance(m, SimStatus) and pred(m):
            return t, m
    return None


def reset(bus: zenoh.Session) -> SafetyResetReply:
    replies = list(bus.get(KEYS.safety_reset, timeout=5.0))
    assert replies and replies[0].ok is not None, "no reply from safety/reset"
    return SafetyResetReply.decode(replies[0].ok.payload.to_bytes())


def assert_refused_and_still(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed], ident: str, source: str = "test"
) -> None:
    """A trajectory from the test (claiming ``source``) is rejected by the sim's gate and the arm does not move.

    Measured from rest: a hold that stopped a motion just now may still be settling (on a loaded machine the
    test's latest joint state can be from before the hold, the arm at full speed)."""
    wait_alive(
        sim,
        lambda: (m := streams["js"].last()) is not None and float(np.max(np.abs(m.velocity))) < 0.01,  # type: ignore[attr-defined]
        10,
        "the arm at rest",
    )
    q_before = latest_q(streams)
    t0 = time.monotonic()
    move(bus, ident, q_before + 0.2, 1.0, source=source)
    hit = wait_alive(
        sim, lambda: sim_status(streams, t0, lambda s: s.trajectory_id == ident), 10, f"sim status for {ident}"
    )
    assert hit[1].state == "rejected" and "safety gate" in hit[1].reason
    start = streams["js"].last()
    assert isinstance(start, JointState)
    wait_alive(
        sim,
        lambda: (m := streams["js"].last()) is not None and m.stamp_ns >= start.stamp_ns + 300_000_000,  # type: ignore[attr-defined]
        10,
        "0.3 s of sim time",
    )
    assert np.abs(latest_q(streams) - q_before).max() < 2e-3


def wait_gate_open(sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed], safety: ServiceProcess) -> None:
    """Wait for safety ok, then until the sim accepts a no-motion probe (its gate has seen the ok too).

    A monitor started after an earlier one in this module left finds the gate lost: only a reset it grants
    reopens it, so a refused probe is followed by a reset request."""
    t0 = time.monotonic()
    wait_alive(safety, lambda: safety_ok(streams, t0), 30, "safety ok")
    for attempt in range(50):
        ident = f"probe-{attempt}-{time.monotonic_ns()}"
        t1 = time.monotonic()
        traj = JointTrajectory(
            id=ident,
            source="test",
            phase="none",
            joint_names=JOINT_NAMES,
            points=(TrajectoryPoint(positions=tuple(latest_q(streams)), time_from_start=0.05),),
        )
        bus.put(KEYS.trajectory, traj.encode())
        _, st = wait_alive(
            sim, lambda t1=t1, ident=ident: sim_status(streams, t1, lambda s: s.trajectory_id == ident), 10, "probe"
        )
        if st.state != "rejected":
            return
        assert "safety gate" in st.reason, st.reason
        reset(bus)
    raise AssertionError("the sim's safety gate did not open")


def test_heartbeat_at_least_20_hz_and_ok(
    sim: ServiceProcess, hub: str, logdir: Path, bus: zenoh.Session, streams: dict[str, Timed]
) -> None:
    """safety/status arrives at >= 20 Hz of wall time and reads ok with the sim running."""
    safety = start_safety(hub, logdir)
    try:
        t0 = time.monotonic()
        wait_alive(safety, lambda: safety_ok(streams, t0), 30, "safety ok")
        t1 = time.monotonic()
        wait_alive(safety, lambda: time.monotonic() - t1 >= 1.0 and streams["safety"].since(t1), 5, "1 s of heartbeats")
        beats = [t for t, _ in streams["safety"].since(t1)]
        span = beats[-1] - beats[0]
        assert (len(beats) - 1) / span >= 20.0
        assert np.max(np.diff(beats)) < 0.2  # under the sim's watchdog timeout, even on 2 shared cores
        # the sim tells how old the verdicts are when they reach its gate (sim time, the judged state's)
        hit = wait_alive(
            safety, lambda: sim_status(streams, t1, lambda s: s.verdict_age_ms is not None), 10, "a verdict's age"
        )
        assert 0.0 <= hit[1].verdict_age_ms < 5000.0, hit[1]
    finally:
        safety.stop()


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["sigkill", "sigstop"])
def test_safety_lost_mid_motion_holds_within_250_ms(
    sig: signal.Signals,
    sim: ServiceProcess,
    hub: str,
    logdir: Path,
    bus: zenoh.Session,
    streams: dict[str, Timed],
    record_property,  # type: ignore[no-untyped-def]
) -> None:
    """Killing or hanging the safety service mid-motion makes the sim hold within 250 ms; motion needs a reset."""
    name = f"safety_{sig.name.lower()}"
    safety = start_safety(hub, logdir, name=name)
    try:
        wait_gate_open(sim, bus, streams, safety)
        t0 = time.monotonic()
        ident = f"long-{sig.name}"
        move(bus, ident, latest_q(streams) + np.array([0.3, 0.2, -0.2, 0.2, 0.3, 0.3]), 6.0)
        _, started = wait_alive(
            sim, lambda: sim_status(streams, t0, lambda s: s.trajectory_id == ident), 10, f"sim status for {ident}"
        )
        assert started.state == "executing", started.reason
        t_signal = time.monotonic()
        safety.signal(sig)
        t_hold, status = wait_for(
            lambda: sim_status(streams, t_signal, lambda s: s.state == "holding"), 5, "sim holding"
        )
        assert ("liveliness" if sig is signal.SIGKILL else "heartbeat lost") in status.reason
        record_property("hold_after_signal_ms", round(1000 * (t_hold - t_signal), 1))
        assert t_hold - t_signal < HOLD_BUDGET_S, f"held {1000 * (t_hold - t_signal):.0f} ms after the signal"
        assert_refused_and_still(sim, bus, streams, f"while-lost-{sig.name}")
        if sig is signal.SIGKILL:
            safety.stop()
            safety = start_safety(hub, logdir, name=name + "_restarted")
            t_new = time.monotonic()
            wait_alive(safety, lambda: safety_ok(streams, t_new), 30, "the restarted monitor ok")
            # Ok, but it has granted nothing since the gate closed: still refused until a reset.
            assert_refused_and_still(sim, bus, streams, "restarted-not-reset")
            assert reset(bus).ok
        else:
            t_cont = time.monotonic()
            safety.signal(signal.SIGCONT)
            # The first heartbeat it publishes on waking says it stalled; an "ok" put just before the stop
            # may still leave its send queue after SIGCONT, so that one is skipped.
            hung = wait_for(
                lambda: next(
                    (m for _, m in streams["safety"].since(t_cont) if isinstance(m, SafetyStatus) and m.state != "ok"),
                    None,
                ),
                5,
                "a non-ok heartbeat after SIGCONT",
            )
            assert hung.state == "fault" and "stalled" in hung.reason
            assert_refused_and_still(sim, bus, streams, "after-sigcont")
            reply = wait_for(lambda: (r := reset(bus)).ok and r, 5, "reset granted")
            assert reply.state == "ok"
        wait_gate_open(sim, bus, streams, safety)
        ident = f"after-{sig.name}"
        t_move = time.monotonic()
        move(bus, ident, latest_q(streams) + 0.1, 0.5)
        hit = wait_alive(
            sim, lambda: sim_status(streams, t_move, lambda s: s.trajectory_id == ident), 10, "accepted again"
        )
        assert hit[1].state in ("executing", "idle"), hit[1].reason
    finally:
        safety.stop()


def test_paper_monitor_trips_on_large_initial_error_and_nothing_moves_while_tripped(
    sim: ServiceProcess, hub: str, logdir: Path, bus: zenoh.Session, streams: dict[str, Timed]
) -> None:
    """Paper §3.3: a large reconfiguration trips the paper monitor; the sim refuses motion until reset."""
    safety = start_safety(hub, logdir, "--paper", name="safety_paper")
    try:
        wait_gate_open(sim, bus, streams, safety)
        t0 = time.monotonic()
        move(bus, "large-initial-error", np.array(NEAR_PERSON), 6.0, phase="approach")
        tripped = wait_alive(
            safety,
            lambda: next(
                (m for _, m in streams["safety"].since(t0) if isinstance(m, SafetyStatus) and m.state == "tripped"),
                None,
            ),
            10,
            "paper trip",
        )
        assert tripped.estimator == "paper" and tripped.filtered_n > 25.0 and tripped.gain == 0.8
        wait_alive(
            sim,
            lambda: sim_status(streams, t0, lambda s: s.state == "holding" and s.trajectory_id.startswith("safety")),
            5,
            "sim holding the safety hold",
        )
        assert_refused_and_still(sim, bus, streams, "planner-while-tripped")
        # Saying "safety" in the message proves nothing: only the monitor's own key passes a blocked gate.
        assert_refused_and_still(sim, bus, streams, "claims-to-be-safety", source="safety")
        reply = wait_for(lambda: (r := reset(bus)).ok and r, 10, "reset granted once the arm is still")
        assert reply.state == "ok"
        wait_gate_open(sim, bus, streams, safety)
        t_move = time.monotonic()
        move(bus, "after-reset", latest_q(streams) + 0.1, 0.5)
        hit = wait_alive(
            sim, lambda: sim_status(streams, t_move, lambda s: s.trajectory_id == "after-reset"), 10, "accepted"
        )
        assert hit[1].state in ("executing", "idle"), hit[1].reason
    finally:
        safety.stop()


def test_contact_estimators_stop_a_head_leaning_into_the_spoon(
    sim: ServiceProcess, hub: str, logdir: Path, bus: zenoh.Session, streams: dict[str, Timed]
) -> None:
    """Scenario (a) without the person guard (an untracked head): the hold comes <= 30 ms (sim) after contact.
    The default, with the guard, is in test_safety_scenarios.py."""
    contacts = Timed(bus, KEYS.truth_contacts)
    trajs = Timed(bus, KEYS.all_trajectories)
    safety = start_safety(hub, logdir, name="safety_lean")
    try:
        wait_gate_open(sim, bus, streams, safety)
        t0 = time.monotonic()
        traj = JointTrajectory(
            id="to-mouth",
            source="test",
            phase="approach",
            joint_names=JOINT_NAMES,
            points=(
                TrajectoryPoint(positions=NEAR_PERSON, time_from_start=4.0),
                TrajectoryPoint(positions=AT_MOUTH, velocities=(0.0,) * 6, time_from_start=5.5),
            ),
        )
        bus.put(KEYS.trajectory, traj.encode())
        _, arrived = wait_alive(
            sim,
            lambda: (
                sim_status(streams, t0, lambda s: s.trajectory_id == "to-mouth" and s.state in ("idle", "rejected"))
                or sim_status(streams, t0, lambda s: s.state == "holding")
            ),
            30,
            "spoon at the mouth",
        )
        last = streams["safety"].last()
        assert arrived.state == "idle", f"{arrived.reason}; safety: {last}"
        t_lean = time.monotonic()
        bus.put(KEYS.scene_command, SceneCommand(head_offset=(-0.04, 0.0, 0.0), head_speed=0.06).encode())
        tripped = wait_alive(
            safety,
            lambda: next(
                (m for _, m in streams["safety"].since(t_lean) if isinstance(m, SafetyStatus) and m.state == "tripped"),
                None,
            ),
            10,
            "trip on the lean",
        )
        # The hold is published before the status, but on another key: its subscriber may be behind this one's.
        hold = wait_for(
            lambda: next(
                (
                    m
                    for _, m in trajs.since(t_lean)
                    if isinstance(m, JointTrajectory) and m.source == "safety" and m.phase == "hold"
                ),
                None,
            ),
            5,
            "the safety service's hold on safety/trajectory",
        )
        onset = wait_for(
            lambda: contact_onset_ns(
                [m for _, m in contacts.since(t_lean) if isinstance(m, Contacts)], lambda c: c.person_n
            ),
            5,
            "the first true contact",
        )
        latency_ms = (hold.stamp_ns - onset) * 1e-6
        assert 0 <= latency_ms <= 30.0, f"{latency_ms:.0f} ms ({tripped.reason})"
        bus.put(KEYS.scene_command, SceneCommand(head_offset=(0.0, 0.0, 0.0), head_speed=0.1).encode())
        reply = wait_for(lambda: (r := reset(bus)).ok and r, 15, "reset granted once the head is back")
        assert reply.state == "ok"
    finally:
        safety.stop()
        contacts.close()
        trajs.close()


def test_require_safety_refuses_motion_before_any_heartbeat(logdir: Path) -> None:
    """By default (no flag) the sim refuses motion until a safety heartbeat says ok."""
    from tests.support import free_port, open_test_session

    hub = f"tcp/127.0.0.1:{free_port()}"
    sim = ServiceProcess("services.sim", ["--listen", hub], logdir, name="sim_required")
    bus = open_test_session(hub)
    try:
        cols = {"js": Timed(bus, KEYS.joint_states), "status": Timed(bus, KEYS.sim_status)}
        wait_alive(sim, lambda: cols["js"].count() > 5, 30, "sim joint_states")
        t0 = time.monotonic()
        move(bus, "too-early", latest_q(cols) + 0.1, 0.5)
        _, st = wait_alive(
            sim,
            lambda: sim_status(cols, t0, lambda s: s.trajectory_id == "too-early"),
            10,
            "status",
        )
        assert st.state == "rejected" and "no ok heartbeat from the safety monitor yet" in st.reason
    finally:
        bus.close()
        sim.stop()


def _start_long_move(sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed], ident: str) -> None:
    t0 = time.monotonic()
    move(bus, ident, latest_q(streams) + np.array([0.3, 0.2, -0.2, 0.2, 0.3, 0.3]), 6.0)
    _, started = wait_alive(
        sim, lambda: sim_status(streams, t0, lambda s: s.trajectory_id == ident), 10, f"sim status for {ident}"
    )
    assert started.state == "executing", started.reason


def test_a_heartbeat_from_another_instance_holds_and_only_the_trusted_monitors_reset_reopens(
    sim: ServiceProcess, hub: str, logdir: Path, bus: zenoh.Session, streams: dict[str, Timed]
) -> None:
    """A forged ok heartbeat (a replay, an impostor) mid-motion holds the arm; more of them open nothing;
    a reset granted by the monitor the sim follows does."""
    safety = start_safety(hub, logdir, name="safety_forged")
    try:
        wait_gate_open(sim, bus, streams, safety)
        _start_long_move(sim, bus, streams, "long-forged")
        real = streams["safety"].last()
        assert isinstance(real, SafetyStatus) and real.instance
        forged = dataclasses.replace(real, instance="4242-forged00", resets=real.resets + 100, seq=0)
        t_forge = time.monotonic()
        bus.put(KEYS.safety_status, forged.encode())
        _, held = wait_alive(
            sim, lambda: sim_status(streams, t_forge, lambda s: s.state == "holding"), 5, "sim holding on the forgery"
        )
        assert "4242-forged00" in held.reason and real.instance in held.reason, held.reason
        for _ in range(5):
            bus.put(KEYS.safety_status, forged.encode())
        assert_refused_and_still(sim, bus, streams, "after-forgery")
        assert reset(bus).ok
        wait_gate_open(sim, bus, streams, safety)
    finally:
        safety.stop()


def test_two_monitors_at_once_hold_the_arm_until_one_is_left_and_resets(
    sim: ServiceProcess, hub: str, logdir: Path, bus: zenoh.Session, streams: dict[str, Timed]
) -> None:
    """A second safety instance appearing mid-motion holds the arm; with it gone, the gate reopens only on a reset."""
    first = start_safety(hub, logdir, name="safety_first")
    second = None
    try:
        wait_gate_open(sim, bus, streams, first)
        _start_long_move(sim, bus, streams, "long-two")
        t_second = time.monotonic()
        second = start_safety(hub, logdir, name="safety_second")
        _, held = wait_alive(
            second, lambda: sim_status(streams, t_second, lambda s: s.state == "holding"), 30, "sim holding on two"
        )
        # The second's token (liveliness) and its first heartbeat (safety/status) travel on different keys, which
        # Zenoh does not keep in order: the sim holds on whichever it sees first, both naming a second monitor.
        assert "two safety monitors" in held.reason or "heartbeat from safety instance" in held.reason, held.reason
        assert_refused_and_still(sim, bus, streams, "while-two")
        second.stop()
        second = None
        assert_refused_and_still(sim, bus, streams, "one-left-not-reset")
        assert reset(bus).ok
        wait_gate_open(sim, bus, streams, first)
    finally:
        if second is not None:
            second.stop()
        first.stop()
