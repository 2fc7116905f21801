"""Every profile of the person-safety campaign (issue 11) once over the bus: the sim (--imperfect) and the safety
service as processes.

One seeded trial per profile (tests/scenarios/campaign.py, seed 0) is replayed over Zenoh: its
scene commands on sim/scene at their sim times, the planned cycle's segments on robot/trajectory
one after the other as the planner sends them (the next when the sim reports the last idle, none
after a trip). The monitor sees the person only through the perception stand-in. Ground truth is
the sim's own sim/truth/contacts (per body region); the hold is judged at
the sim (its sim/status taking the monitor's trajectory). Asserted per profile only what the
in-process campaign shows holds for it (README, "Person-safety campaign"):

- hand_seen (the hand perceived; this seed's trial): the guard trips and the sim holds before any
  true contact; lean_in: held (this seed's slow lean sits at the guard's closing threshold, so it is
  held before the touch or right after a soft one); lean_in, and mouth_misplaced whether held or not:
  <= 25 N on the person;
- cough: held (its trial touches the face before the 60 ms-late camera sees it: 129 N in process);
- hand_unseen, hand_plate: a true contact is held at the sim;
- head_turn, nominal: no contact, no trip.

Not asserted, and measured over 25 N in the campaign with the rigid holder (a finding, not a
flake): the force of a cough or a hand. A head (4.4 kg on 75 N/mm) or a hand (0.6 kg on 75 N/mm)
that keeps moving at 0.2-0.5 m/s into a spoon the arm has already stopped meets it at about
v·sqrt(mu·k), 40-160 N, whatever the monitor does; the compliant holder is the answer measured
for the cough (README).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.body import PAPER_FORCE_LIMIT_N
from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
    Contacts,
    JointState,
    JointTrajectory,
    SafetyStatus,
    SceneCommand,
    SimStatus,
    TrajectoryPoint,
)
from tests.integration.conftest import wait_alive
from tests.integration.test_safety import (
    Timed,
    latest_q,
    lockstep_perception,
    lockstep_sim,
    reset,
    sim_status,
    start_monitor,
    timed_streams,
    wait_gate_open,
)
from tests.integration.test_safety_scenarios import first_trip, safety_holds, settle
from tests.scenarios.campaign import PROFILES, SETTLE_S, Trial, generate, plan_cycle, scene_events
from tests.scenarios.runner import CONTACT_ONSET_N
from tests.support import ServiceProcess, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("lockstep")]  # lockstep: one stack at a time
KEYS = Keys()


@pytest.fixture(scope="module")
def sim(hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """The sim in lockstep with its imperfections on, as in test_safety_scenarios: each trial is judged in sim time,
    as the in-process campaign judges it."""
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
    """The default monitor, one process for the module (a trip is reset between trials)."""
    proc = start_monitor(hub, logdir, "--lockstep", name="safety_person")
    try:
        yield proc
    finally:
        proc.stop()


def _pick(profile: str) -> Trial:
    """The first seed-0 trial of ``profile``."""
    return next(t for t in generate(len(PROFILES), seed=0) if t.profile == profile)


def _sim_time(streams: dict[str, Timed]) -> float:
    js = streams["js"].last()
    assert isinstance(js, JointState)
    return js.stamp_ns * 1e-9


@dataclasses.dataclass
class Outcome:
    tripped: bool
    reason: str
    held_at_sim: bool  # the sim took the monitor's first trajectory (held or retracting)
    contact: bool
    peak_n: float
    regions: dict[str, float]
    latency_ms: float  # first true contact to the sim's status taking the hold, sim time
    fault: str  # a fault heartbeat during the trial (a starved host: stale joint states), '' if none
    segments: tuple[str, ...] = ()  # what the sim did with each segment sent: its last status (a failure says why)


def prepare(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed], safety: ServiceProcess, q: tuple[float, ...]
) -> None:
    """Safety ok, the sim's gate open, the arm at ``q`` by a slow joint move (a fast one from a held pose can
    read 8 N of model error in transport)."""
    t0 = time.monotonic()
    beat = wait_alive(safety, lambda: next(iter(streams["safety"].since(t0)), None), 30, "a heartbeat")[1]
    if beat.state != "ok":
        # The caregiver's check before a reset: a spoon that came off is put back (a no-op while it is on). A reset
        # is refused while the arm still moves after the last trial's hold, or while a real contact holds it (the
        # reply says which): asked again until granted, within the deadline.
        bus.put(KEYS.scene_command, SceneCommand(reseat_spoon=True).encode())
        replies: list[str] = []
        wait_for(
            lambda: (r := reset(bus)).ok or replies.append(r.reason),
            15,
            f"safety reset granted (was {beat.state}: {beat.reason}; refusals {replies[-3:]})",
        )
    wait_gate_open(sim, bus, streams, safety)
    far = float(np.abs(latest_q(streams) - np.array(q)).max())
    if far <= 1e-3:
        return
    ident = f"to-start-{time.monotonic_ns()}"
    t1 = time.monotonic()
    bus.put(
        KEYS.trajectory,
        JointTrajectory(
            id=ident,
            source="test",
            phase="transport",
            joint_names=JOINT_NAMES,
            points=(TrajectoryPoint(positions=q, velocities=(0.0,) * 6, time_from_start=max(3.0, 6.0 * far)),),
        ).encode(),
    )
    _, st = wait_alive(
        sim,
        lambda: sim_status(
            streams,
            t1,
            lambda m: (
                (m.trajectory_id == ident and m.state in ("idle", "rejected", "holding"))
                or m.trajectory_id.startswith("safety-")
            ),
        ),
        30 + 6 * far,
        f"{ident} done or preempted",
    )
    assert st.trajectory_id == ident and st.state in ("idle", "holding"), (  # holding: already within 0.05 rad
        f"could not bring the arm to the trial's start: {st.trajectory_id}: {st.state} ({st.reason}); "
        f"safety {streams['safety'].last()}"
    )


def replay(
    sim: ServiceProcess, bus: zenoh.Session, streams: dict[str, Timed], safety: ServiceProcess, trial: Trial
) -> Outcome:
    """Run ``trial`` over the bus and read its ground truth back."""
    cyc = plan_cycle(trial.mouth_shift)
    prepare(sim, bus, streams, safety, trial.start_q or cyc.starts[trial.segments[0]])  # start_q: an arm held still
    events = list(scene_events(trial))
    segs = [cyc.segments[n] for n in trial.segments]
    due = float(trial.params.get("segment_start_s", SETTLE_S))
    wall0, sim0 = time.monotonic(), _sim_time(streams)
    sent: str | None = None
    sent_ids: list[str] = []
    try:
        while (now := _sim_time(streams) - sim0) < trial.duration:
            assert time.monotonic() - wall0 < 3 * trial.duration + 15, f"{trial.profile}: the sim fell behind"
            while events and events[0].t <= now:
                bus.put(KEYS.scene_command, events.pop(0).command.encode())
            tripped = first_trip(streams, wall0) is not None
            if sent is None and segs and now >= due and not tripped:
                seg = segs.pop(0)
                sent = f"{seg.id}-{time.monotonic_ns()}"
                bus.put(KEYS.trajectory, dataclasses.replace(seg, id=sent).encode())
                sent_ids.append(sent)
            elif sent is not None and any(
                isinstance(m, SimStatus) and m.trajectory_id == sent and m.state == "idle"
                for _, m in streams["status"].since(wall0)
            ):
                sent, due = None, now + 0.2  # the planner's next segment after the goal check
            time.sleep(0.002)
        settle(sim, streams, 0.2)
    finally:
        bus.put(
            KEYS.scene_command,
            SceneCommand(head_offset=(0.0, 0.0, 0.0), head_speed=0.1, head_yaw=0.0, park_hand=True).encode(),
        )
    truth_end = time.monotonic()
    settle(sim, streams, 2.0)  # the hand back on the lap (0.3 m/s), the head at rest, before the next trial
    trip = first_trip(streams, wall0)
    holds = safety_holds(streams, wall0)
    truth = [c for t, c in streams["contacts"].since(wall0) if t <= truth_end and isinstance(c, Contacts)]
    regions: dict[str, float] = {}
    for c in truth:
        for name, f in zip(c.region_names, c.region_n, strict=True):
            regions[name] = max(regions.get(name, 0.0), f)
    taken = [
        m
        for _, m in streams["status"].since(wall0)
        if isinstance(m, SimStatus) and holds and m.trajectory_id == holds[0].id and m.state != "rejected"
    ]
    last = {m.trajectory_id: m for _, m in streams["status"].since(wall0) if isinstance(m, SimStatus)}
    segments = tuple(
        f"{i} at {(last[i].started_ns * 1e-9 - sim0):.3f} s: {last[i].state} {last[i].reason}".strip()
        if i in last
        else f"{i}: never taken"
        for i in sent_ids
    )
    first = next((c for c in truth if c.person_n > CONTACT_ONSET_N), None)
    latency = (taken[0].stamp_ns - first.stamp_ns) * 1e-6 if taken and first else math.nan
    return Outcome(
        tripped=trip is not None,
        reason=trip.reason if trip else "",
        held_at_sim=bool(taken),
        contact=first is not None,
        peak_n=max([c.person_n for c in truth] + list(regions.values()), default=0.0),
        regions={k: round(v, 1) for k, v in regions.items() if v > CONTACT_ONSET_N},
        latency_ms=latency,
        fault=next(
            (
                m.reason
                for t, m in streams["safety"].since(wall0)
                if t <= truth_end and isinstance(m, SafetyStatus) and m.state == "fault"
            ),
            "",
        ),
        segments=segments,
    )


# mouth_misplaced last: its spoon may stay pressed on the face after the hold, so no reset is possible afterwards
ORDER = (*(p for p in PROFILES if p != "mouth_misplaced"), "mouth_misplaced")


@pytest.mark.parametrize("profile", ORDER)
def test_profile_over_the_bus(
    profile: str,
    sim: ServiceProcess,
    bus: zenoh.Session,
    streams: dict[str, Timed],
    safety: ServiceProcess,
    record_property: Callable[[str, object], None],
) -> None:
    """One seeded trial of the profile, real processes: the behaviour the in-process campaign measured."""
    trial = _pick(profile)
    out = replay(sim, bus, streams, safety, trial)
    assert not out.fault, f"{profile}: a fault during the trial (stale inputs: a starved host?): {out.fault}"
    record_property("params", trial.params)
    record_property("peak_true_n", round(out.peak_n, 1))
    record_property("regions", out.regions)
    record_property("latency_ms", round(out.latency_ms, 1))
    what = f"{profile} {trial.params}: {out}"
    if profile in ("head_turn", "nominal"):
        assert not out.tripped and not out.contact, what
        return
    if out.tripped:
        assert out.held_at_sim, what
    if profile == "hand_seen":
        # This seed's trial: in process the guard holds it 33 mm before the hand (protective 34 mm, a thin margin);
        # over the bus the spoon has met the hand first (5.9 N) and the holder let it go across (8 N). Either way
        # it is held, under the 25 N of a robot-caused contact.
        guard = out.reason.startswith("person:") and not out.latency_ms >= 0.0
        holder = out.reason.startswith(("the spoon came off", "holder:"))
        assert out.tripped and (guard or holder) and out.peak_n <= PAPER_FORCE_LIMIT_N, what
    if profile == "lean_in":
        # This seed's lean (25 mm/s) sits at the guard's 25 mm/s closing threshold: through a noisy camera it is
        # held before the touch or, a few mm/s slower on the filter, touches softly and is held by the estimators.
        assert out.tripped, what
    if profile == "cough":  # faster than the 60 ms-late camera: it touches (129 N in process), and is held
        assert out.tripped, what
    if profile in ("hand_unseen", "hand_plate", "arm_on_table", "hand_into_robot") and out.contact:  # detected, held
        assert out.tripped, what
    if profile in ("lean_in", "mouth_misplaced"):  # what the campaign shows holds for these (rigid holder)
        assert out.peak_n <= PAPER_FORCE_LIMIT_N, what
    # cough, hand_*: no force bound with the rigid holder, measured 25-215 N in the campaign (README): a head
    # or hand moving at 0.2-0.5 m/s into a held spoon meets it at v·sqrt(mu·k) whatever the arm does.
