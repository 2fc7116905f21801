"""The planner's Zenoh node: I/O only. It decodes what arrives and hands it to the planner
(services/planner/core.py), and puts what the planner says on the bus.

Inputs: robot/joint_states, sim/status, safety/status, perception/person, planner/control
(a queryable). Outputs: robot/trajectory, robot/stop (the sim's own hold, when the planner's own motions
cannot be trusted to stop the arm), planner/status, planner/errors. A message that does
not decode, or that the planner finds implausible, is logged and reported on planner/errors
(common.rejects); a malformed command gets an error reply.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import zenoh

from common.errors import DecodeError, ValidationError
from common.impact import ImpactModel
from common.keys import Keys
from common.lockstep_link import Participant, read_output_tag
from common.messages import (
    JointState,
    JointTrajectory,
    PersonPercept,
    PlannerCommand,
    PlannerStatus,
    SafetyStatus,
    SimStatus,
    StopRequest,
)
from common.model import RobotModel
from common.plausible import UR5E_JOINT_VELOCITY
from common.rejects import Rejects
from common.session import ik_answers
from services.planner.collision import SceneChecker
from services.planner.core import SERVICE, Planner
from services.planner.ik_client import ZenohIk
from services.planner.segments import IkClient
from services.planner.task import PlannerConfig

logger = logging.getLogger(__name__)


class PlannerNode:
    """Serves planner/control and runs feeding cycles until :meth:`close`."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        cfg: PlannerConfig,
        robot: RobotModel,
        *,
        checker: SceneChecker | None,
        impact: ImpactModel | None,
        cycles: int,
        ik: IkClient | None = None,
        joint_velocity: Sequence[float] | float = UR5E_JOINT_VELOCITY,
        mouth_rest: tuple[Sequence[float], Sequence[float]] = ((0.57, 0.0, 0.26), (-1.0, 0.0, 0.0)),
        head_rest: Sequence[float] = (0.72, 0.0, 0.31),
        lockstep_ns: int = 0,
    ) -> None:
        """``lockstep_ns``: the lockstep grid period (0: real time); :meth:`join_lockstep` takes part."""
        self.session, self.keys = session, keys
        self.pub_traj = session.declare_publisher(
            keys.trajectory,
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
        )
        self.pub_stop = session.declare_publisher(
            keys.stop,
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
        )
        self.pub_status = session.declare_publisher(keys.planner_status)
        self.pub_errors = session.declare_publisher(keys.errors(SERVICE), reliability=zenoh.Reliability.RELIABLE)
        self._stamp_ns = 0  # sim time of the latest joint state taken: error reports carry it
        self.rejects = Rejects(self.pub_errors, SERVICE, lambda: self._stamp_ns, logger)
        ik = ik or ZenohIk(
            session, keys, timeout=cfg.ik_timeout, margin=cfg.ik_reply_margin, lower=robot.lower, upper=robot.upper
        )
        self.planner = Planner(
            self,
            keys,
            cfg,
            robot,
            ik,
            checker=checker,
            impact=impact,
            cycles=cycles,
            joint_velocity=joint_velocity,
            mouth_rest=mouth_rest,
            head_rest=head_rest,
            lockstep_ns=lockstep_ns,
        )
        self._subs = [
            session.declare_subscriber(keys.joint_states, self._on_joint_state),
            session.declare_subscriber(keys.sim_status, self._on_sim_status),
            session.declare_subscriber(keys.safety_status, self._on_safety),
            session.declare_subscriber(keys.person, self._on_person),
        ]
        self._control = session.declare_queryable(keys.planner_control, self._on_control)
        logger.info(
            "planner ready: %d waypoints, strategy %s, control on %s",
            len(cfg.waypoints),
            cfg.strategy,
            keys.planner_control,
        )

    # -- Outputs (ports.Outputs): what the planner says

    def trajectory(self, traj: JointTrajectory, attachment: bytes | None = None) -> None:
        self.pub_traj.put(traj.encode(), attachment=attachment)

    def stop(self, request: StopRequest) -> None:
        self.pub_stop.put(request.encode())

    def status(self, status: PlannerStatus) -> None:
        self.pub_status.put(status.encode())

    def error(self, key: str, reason: str) -> None:
        self.rejects.report(key, reason)

    # -- inputs (Zenoh threads)

    def _on_joint_state(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        js = self.rejects.decoded(JointState, payload, str(sample.key_expr), "bad joint state ignored")
        if js is None:
            return
        why = self.planner.take_joint_state(js)
        if why is not None:
            self.rejects.report(str(sample.key_expr), why, len(payload))
        else:
            self._stamp_ns = js.stamp_ns

    def _on_sim_status(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        st = self.rejects.decoded(SimStatus, payload, str(sample.key_expr), "bad sim status ignored")
        why = None if st is None else self.planner.take_sim_status(st)
        if why is not None:
            self.rejects.report(str(sample.key_expr), why, len(payload))

    def _on_person(self, sample: zenoh.Sample) -> None:
        try:
            payload = sample.payload.to_bytes()
            p = self.rejects.decoded(PersonPercept, payload, str(sample.key_expr), "bad person percept ignored")
            why = None if p is None else self.planner.take_person(p)
            if why is not None:
                self.rejects.report(str(sample.key_expr), why, len(payload))
        finally:
            # Taken: an ack that counts it may release its grid time.
            self.planner.arrived(self.keys.person, read_output_tag(sample.attachment))

    def _on_safety(self, sample: zenoh.Sample) -> None:
        try:
            payload = sample.payload.to_bytes()
            st = self.rejects.decoded(SafetyStatus, payload, str(sample.key_expr), "bad safety status ignored")
            if st is not None:
                self.planner.take_safety(st)
        finally:
            self.planner.arrived(self.keys.safety_status, read_output_tag(sample.attachment))

    def _on_control(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            cmd = PlannerCommand.decode(payload)
        except (DecodeError, ValidationError) as exc:
            report = self.rejects.report(self.keys.planner_control, f"malformed command: {exc}", len(payload))
            query.reply_err(report.encode())
            return
        query.reply(self.keys.planner_control, self.planner.command(cmd).encode())

    # -- lifecycle

    def join_lockstep(self, auto_cycles: int = 0) -> None:
        """Take part in lockstep (the sim then waits for this planner); ``auto_cycles``: start that many cycles at
        the first grid time the monitor says ok (0: wait for planner/control)."""
        link = Participant(
            self.session,
            self.keys,
            "planner",
            on_change=self.planner.advance,
            outputs=(self.keys.trajectory,),
            watched=(self.keys.person, self.keys.safety_status),
        )
        self.planner.join_lockstep(link, auto_cycles)

    def publish_status(self) -> None:
        self.planner.publish_status()

    def ready(self) -> bool:
        """Joint states are arriving, the IK service answers and (require_safety) the safety monitor says ok."""
        return self.planner.ready(self.ik_answers)

    def ik_answers(self) -> bool:
        """The IK service answers an FK query within 0.5 s."""
        return ik_answers(self.session, self.keys.ik_fk, 0.5)

    def close(self) -> None:
        self._control.undeclare()
        for sub in self._subs:
            sub.undeclare()
        self.planner.close()
