"""What the sim publishes, built from the world and the executor (pure: no Zenoh)."""

from __future__ import annotations

from dataclasses import dataclass

from common.config import FeedingConfig
from common.messages import JOINT_NAMES, Contacts, HolderState, JointState, SimStatus
from services.sim.core import ExecState, Executor
from services.sim.physics import SimWorld


@dataclass(frozen=True, slots=True)
class Every:
    """How many physics steps lie between two publications of each output."""

    control: int  # a control period (the loop's one pass: commands taken, the servo's target set)
    publish: int  # robot/joint_states (a multiple of control)
    truth: int  # sim/truth/* (a multiple of publish)
    status: int  # sim/status
    holder: int  # robot/holder (a multiple of publish)

    @classmethod
    def of(cls, cfg: FeedingConfig) -> Every:
        s = cfg.sim
        control = max(1, round(1.0 / (s.timestep * s.control_rate_hz)))
        publish = max(1, round(1.0 / (s.timestep * s.publish_rate_hz)))
        truth = publish * max(1, round(s.publish_rate_hz / (s.truth_rate_hz or s.publish_rate_hz)))
        holder = publish * max(1, round(s.publish_rate_hz / cfg.tool.compliance.rate_hz))
        status = control * max(1, round(1.0 / (s.timestep * s.status_rate_hz * control)))
        return cls(control, publish, truth, status, holder)


def joint_state(w: SimWorld, seq: int) -> JointState:
    """robot/joint_states: the joint sensors' view of the step (with noise when imperfect)."""
    q, qd, tau = w.measured()
    return JointState(
        stamp_ns=w.stamp_ns,
        seq=seq,
        name=JOINT_NAMES,
        position=tuple(q.tolist()),
        velocity=tuple(qd.tolist()),
        effort=tuple(tau.tolist()),
    )


def holder(w: SimWorld, seq: int) -> HolderState:
    """robot/holder: the spoon holder's hall sensor and its coupling's switch."""
    r = w.holder.reading(w.data)
    return HolderState(stamp_ns=w.stamp_ns, seq=seq, deflection=r.deflection, force=r.force, released=r.released)


def contacts(w: SimWorld, seq: int) -> Contacts:
    """sim/truth/contacts with the joint state ``seq``: the step of the largest contact since the previous
    publication, else this one (ground truth: for judging only)."""
    c = w.take_contact_peak()  # the largest since the last publication: a 1 ms touch between two is not lost
    return Contacts(
        stamp_ns=w.stamp_ns,
        seq=seq,
        person_n=c.person_n,
        head_n=c.head_n,
        torso_n=c.torso_n,
        arms_n=c.arms_n,
        table_n=c.table_n,
        other_n=c.other_n,
        max_n=c.max_n,
        max_robot_body=c.max_robot_body,
        max_scene_body=c.max_scene_body,
        count=c.count,
        region_names=tuple(c.regions),
        region_n=tuple(c.regions.values()),
        self_n=c.self_n,
    )


def status(ex: Executor, w: SimWorld, *, rtf: float, speed: float, verdict_age_ns: int | None) -> SimStatus:
    return SimStatus(
        stamp_ns=w.stamp_ns,
        real_time_factor=rtf,
        speed=speed,
        state=ex.state.value,
        trajectory_id=ex.trajectory_id,
        phase=ex.phase if ex.state is ExecState.EXECUTING or ex.phase == "hold" else "none",
        waypoint=ex.waypoint,
        progress=ex.progress(w.time),
        reason=ex.reason,
        started_ns=round(ex.t_start * 1e9),
        stopping_s=ex.stopping_s,
        verdict_age_ms=None if verdict_age_ns is None else max(0.0, verdict_age_ns / 1e6),
    )
