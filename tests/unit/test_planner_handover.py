"""The mouth follower's hand-overs to the sim: what counts as refused, and what a refusal leads to.

The pure part (services/planner/handover.py) is asked directly. The follower itself
(services/planner/follow.py) runs in a planner in this process in lockstep: the test is the sim,
grid time by grid time (20 ms of sim time), and waits for the planner's acknowledgement of each
(a condition with a deadline) before the next, so every decision is the planner's on known inputs.
The stand-in sim judges each motion sent as the real one words it (services/sim/core.py): taken at
its start_ns, or refused with "hand-over of '<id>' refused, the arm goes on with '<id>': ...".
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from common.config import load_config
from common.keys import Keys
from common.messages import JointTrajectory, PersonPercept, PlannerCommand, PlannerStatus, SimStatus
from common.model import build_robot_model
from services.ik.seeds import load_ik_config
from services.ik.solver import IkSolver
from services.planner.core import Planner
from services.planner.handover import Halt, Refusals, Replan, Sent, refused
from services.planner.segments import waypoint_pose
from services.planner.task import load_planner_config
from tests.unit.test_planner_fault import Recorded, joint_state
from tools.local_ik import LocalIk

CONFIG = "config/feeding.toml"
BASE = load_planner_config(CONFIG)
# A task of one mouth segment (then home): a start runs the follower at once, from the arm resting at pre_person.
CFG = dataclasses.replace(
    BASE,
    require_safety=False,
    waypoints=(BASE.waypoints[BASE.index_of("near_person")], BASE.waypoints[BASE.index_of("return_home")]),
)
LIMIT = CFG.mouth.max_refused_handovers
ROBOT = build_robot_model(load_config(CONFIG))
GRID_NS = 20_000_000  # ns, [sim.lockstep] period_s
MOUTH, FACING, HEAD = (0.57, 0.0, 0.26), (-1.0, 0.0, 0.0), (0.72, 0.0, 0.31)  # the person at rest


def _status(stamp_s: float, trajectory_id: str, reason: str = "") -> SimStatus:
    return SimStatus(
        stamp_ns=round(stamp_s * 1e9),
        real_time_factor=1.0,
        speed=1.0,
        state="executing",
        trajectory_id=trajectory_id,
        phase="approach",
        waypoint="near_person",
        progress=0.5,
        reason=reason,
        started_ns=round((stamp_s - 0.5) * 1e9),
    )


def _sent(trajectory_id: str, *, stopping: bool = False) -> Sent:
    return Sent(trajectory_id, None, None, handover=10.0, stopping=stopping)  # type: ignore[arg-type]  # id, times only


def _refusal(refused_id: str, going_on: str) -> str:
    return (
        f"hand-over of {refused_id!r} refused, the arm goes on with {going_on!r}: taking over at 10.000 s (0.000 s "
        "late) it would move the commanded reference by 0.0012 rad and 0.004 rad/s (at most 0.001 rad, 0.03 rad/s)"
    )


# -- the pure part


def test_a_hand_over_counts_as_refused_only_on_the_sims_own_word() -> None:
    """The follower plans from the motion the sim has refused or taken, as its statuses say: a status still from
    before the hand-over (late on its way) is no refusal, however far the joint states have gone; the sim's reason,
    or a status stamped 0.3 s after the hand-over still on the old motion, is."""
    sent = _sent("near-r3")
    assert not refused(_status(9.9, "near-r2"), sent, 1.0)
    assert not refused(_status(10.2, "near-r2"), sent, 1.0)
    assert refused(_status(10.31, "near-r2"), sent, 1.0)
    assert not refused(_status(10.31, "near-r2"), sent, 2.0)  # at twice real time, 0.6 s of sim time
    assert refused(_status(10.01, "near-r2", _refusal("near-r3", "near-r2")), sent, 1.0)
    assert not refused(_status(10.01, "near-r2", _refusal("near-r1", "near-r2")), sent, 1.0)


def test_a_refused_stopping_motion_halts_at_once_with_the_sims_reason() -> None:
    """The motion the sim goes on with is the one the follower wanted stopped: no second try, a hold."""
    answer = Refusals(LIMIT).refused(
        _status(10.01, "near-r1", _refusal("near-r2", "near-r1")), _sent("near-r2", stopping=True), "near_person"
    )
    assert answer == Halt(f"near_person: the sim refused the stopping motion near-r2: {_refusal('near-r2', 'near-r1')}")


def test_refusals_in_a_row_halt_at_the_limit_and_a_taken_motion_counts_them_again_from_none() -> None:
    """Below the limit a refusal replans; the limit-th in a row halts, naming the count and the sim's last reason
    (or, with none given, what its status shows); a motion taken in between starts the count again."""
    r = Refusals(3)
    assert r.refused(_status(10.01, "", _refusal("near-r1", "")), _sent("near-r1"), "near_person") == Replan()
    assert r.refused(_status(10.01, "", _refusal("near-r2", "")), _sent("near-r2"), "near_person") == Replan()
    r.taken()
    assert r.refused(_status(10.01, "", _refusal("near-r4", "")), _sent("near-r4"), "near_person") == Replan()
    assert r.refused(_status(10.01, "", _refusal("near-r5", "")), _sent("near-r5"), "near_person") == Replan()
    last = r.refused(_status(10.4, "near-r3"), _sent("near-r6"), "near_person")
    assert last == Halt(
        "near_person: the sim refused 3 hand-overs in a row; the last: 'near-r6' was not taken by sim time 10.400 s "
        "(its start 10.000 s); the sim is executing with 'near-r3'"
    )


# -- the follower, in lockstep with a stand-in sim


class Link:
    """The planner's lockstep link (ports.LockstepLink): every input is in; its acknowledgements are awaited."""

    def __init__(self) -> None:
        self.changed = threading.Condition()
        self.acked = -1

    def tag(self, key: str) -> bytes:
        return b""

    def sent(self, key: str) -> None: ...

    def arrived(self, key: str, tag: tuple[str, int] | None) -> None: ...

    def ack(self, stamp_ns: int) -> None:
        with self.changed:
            self.acked = max(self.acked, stamp_ns)
            self.changed.notify_all()

    def upstream_done(self) -> int:
        return 2**62

    def close(self) -> None: ...

    def wait_acked(self, stamp_ns: int, timeout: float) -> None:
        with self.changed:
            assert self.changed.wait_for(lambda: self.acked >= stamp_ns, timeout), f"no ack of {stamp_ns} ns"


class Sim:
    """The sim's hand-overs, as its statuses show them: the first ``takes`` motions are taken at their start_ns,
    every later one refused; a hold (phase hold, or robot/stop) holds."""

    def __init__(self, takes: int) -> None:
        self.takes = takes
        self.state, self.trajectory_id, self.started_ns, self.reason = "idle", "", 0, ""
        self.queued: JointTrajectory | None = None
        self.judged = 0  # trajectories judged so far
        self.stops = 0
        self.motions: list[str] = []  # ids of the motions sent, in order
        self.refused: list[str] = []

    def step(self, out: Recorded, t_ns: int) -> SimStatus:
        """Judge what arrived since the last grid time; the status at ``t_ns``."""
        with out.changed:
            new, self.judged = out.trajectories[self.judged :], len(out.trajectories)
            stops, self.stops = len(out.stops) - self.stops, len(out.stops)
        for traj in new:
            if traj.phase == "hold":
                self._hold(traj.id, t_ns, f"hold commanded by {traj.source}")
                continue
            self.motions.append(traj.id)
            if len(self.motions) > self.takes:
                self.refused.append(traj.id)
                self.reason = _refusal(traj.id, self.trajectory_id)
            else:
                self.queued = traj
        if stops:
            self._hold("stop:planner", t_ns, "stop requested by planner")
        if self.queued is not None and t_ns >= self.queued.start_ns:
            self.state, self.trajectory_id, self.reason = "executing", self.queued.id, ""
            self.started_ns, self.queued = self.queued.start_ns, None
        phase = "hold" if self.state == "holding" else "approach"
        return SimStatus(
            stamp_ns=t_ns,
            real_time_factor=1.0,
            speed=1.0,
            state=self.state,
            trajectory_id=self.trajectory_id,
            phase=phase,
            waypoint="near_person",
            progress=0.0,
            reason=self.reason,
            started_ns=self.started_ns,
        )

    def _hold(self, trajectory_id: str, t_ns: int, reason: str) -> None:
        self.state, self.trajectory_id, self.started_ns, self.reason = "holding", trajectory_id, t_ns, reason
        self.queued = None


@dataclasses.dataclass
class Rig:
    planner: Planner
    out: Recorded
    link: Link
    sim: Sim
    q: tuple[float, ...]  # the arm's joint state: it stays at rest (only the sim's word on hand-overs counts here)
    t_ns: int = 1_000_000_000

    def step(self, *, face: bool) -> None:
        """One grid time: the sim's status, a camera frame (the face seen at rest, or not) and the joint state
        arrive; returns once the planner has decided on it."""
        self.t_ns += GRID_NS
        self.planner.take_sim_status(self.sim.step(self.out, self.t_ns))
        if face:
            seen = PersonPercept(
                stamp_ns=self.t_ns,
                seq=0,
                face_visible=True,
                confidence=0.9,
                head_center=HEAD,
                head_quaternion=(1.0, 0.0, 0.0, 0.0),
                mouth=MOUTH,
                facing=FACING,
            )
        else:
            seen = PersonPercept(stamp_ns=self.t_ns, seq=0, face_visible=False, lost="no_face", confidence=0.0)
        self.planner.take_person(seen)
        self.planner.take_joint_state(joint_state(self.q, self.t_ns))
        self.link.wait_acked(self.t_ns, 30.0)

    def status(self) -> PlannerStatus:
        with self.out.changed:
            return self.out.statuses[-1]

    def run(self, steps: int, *, face: bool, until: str) -> bool:
        """Up to ``steps`` grid times, until the planner's state is ``until``; whether it came."""
        for _ in range(steps):
            if self.status().state == until:
                return True
            self.step(face=face)
        return self.status().state == until


@pytest.fixture(scope="module")
def ik() -> LocalIk:
    ikc = load_ik_config(CONFIG)
    return LocalIk(IkSolver(ROBOT, ikc.solver, clock=time.monotonic), ikc)


def _rig(ik: LocalIk, takes: int) -> Iterator[Rig]:
    q = tuple(
        float(x) for x in ik.solve_pose(waypoint_pose(BASE.waypoints[BASE.index_of("pre_person")]), seed_name="mouth")
    )
    out, link = Recorded(), Link()
    p = Planner(out, Keys(), CFG, ROBOT, ik, checker=None, impact=None, cycles=1, lockstep_ns=GRID_NS)
    p.join_lockstep(link)
    rig = Rig(p, out, link, Sim(takes), q)
    try:
        rig.step(face=True)
        assert p.command(PlannerCommand(command="start", cycles=1)).ok
        yield rig
    finally:
        p.close()


@pytest.fixture
def takes_one(ik: LocalIk) -> Iterator[Rig]:
    yield from _rig(ik, takes=1)


@pytest.fixture
def refuses_all(ik: LocalIk) -> Iterator[Rig]:
    yield from _rig(ik, takes=0)


def test_a_refused_stopping_motion_falls_back_to_the_sims_own_hold(takes_one: Rig) -> None:
    """The spoon on its way, the face lost: the follower's stopping motion is refused, so the sim would go on with
    the motion to the mouth. The planner asks the sim for its own hold (robot/stop), sends no motion more, ends
    the segment in its hold and says why, in the sim's words."""
    rig = takes_one
    for _ in range(40):  # the first motion, handed over 0.3 s ahead, taken
        rig.step(face=True)
        if rig.sim.state == "executing":
            break
    assert rig.sim.state == "executing" and len(rig.sim.motions) == 1
    going = rig.sim.trajectory_id
    for _ in range(60):  # the face not seen for lost_after_s (0.5 s): the follower stops the spoon where it is
        rig.step(face=False)
        if rig.sim.refused:
            break
    assert rig.sim.refused == rig.sim.motions[1:2], "the stopping motion was not sent"
    stopping = rig.sim.refused[0]
    assert rig.run(50, face=False, until="aborted"), f"{going} went on: {rig.status().state} {rig.status().reason!r}"
    why = f"near_person: the sim refused the stopping motion {stopping}: {_refusal(stopping, going)}"
    assert rig.status().reason == why
    assert [s.reason for s in rig.out.stops] == [why[:256]] and rig.out.stops[0].source == "planner"
    assert rig.sim.motions == [going, stopping]  # nothing sent after the refusal but holds
    assert rig.out.trajectories[-1].phase == "hold"
    assert rig.out.errors == [(Keys().trajectory, why)]


def test_refused_hand_overs_in_a_row_end_the_segment_in_a_hold_with_the_sims_reason(refuses_all: Rig) -> None:
    """The sim refuses every hand-over (1414 in a row were seen, the arm going on): after max_refused_handovers
    in a row the follower stops trying, the sim holds (robot/stop, then the planner's hold) and planner/status
    says why, with the sim's reason for the last one."""
    rig = refuses_all
    assert rig.run(20 * LIMIT, face=True, until="aborted"), f"{len(rig.sim.refused)} refused, still trying"
    assert rig.sim.refused == rig.sim.motions and len(rig.sim.motions) == LIMIT
    last = rig.sim.motions[-1]
    why = f"near_person: the sim refused {LIMIT} hand-overs in a row; the last: {_refusal(last, '')}"
    assert rig.status().reason == why
    assert len(rig.out.stops) == 1 and rig.out.stops[0].reason == why[:256]
    assert rig.out.trajectories[-1].phase == "hold" and len(rig.out.trajectories) == LIMIT + 1
    assert np.allclose(rig.out.trajectories[-1].points[0].positions, rig.q)
