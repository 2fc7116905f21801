"""The monitor and the spoon holder's signal (robot/holder): a release holds, silence faults, a push trips."""

from __future__ import annotations

import dataclasses

import numpy as np

from common.config import load_config
from common.messages import HOLDER_RELEASED, JOINT_NAMES, HolderState, JointState
from common.model import build_robot_model
from common.trajectory import Limits
from services.safety.config import load_safety_config, paper_monitor
from services.safety.core import Monitor, MonitorState
from services.safety.holder import HolderWatch

S = MonitorState
CFG = load_config()
SCFG = dataclasses.replace(load_safety_config(CFG.source), startup_s=0.0, estimators=("tracking",))
Q0 = np.array(CFG.sim.initial_positions)


def _monitor(*, expected: bool = True, scfg=SCFG) -> Monitor:  # type: ignore[no-untyped-def]
    robot = build_robot_model(CFG)
    limits = Limits(
        lower=robot.lower, upper=robot.upper, velocity=np.full(6, 1e3), start_tolerance=0.05, samples_per_segment=1
    )
    watch = HolderWatch(expected=expected, stale_after_s=scfg.holder_stale_s)
    return Monitor(scfg, robot, head_center=np.array(CFG.scene.head_center), limits=limits, holder=watch)


def _js(t: float) -> JointState:
    z = (0.0,) * 6
    return JointState(stamp_ns=round(t * 1e9), seq=0, name=JOINT_NAMES, position=tuple(Q0), velocity=z, effort=z)


def _holder(t: float, *, force: float = 0.0, released: bool = False) -> HolderState:
    x = 0.0 if force == 0.0 else (force - 2.0) / 500.0
    return HolderState(stamp_ns=round(t * 1e9), seq=0, deflection=x, force=force, released=released)


def _running(m: Monitor) -> None:
    m.tick(0.0)
    m.on_holder(_holder(0.0), 0.0)
    m.on_joint_state(_js(0.0), 0.0)
    assert m.state is S.OK, m.reason


def test_a_spoon_that_came_off_holds_with_the_caregivers_message_and_refuses_reset_until_reseated() -> None:
    """A release trips (a hold) with 'the spoon came off: re-seat it, then reset'; a reset waits for the re-seat."""
    m = _monitor()
    _running(m)
    out = m.on_holder(_holder(0.01, released=True), 0.01)
    assert m.state is S.TRIPPED and out.trajectories and out.changed
    assert m.reason.startswith(HOLDER_RELEASED)
    assert m.status(1).reason.startswith("the spoon came off: re-seat it, then reset")
    m.on_joint_state(_js(0.02), 0.02)
    refused = m.reset(0.02)
    assert refused.reply is not None and not refused.reply.ok
    assert "the spoon is off its holder: re-seat it, then reset" in refused.reply.reason
    m.on_holder(_holder(0.03), 0.03)
    m.on_joint_state(_js(0.03), 0.03)
    granted = m.reset(0.03)
    assert granted.reply is not None and granted.reply.ok and m.state is S.OK


def test_a_silent_holder_faults_and_holds_a_running_monitor() -> None:
    """No holder reading for longer than holder_stale_s of sim time: fault, a hold, and why in words."""
    m = _monitor()
    _running(m)
    t, out = 0.0, None
    while t <= SCFG.holder_stale_s:  # joint states and heartbeats go on, the holder says nothing
        t += 0.004
        m.tick(t)
        out = m.on_joint_state(_js(t), t)
        assert m.state is S.OK or t > SCFG.holder_stale_s, (t, m.reason)
    assert out is not None and m.state is S.FAULT and len(out.trajectories) == 1
    assert m.reason.startswith("spoon holder signal lost") and "check the holder's cable" in m.reason
    refused = m.reset(t)
    assert refused.reply is not None and not refused.reply.ok and "holder signal lost" in refused.reply.reason


def test_a_holder_never_heard_keeps_the_monitor_from_ok_and_says_why() -> None:
    """Expected but never heard: the monitor never reports ok, and names the missing signal and the way out."""
    m = _monitor()
    m.tick(0.0)
    m.on_joint_state(_js(0.0), 0.0)
    assert m.state is S.STARTING and "--rigid-spoon" in m.reason
    assert m.status(0).state == "fault"


def test_a_rigid_spoon_deployment_needs_no_holder_signal() -> None:
    """Not expected (--rigid-spoon): joint states alone give ok."""
    m = _monitor(expected=False)
    m.tick(0.0)
    m.on_joint_state(_js(0.0), 0.0)
    assert m.state is S.OK


def test_a_push_on_the_spoon_past_the_trip_force_trips_but_the_papers_monitor_ignores_it() -> None:
    """The holder's sensed push over holder_trip_n is a contact; at the preload it is not; --paper does not read it."""
    m = _monitor()
    _running(m)
    assert m.on_holder(_holder(0.01, force=SCFG.holder_trip_n - 0.1), 0.01).trajectories == ()
    assert m.state is S.OK
    out = m.on_holder(_holder(0.02, force=SCFG.holder_trip_n + 0.5), 0.02)
    assert m.state is S.TRIPPED and out.trajectories and m.reason.startswith("holder: ")
    paper = _monitor(scfg=dataclasses.replace(paper_monitor(SCFG), startup_s=0.0))
    _running(paper)
    assert paper.on_holder(_holder(0.01, force=20.0), 0.01).trajectories == () and paper.state is S.OK
    paper.on_holder(_holder(0.02, released=True), 0.02)
    assert paper.state is S.TRIPPED


def test_a_restarted_sims_readings_count_from_its_new_clock() -> None:
    """A sim restarted at sim time 0: its readings replace the old sim's, so the holder is neither stale nor seen
    as fresh on the old clock."""
    w = HolderWatch(expected=True, stale_after_s=0.1)
    w.take(_holder(50.0))
    w.take(_holder(0.01, released=True))
    assert w.released and w.silent(0.05) is None and w.silent(0.2) is not None
