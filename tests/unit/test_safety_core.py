"""The safety monitor's state machine, its Monitor (fake wall clock) and the sim's safety gate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.config import load_config
from common.messages import JOINT_NAMES, JointState, JointTrajectory, PersonPercept, SafetyStatus, TrajectoryPoint
from common.model import build_robot_model
from common.trajectory import Limits
from services.safety.config import load_safety_config
from services.safety.core import (
    Fresh,
    Hold,
    InputFault,
    Monitor,
    MonitorState,
    ResetReply,
    ResetRequest,
    Trip,
    transition,
)
from services.safety.proximity import person_guard
from services.sim import watchdog

S = MonitorState
CFG = load_config()
SCFG = load_safety_config(CFG.source)
Q0 = np.array(CFG.sim.initial_positions)


def _six_second_approach(ident: str, goal: np.ndarray) -> JointTrajectory:
    """One approach-phase point: ``goal`` at rest, 6 s from the start."""
    return JointTrajectory(
        id=ident,
        source="test",
        phase="approach",
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(goal), velocities=(0.0,) * 6, time_from_start=6.0),),
    )


def test_trip_from_ok_holds_and_latches() -> None:
    """A trip in ok sends one hold and latches; a second trip sends nothing more."""
    state, cmds = transition(S.OK, Trip("tracking: 9 N > 6 N"))
    assert state is S.TRIPPED and cmds == [Hold("tracking: 9 N > 6 N")]
    state, cmds = transition(state, Trip("again"))
    assert state is S.TRIPPED and cmds == []
    state, cmds = transition(state, Fresh())
    assert state is S.TRIPPED and cmds == []


def test_input_fault_holds_unless_starting() -> None:
    """Stale inputs in ok or tripped lead to fault with a hold; while starting nothing is held."""
    assert transition(S.OK, InputFault("stale")) == (S.FAULT, [Hold("stale")])
    assert transition(S.TRIPPED, InputFault("stale")) == (S.FAULT, [Hold("stale")])
    assert transition(S.STARTING, InputFault("stale")) == (S.STARTING, [])
    assert transition(S.STARTING, Fresh()) == (S.OK, [])


@pytest.mark.parametrize(
    ("still", "clear", "fresh", "ok"),
    [(True, True, True, True), (False, True, True, False), (True, False, True, False), (True, True, False, False)],
)
def test_reset_needs_still_clear_and_fresh(still: bool, clear: bool, fresh: bool, ok: bool) -> None:
    """A reset is granted only when the arm is still, the cause is gone and inputs are fresh."""
    state, cmds = transition(S.TRIPPED, ResetRequest(still, clear, fresh, "arm moving"))
    assert (state is S.OK) == ok
    assert isinstance(cmds[0], ResetReply) and cmds[0].ok == ok
    if not ok:
        assert cmds[0].reason == "reset refused, still tripped: arm moving"


def test_reset_while_starting_is_refused_with_a_hint() -> None:
    """Before any joint state there is nothing to reset, and the reply says what to do."""
    _, cmds = transition(S.STARTING, ResetRequest(True, True, True, ""))
    assert cmds == [ResetReply(False, "no joint_states yet: start the sim, then reset")]


def _monitor(**over: object) -> Monitor:
    scfg = dataclasses.replace(SCFG, **{"startup_s": 0.0, **over})  # type: ignore[arg-type]
    robot = build_robot_model(CFG)
    limits = Limits(
        lower=robot.lower, upper=robot.upper, velocity=np.full(6, 1e3), start_tolerance=0.05, samples_per_segment=1
    )
    return Monitor(scfg, robot, head_center=np.array(CFG.scene.head_center), limits=limits)


def _percept(head: np.ndarray, t: float = 0.0) -> PersonPercept:
    """A perception frame captured at sim time ``t`` s that sees the head centre at ``head`` (m)."""
    return PersonPercept(
        stamp_ns=round(t * 1e9),
        seq=0,
        face_visible=True,
        confidence=1.0,
        head_center=tuple(head),
        head_quaternion=(1.0, 0.0, 0.0, 0.0),
        mouth=tuple(head - np.array([0.15, 0.0, 0.05])),
        facing=(-1.0, 0.0, 0.0),
    )


def _js(t: float, q: np.ndarray, v: np.ndarray | None = None, seq: int = 0) -> JointState:
    return JointState(
        stamp_ns=round(t * 1e9),
        seq=seq,
        name=JOINT_NAMES,
        position=tuple(q),
        velocity=tuple(np.zeros(6) if v is None else v),
        effort=tuple(np.zeros(6)),
    )


def test_stale_joint_states_fault_and_hold_at_the_last_position() -> None:
    """Joint states older than stale_after_s (wall) give fault and a hold at the last measured position."""
    m = _monitor(estimators=("tracking",))
    m.tick(0.0)
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    assert m.state is S.OK
    assert m.tick(0.05).trajectories == ()
    out = m.tick(0.05 + SCFG.stale_after_s + 0.02)
    assert m.state is S.FAULT and out.changed
    (hold,) = out.trajectories
    assert hold.phase == "hold" and hold.source == "safety" and hold.is_hold
    assert np.allclose(hold.points[0].positions, Q0)
    status = m.status(seq=7)
    assert isinstance(status, SafetyStatus) and status.state == "fault" and "stale" in status.reason


def test_a_stalled_monitor_faults_itself() -> None:
    """A heartbeat timer gap longer than hang_gap_s (SIGSTOP) is a latched fault."""
    m = _monitor(estimators=("tracking",))
    m.tick(0.0)
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    m.on_joint_state(_js(0.004, Q0), wall=1.0)  # joint_states resumed first
    m.tick(1.0)
    assert m.state is S.FAULT and "stalled" in m.reason


def test_a_stalled_monitor_blames_itself_not_a_contact() -> None:
    """Woken from a stop, a joint state judged first would read the pause as a contact; it faults instead."""
    m = _monitor(estimators=("tracking",))
    m.tick(0.0)
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    off = Q0 + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])  # far from the reference: a trip if judged
    out = m.on_joint_state(_js(0.004, off), wall=1.0)
    assert m.state is S.FAULT and "stalled" in m.reason
    assert len(out.trajectories) == 1 and out.changed
    assert not m.tick(1.01).trajectories  # the tick that follows finds no second stall
    assert m.state is S.FAULT


def test_tracking_trip_on_blocked_spoon_and_reset_when_gone() -> None:
    """A tool 1 mm off its commanded position reads ~10 N and trips; reset is granted once it is back."""
    m = _monitor(estimators=("tracking",))
    m.tick(0.0)
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    kin = m.kin
    _, _, _, jac = kin.dynamics(Q0, np.zeros(6))
    dq = np.linalg.lstsq(jac[:3], np.array([0.001, 0.0, 0.0]), rcond=None)[0]
    outs = [m.on_joint_state(_js(0.004 * k, Q0 + dq, seq=k), wall=0.004 * k) for k in range(1, 5)]
    assert m.state is S.TRIPPED
    assert sum(len(o.trajectories) for o in outs) == 1
    status = m.status(seq=1)
    assert status.state == "tripped" and status.estimator == "tracking"
    assert 9.0 < status.force_n < 11.0 and status.threshold_n == SCFG.tracking.threshold_n
    refused = m.reset(wall=0.02)
    assert refused.reply is not None and not refused.reply.ok  # the filter still holds the trip's readings
    assert "tracking" in refused.reply.reason
    for k in range(5, 10):
        m.on_joint_state(_js(0.004 * k, Q0 + dq, seq=k), wall=0.004 * k)
    granted = m.reset(wall=0.04)
    assert granted.reply is not None and granted.reply.ok and m.state is S.OK


def test_paper_estimator_measures_distance_to_the_waypoint() -> None:
    """Paper §2.5: F = K·gain·(goal − x), 10 Hz, 8-sample mean, so a far waypoint reads tens of newtons."""
    m = _monitor(estimators=("paper",))
    m.tick(0.0)
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    goal = Q0 + np.array([-2.3, -0.5, 0.96, 1.1, -3.9, 1.57])
    m.on_trajectory(_six_second_approach("far", goal))
    m.on_sim_status(0.0, "executing", "far")
    m.on_joint_state(_js(0.1, Q0), wall=0.1)
    e = m.estimates["paper"]
    dist = np.linalg.norm(m.kin.tool_position(goal) - m.kin.tool_position(Q0))
    assert e.gain == SCFG.paper.gains.approach == 0.8
    assert e.force_n == pytest.approx(100 * 0.8 * dist, rel=1e-6)
    assert e.force_n > SCFG.paper.threshold_n  # the goal is over 0.3 m away
    # rate-limited to 10 Hz: a sample 4 ms later is not a new reading
    m.on_joint_state(_js(0.104, Q0), wall=0.104)
    assert not m.estimates["paper"].fresh


def test_a_trajectory_the_mirror_cannot_plan_is_a_fault_not_a_blind_spot() -> None:
    """The sim executes a trajectory whose reference the monitor cannot draw: hold and say why."""
    m = _monitor(estimators=("tracking",))
    m.tick(0.0)
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    m.on_joint_state(_js(0.004, Q0), wall=0.004)
    assert m.state is S.OK
    too_fast = JointTrajectory(
        id="too-fast",
        source="test",
        phase="approach",
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(Q0 + 3.0), velocities=(0.0,) * 6, time_from_start=0.1),),
    )
    m.on_trajectory(too_fast)
    m.on_sim_status(0.004, "executing", "too-fast")
    out = m.on_joint_state(_js(0.008, Q0), wall=0.008)
    assert m.state is S.FAULT and "cannot mirror trajectory 'too-fast'" in m.reason
    assert len(out.trajectories) == 1 and out.trajectories[0].is_hold


def test_an_unmirrored_trajectory_during_start_up_leaves_a_known_reference_when_done() -> None:
    """Still starting (nothing to hold), the monitor waits it out; once the sim is idle it judges again."""
    m = _monitor(estimators=("tracking",), startup_s=0.5)
    m.tick(0.0)
    too_fast = JointTrajectory(
        id="too-fast",
        source="test",
        phase="approach",
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(Q0 + 3.0), velocities=(0.0,) * 6, time_from_start=0.1),),
    )
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    m.on_trajectory(too_fast)
    m.on_sim_status(0.0, "executing", "too-fast")
    m.on_joint_state(_js(0.004, Q0), wall=0.004)
    assert m.reference.unmirrored and m.state is S.STARTING
    q1 = Q0 + 0.01  # wherever it ended
    m.on_sim_status(0.2, "idle", "too-fast")
    for k in range(100):
        m.tick(0.2 + 0.01 * k)
        m.on_joint_state(_js(0.2 + 0.004 * k, q1, seq=k), wall=0.2 + 0.01 * k)
    assert m.state is S.OK and not m.reference.unmirrored
    assert np.allclose(m.reference.reference(0.6), q1)


def test_contact_gain_inside_the_safety_sphere() -> None:
    """Inside r = 0.22 m of the head centre the phase is contact whatever the trajectory says (paper §2.7)."""
    m = _monitor(estimators=("paper",))
    m.tick(0.0)
    x = m.kin.tool_position(Q0)
    m.on_person(_percept(x + np.array([0.2, 0.0, 0.0])))
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    assert m.phase == "contact" and m.estimates["paper"].gain == 0.5
    m.on_person(_percept(x + np.array([0.3, 0.0, 0.0]), 0.1))
    m.on_joint_state(_js(0.2, Q0), wall=0.2)
    assert m.phase != "contact"


def _gate_run(gate: watchdog.Gate, *events: watchdog.GateEvent) -> tuple[watchdog.Gate, list[watchdog.GateHold]]:
    """Feed ``events`` in turn; the final gate and every hold commanded on the way."""
    holds: list[watchdog.GateHold] = []
    for event in events:
        gate, cmds = watchdog.step(gate, event, timeout_s=0.2)
        holds += cmds
    return gate, holds


A, B = "111-aaaaaaaa", "222-bbbbbbbb"
ALIVE_A = watchdog.Alive(frozenset({A}))


def _beat(state: str, instance: str = A, resets: int = 0) -> watchdog.Heartbeat:
    return watchdog.Heartbeat(state, instance, resets)


def test_gate_opens_on_the_trusted_monitors_first_ok_and_holds_once_when_it_is_lost() -> None:
    """Required: waiting until the one monitor alive says ok; a heartbeat gap or its token gone holds once."""
    G = watchdog.GateState  # noqa: N806
    gate, holds = _gate_run(watchdog.Gate(G.WAITING), ALIVE_A, _beat("fault"), watchdog.Tick(None))
    assert gate.state is G.WAITING and gate.trusted == A and not holds  # starting up: nothing to hold
    gate, _ = _gate_run(gate, _beat("ok"))
    assert gate.state is G.OK
    lost, holds = _gate_run(gate, watchdog.Tick(0.21), watchdog.Tick(5.0))
    assert lost.state is G.LOST and len(holds) == 1 and "heartbeat lost" in holds[0].reason
    gone, holds = _gate_run(gate, watchdog.Alive(frozenset()))
    assert gone.state is G.LOST and gone.trusted is None and "liveliness" in holds[0].reason
    bare, holds = _gate_run(watchdog.Gate(G.DISARMED), watchdog.Tick(None), watchdog.Alive(frozenset()))
    assert bare.state is G.DISARMED and not holds
    assert watchdog.accepts(G.DISARMED, from_monitor=False) and not watchdog.accepts(G.WAITING, from_monitor=True)


def test_after_a_block_only_a_reset_granted_by_that_monitor_reopens() -> None:
    """Tripped -> blocked; ok again with the same reset count stays blocked; one more granted reset reopens."""
    G = watchdog.GateState  # noqa: N806
    gate, _ = _gate_run(watchdog.Gate(G.WAITING), ALIVE_A, _beat("ok", resets=2), _beat("tripped", resets=2))
    assert gate.state is G.BLOCKED
    assert watchdog.accepts(G.BLOCKED, from_monitor=True) and not watchdog.accepts(G.BLOCKED, from_monitor=False)
    assert _gate_run(gate, _beat("ok", resets=2))[0].state is G.BLOCKED
    assert _gate_run(gate, _beat("ok", B, resets=9))[0].state is G.LOST  # a stranger cannot reopen it
    assert _gate_run(gate, _beat("ok", resets=3))[0].state is G.OK
    lost, _ = _gate_run(gate, watchdog.Tick(1.0))  # a gap while blocked: lost, the same rule
    assert _gate_run(lost, _beat("ok", resets=2))[0].state is G.LOST
    assert _gate_run(lost, _beat("ok", resets=3))[0].state is G.OK
    assert "reset" in watchdog.refusal(G.BLOCKED, "") and "exactly one" in watchdog.refusal(G.LOST, "")


def test_a_strangers_heartbeat_or_a_second_monitor_holds_and_a_new_monitor_must_grant_a_reset() -> None:
    """A heartbeat from another instance, or two tokens alive, closes an open gate with a hold; the monitor
    trusted afterwards reopens it only with a reset granted after its first heartbeat."""
    G = watchdog.GateState  # noqa: N806
    ok, _ = _gate_run(watchdog.Gate(G.WAITING), ALIVE_A, _beat("ok", resets=4))
    stranger, holds = _gate_run(ok, _beat("ok", B))
    assert stranger.state is G.LOST and len(holds) == 1 and B in holds[0].reason
    two, holds = _gate_run(ok, watchdog.Alive(frozenset({A, B})))
    assert two.state is G.LOST and two.trusted is None and "two safety monitors" in holds[0].reason
    assert _gate_run(two, _beat("ok", resets=9))[0].state is G.LOST  # nobody trusted while two are alive
    back, _ = _gate_run(two, ALIVE_A, _beat("ok", resets=4))  # A again, alone: what it granted before is spent
    assert back.state is G.LOST and back.trusted == A
    assert _gate_run(back, _beat("ok", resets=5))[0].state is G.OK
    restarted, _ = _gate_run(ok, watchdog.Alive(frozenset()), watchdog.Alive(frozenset({B})), _beat("fault", B))
    assert restarted.state is G.LOST and restarted.trusted == B
    assert _gate_run(restarted, _beat("ok", B, resets=0))[0].state is G.LOST
    assert _gate_run(restarted, _beat("ok", B, resets=1))[0].state is G.OK


def test_retract_near_the_face_backs_off_at_the_contact_pace() -> None:
    """reaction = retract inside the safety sphere: a hold, then a move away from the head at the contact pace."""
    m = _monitor(estimators=("tracking",), reaction="retract")
    m.tick(0.0)
    x = m.kin.tool_position(Q0)
    head = x + np.array([0.18, 0.0, 0.0])
    m.on_person(_percept(head))
    m.on_joint_state(_js(0.0, Q0), wall=0.0)
    _, _, _, jac = m.kin.dynamics(Q0, np.zeros(6))
    dq = np.linalg.lstsq(jac[:3], np.array([0.002, 0.0, 0.0]), rcond=None)[0]
    out = m.on_joint_state(_js(0.004, Q0 + dq), wall=0.004)
    hold, retract = out.trajectories
    assert hold.phase == "hold" and retract.phase == "retract" and retract.source == "safety"
    goal = m.kin.tool_position(np.array(retract.points[0].positions))
    start = m.kin.tool_position(Q0 + dq)
    away = (start - head) / np.linalg.norm(start - head)
    assert np.dot(goal - start, away) == pytest.approx(SCFG.retract.distance, abs=2e-3)
    assert retract.points[0].time_from_start == pytest.approx(SCFG.retract.distance / SCFG.retract.contact_speed)


def test_a_contact_trip_with_the_head_closing_in_retracts_fast_enough_to_outpace_it() -> None:
    """An estimator trips while the tracked head closes on the spoon: the retract is the guard's (>= 0.1 m/s),
    not the slow one of a contact trip, or the head would catch the spoon."""
    scfg = dataclasses.replace(SCFG, startup_s=0.0, estimators=("tracking",), reaction="retract")
    robot = build_robot_model(CFG)
    limits = Limits(
        lower=robot.lower, upper=robot.upper, velocity=np.full(6, 1e3), start_tolerance=0.05, samples_per_segment=1
    )
    head0 = np.array(CFG.scene.head_center)
    m = Monitor(scfg, robot, head_center=head0, limits=limits, guard=person_guard(CFG, scfg.proximity))
    m.tick(0.0)
    x = m.kin.tool_position(Q0)
    head = x + np.array([0.20, 0.0, 0.0])  # 30 mm from the spoon's surface (the spoon hangs vertically at home)
    frame = 1.0 / 30
    for k in range(31):  # still for 1 s of 30 Hz frames: no alert at the first joint state
        m.on_person(_percept(head, k * frame))
    m.on_joint_state(_js(1.0 + SCFG.proximity.latency_s, Q0), wall=0.0)
    assert m.state is S.OK and m.alert is None
    _, _, _, jac = m.kin.dynamics(Q0, np.zeros(6))
    dq = np.linalg.lstsq(jac[:3], np.array([0.002, 0.0, 0.0]), rcond=None)[0]  # blocked: 2 mm of tracking error
    for k in range(1, 10):  # then closing at 0.05 m/s for 0.3 s
        m.on_person(_percept(head - np.array([0.05 * k * frame, 0.0, 0.0]), 1.0 + k * frame))
    out = m.on_joint_state(_js(1.3 + SCFG.proximity.latency_s, Q0 + dq), wall=0.004)
    assert m.state is S.TRIPPED and m.reason.startswith("tracking:"), m.reason
    assert m.alert is not None and m.alert.head
    _, retract = out.trajectories
    assert retract.points[0].time_from_start == pytest.approx(SCFG.retract.distance / SCFG.retract.head_speed)


def test_a_granted_reset_counts_in_the_heartbeat_and_names_the_instance() -> None:
    """A reset, even while ok, is granted and raises the heartbeat's reset count (what reopens a held sim)."""
    m = _monitor(estimators=("tracking",))
    m.instance = "123-abcdef01"
    q = np.array([-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0])
    m.on_joint_state(_js(0.0, q), 1.0)
    assert m.state is S.OK and m.status(0).resets == 0
    out = m.reset(1.01)
    assert out.reply is not None and out.reply.ok and out.changed and not out.trajectories
    beat = m.status(7)
    assert beat.state == "ok" and beat.resets == 1 and beat.instance == "123-abcdef01"


def test_the_heartbeat_counts_the_joint_states_judged() -> None:
    """Every joint state given to the monitor counts in its heartbeat's judged (what bench/load.py reads)."""
    m = _monitor(estimators=("tracking",))
    assert m.status(0).judged == 0
    for k in range(5):
        m.on_joint_state(_js(k * 0.004, Q0, seq=k), wall=k * 0.004)
    assert m.status(1).judged == 5


def test_head_estimate_is_the_guards_filtered_head_or_none() -> None:
    """Monitor.head_estimate(t): the guard's filtered head predicted to t; None without a guard or before a frame."""
    assert _monitor().head_estimate(0.0) is None  # no guard
    robot = build_robot_model(CFG)
    limits = Limits(
        lower=robot.lower, upper=robot.upper, velocity=np.full(6, 1e3), start_tolerance=0.05, samples_per_segment=1
    )
    head0 = np.array(CFG.scene.head_center)
    m = Monitor(SCFG, robot, head_center=head0, limits=limits, guard=person_guard(CFG, SCFG.proximity))
    assert m.head_estimate(0.0) is None
    m.on_person(_percept(head0, 0.0))
    est = m.head_estimate(SCFG.proximity.latency_s)
    assert est is not None and np.allclose(est.position, head0) and est.age == pytest.approx(SCFG.proximity.latency_s)


def test_a_restarted_sim_faults_once_and_is_judged_afresh_so_a_reset_can_clear_it() -> None:
    """joint_states going back in time (a new sim, its arm elsewhere): a fault and a hold, the reference and
    estimators start from the new state, and a reset is granted there (not refused on a stale mirror)."""
    m = _monitor(estimators=("tracking",))  # these joint states carry no efforts: no momentum observer
    m.tick(0.0)
    elsewhere = Q0 + np.array([0.4, -0.3, 0.3, 0.2, 0.1, 0.0])
    for k in range(5):
        m.on_joint_state(_js(30.0 + 0.004 * k, elsewhere), wall=0.004 * k)
    assert m.state is S.OK
    out = m.on_joint_state(_js(0.0, Q0), wall=0.03)
    assert m.state is S.FAULT and "went back in time" in m.reason and out.trajectories
    for k in range(1, 20):
        m.on_joint_state(_js(0.004 * k, Q0), wall=0.03 + 0.004 * k)
    assert max(e.filtered_n for e in m.estimates.values()) < 1.0
    reply = m.reset(0.03 + 0.08).reply
    assert reply is not None and reply.ok, reply


# -- perception silent while the arm moves within reach of the person (issue "Safe by default", req. 4)

FRAME_S = 1.0 / SCFG.proximity.frame_rate_hz
PLATE = np.array([-2.034, -0.978, 2.114, -1.136, -3.605, 1.571])  # [ik.seeds] plate: tip 0.61 m from the head
MOUTH = np.array([-3.876, -2.064, 2.533, -0.470, -5.447, 1.571])  # [ik.seeds] mouth


def _guarded_monitor() -> Monitor:
    scfg = dataclasses.replace(SCFG, startup_s=0.0, estimators=("tracking",))
    robot = build_robot_model(CFG)
    limits = Limits(
        lower=robot.lower, upper=robot.upper, velocity=np.full(6, 1e3), start_tolerance=0.05, samples_per_segment=1
    )
    head = np.array(CFG.scene.head_center)
    return Monitor(scfg, robot, head_center=head, limits=limits, guard=person_guard(CFG, scfg.proximity))


def _run_silent(
    m: Monitor, start: np.ndarray, goal: np.ndarray | None, *, silent_from: float, until: float, missed: int = 0
) -> list[tuple[float, str]]:
    """Frames of a still head at 30 Hz, each taken ``latency_s`` after its capture; none captured after
    ``silent_from`` s but the frames ``missed`` periods on (``missed`` 0: silent for good). The arm follows the
    mirrored reference exactly: a 6 s move from ``start`` to ``goal`` from t = 0.2 s, or held (``goal`` None).
    Returns the (sim time, reason) of every hold the monitor sent."""
    head = np.array(CFG.scene.head_center)
    captures = [k * FRAME_S for k in range(round(until / FRAME_S) + 1)]
    resume = silent_from + missed * FRAME_S
    captures = [c for c in captures if c <= silent_from + 1e-9 or (missed and c >= resume - 1e-9)]
    m.tick(0.0)
    m.on_joint_state(_js(0.0, start), wall=0.0)
    if goal is not None:
        m.on_trajectory(_six_second_approach("move", goal))
    holds: list[tuple[float, str]] = []
    started = False
    for k in range(1, round(until / 0.004) + 1):
        t = 0.004 * k
        while captures and captures[0] + SCFG.proximity.latency_s <= t + 1e-9:
            m.on_person(_percept(head, captures.pop(0)))
        if goal is not None and not started and t >= 0.2:
            m.on_sim_status(t, "executing", "move")
            started = True
        q, v = m.reference.reference(t), m.reference.velocity(t)
        out = m.on_joint_state(_js(t, q, v, seq=k), wall=t)
        m.tick(t)
        holds += [(t, m.reason) for tr in out.trajectories if tr.phase == "hold"]
    return holds


def test_perception_silent_while_the_arm_moves_within_reach_holds() -> None:
    """Away from the face, within reach of the person, the arm moving: no frame for longer than the silence
    bound (latency + 8.5 frames, 343 ms) holds the arm, and not before; the reason says why."""
    m = _guarded_monitor()
    silent_from = 1.0
    holds = _run_silent(m, PLATE, MOUTH, silent_from=silent_from, until=2.0)
    assert len(holds) == 1, holds
    t, reason = holds[0]
    bound = SCFG.proximity.silence_timeout_s
    assert bound == pytest.approx(0.060 + 8.5 / 30.0)
    assert silent_from + bound < t <= silent_from + bound + 0.008, t
    assert reason.startswith("person: perception silent while the arm moves within reach of the person")
    assert m.state is S.TRIPPED
    tip = m.kin.tool_position(m.reference.reference(t))
    assert float(np.linalg.norm(tip - np.array(CFG.scene.head_center))) > SCFG.safety_radius  # not near the face
    refused = m.reset(wall=t + 0.01)  # the hold stopped the arm: a still arm needs no hold, so the reset is judged
    assert refused.reply is not None


def test_dropouts_of_normal_running_do_not_hold_a_moving_arm() -> None:
    """Four frames missed in a row (1 in 6 million at 2 % dropouts) stays under the bound: no hold."""
    m = _guarded_monitor()
    assert _run_silent(m, PLATE, MOUTH, silent_from=1.0, until=2.0, missed=5) == []  # 4 frames between missing
    assert m.state is S.OK


def test_perception_silent_needs_no_hold_for_a_still_arm_or_one_out_of_reach() -> None:
    """A held arm within reach, or an arm moving out of the person's reach (near home), is not held for silence."""
    held = _guarded_monitor()
    assert _run_silent(held, PLATE, None, silent_from=1.0, until=2.0) == []
    assert held.state is S.OK
    away = _guarded_monitor()
    assert _run_silent(away, Q0, Q0 + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]), silent_from=1.0, until=2.0) == []
    assert away.state is S.OK


# -- the reset of a held arm: a real contact at rest, or a reading with no load behind it


def _tripped_at_rest(*, push_n: float, offset_m: float) -> Monitor:
    """A held arm at Q0, tripped, then at rest with ``push_n`` N pressing on the spoon along x (in the measured
    efforts) and the tip ``offset_m`` off its reference along x."""
    m = _monitor(estimators=("tracking", "momentum"))
    m.tick(0.0)
    mass, _, grav, jac = m.kin.dynamics(Q0, np.zeros(6))
    dq = np.linalg.lstsq(jac[:3], np.array([offset_m, 0.0, 0.0]), rcond=None)[0]
    wrench = np.array([push_n, 0.0, 0.0, 0.0, 0.0, 0.0])

    def at_rest(t: float, seq: int) -> JointState:
        q = Q0 + dq
        _, _, g, j = m.kin.dynamics(q, np.zeros(6))
        tau = g - j.T @ wrench  # the servo's torque holding the arm against gravity and the push
        return dataclasses.replace(_js(t, q, seq=seq), effort=tuple(tau))

    m.on_joint_state(dataclasses.replace(_js(0.0, Q0), effort=tuple(grav)), wall=0.0)
    m._apply(Trip("tracking: 9 N > 6 N"), 0.0)  # noqa: SLF001 - the trip itself is not under test here
    for k in range(1, 40):
        m.on_joint_state(at_rest(0.004 * k, k), wall=0.004 * k)
    return m


def test_a_reset_refused_for_a_real_contact_at_rest_says_so_in_the_reply_and_the_status() -> None:
    """Held and still, the spoon pressed (both the tracking error and the joints' load read it): refused, and the
    reply and the heartbeat say it is a real contact and what to do."""
    m = _tripped_at_rest(push_n=6.0, offset_m=0.0006)
    out = m.reset(wall=0.2)
    assert out.reply is not None and not out.reply.ok
    assert "a real contact at rest" in out.reply.reason and "free the spoon" in out.reply.reason, out.reply.reason
    beat = m.status(seq=3)
    assert beat.state == "tripped" and beat.estimator == "tracking"
    assert "reset refused: a real contact at rest" in beat.reason, beat.reason


def test_a_tracking_reading_at_rest_with_no_load_on_the_joints_is_not_called_a_contact() -> None:
    """Held and still, the tip off its mirrored reference with nothing pushing: refused (fail safe), but the reply
    says there is no load on the joints, not a contact."""
    m = _tripped_at_rest(push_n=0.0, offset_m=0.0004)
    out = m.reset(wall=0.2)
    assert out.reply is not None and not out.reply.ok
    assert "no load on the joints" in out.reply.reason and "real contact" not in out.reply.reason, out.reply.reason
