"""The feeding app's link to the bus: the latest statuses in, the person's and caregiver's commands out.

Zenoh callbacks store the latest planner, safety and sim status, the true contacts and the latest
joint state (for a stop's hold) and head pose (for the scene view), each with its arrival on the
wall clock, under one lock. Commands are Zenoh queries (planner/control, safety/reset) answered
with a :class:`Reply`; nothing here waits on the web server's event loop.

Stop: the planner is asked to pause (it holds and can resume), and at once, without waiting for its
answer, the app puts a hold of its own at the latest joint state on robot/trajectory, which the sim
takes whatever its safety gate says (a hold always passes): the arm stops even with no planner.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from common.errors import DecodeError, ValidationError
from common.keys import Keys
from common.messages import (
    Contacts,
    HeadPose,
    JointState,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    SafetyResetReply,
    SafetyStatus,
    SimStatus,
)
from common.rejects import Rejects
from common.trajectory import hold_trajectory
from services.app.words import Inputs

logger = logging.getLogger(__name__)

SERVICE = "app"
QUERY_TIMEOUT_S = 2.0  # s of wall time a command waits for the planner's or the monitor's answer


@dataclass(frozen=True, slots=True)
class Reply:
    ok: bool
    message: str


class Bridge:
    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.session, self.keys = session, keys
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[object, float]] = {}  # key -> (message, monotonic s at arrival)
        self._holds = 0
        self.pub_traj = session.declare_publisher(
            keys.trajectory,
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self.pub_errors = session.declare_publisher(keys.errors(SERVICE), reliability=zenoh.Reliability.RELIABLE)
        self.rejects = Rejects(self.pub_errors, SERVICE, self._stamp, logger)
        self._subs = [
            session.declare_subscriber(keys.planner_status, self._taker(keys.planner_status, PlannerStatus)),
            session.declare_subscriber(keys.safety_status, self._taker(keys.safety_status, SafetyStatus)),
            session.declare_subscriber(keys.sim_status, self._taker(keys.sim_status, SimStatus)),
            # The sim's truth: shown beside the estimate, never decided on; the head for the scene view only.
            session.declare_subscriber(keys.truth_contacts, self._taker(keys.truth_contacts, Contacts)),
            session.declare_subscriber(keys.truth_head, self._taker(keys.truth_head, HeadPose)),
            session.declare_subscriber(keys.joint_states, self._taker(keys.joint_states, JointState)),
        ]

    def _taker(self, key: str, cls: type) -> Callable[[zenoh.Sample], None]:
        def take(sample: zenoh.Sample) -> None:
            msg = self.rejects.decoded(cls, sample.payload.to_bytes(), key, f"bad {cls.__name__} ignored")
            if msg is not None:
                with self._lock:
                    self._latest[key] = (msg, time.monotonic())

        return take

    def _get(self, key: str) -> tuple[object | None, float | None]:
        with self._lock:
            got = self._latest.get(key)
        if got is None:
            return None, None
        return got[0], time.monotonic() - got[1]

    def _stamp(self) -> int:
        js, _ = self._get(self.keys.joint_states)
        return js.stamp_ns if isinstance(js, JointState) else 0

    def inputs(self) -> Inputs:
        k = self.keys
        p, pa = self._get(k.planner_status)
        s, sa = self._get(k.safety_status)
        m, ma = self._get(k.sim_status)
        c, ca = self._get(k.truth_contacts)
        return Inputs(p, pa, s, sa, m, ma, c, ca)  # type: ignore[arg-type]

    def scene(self) -> tuple[JointState | None, HeadPose | None]:
        """The latest joint state and head pose (for the scene view)."""
        js, _ = self._get(self.keys.joint_states)
        head, _ = self._get(self.keys.truth_head)
        return (js if isinstance(js, JointState) else None), (head if isinstance(head, HeadPose) else None)

    # -- commands (called from the web server's worker threads)

    def planner(self, command: str, **fields: float | int | None) -> Reply:
        """Send ``command`` on planner/control and wait for the answer."""
        return self._planner_reply(self._ask_planner(command, **fields))

    def _ask_planner(self, command: str, **fields: float | int | None) -> zenoh.Handler:
        cmd = PlannerCommand(command=command, **fields)  # type: ignore[arg-type]
        return self.session.get(self.keys.planner_control, payload=cmd.encode(), timeout=QUERY_TIMEOUT_S)

    def _planner_reply(self, replies: zenoh.Handler) -> Reply:
        for reply in replies:
            if reply.ok is None:
                why = reply.err.payload.to_string() if reply.err is not None else "an error"
                return Reply(False, f"the planner refused: {why}")
            try:
                r = PlannerReply.decode(reply.ok.payload.to_bytes())
            except (DecodeError, ValidationError) as exc:
                return Reply(False, f"the planner's answer did not decode: {exc}")
            return Reply(r.ok, r.message)
        return Reply(False, f"no answer from the planner within {QUERY_TIMEOUT_S:g} s: is it running?")

    def stop(self) -> Reply:
        """Hold the arm now: the planner pauses (resumable) and the app's own hold goes to the sim at once."""
        logger.info("stop: asking the planner to pause and holding")
        replies = self._ask_planner("pause")  # sent now; its answer is read below
        js, _ = self._get(self.keys.joint_states)
        held = ""
        if isinstance(js, JointState):
            self._holds += 1
            hold = hold_trajectory(f"app-hold-{self._holds}", SERVICE, js.position, js.stamp_ns)
            self.pub_traj.put(hold.encode())
            held = "holding"
        answer = self._planner_reply(replies)
        logger.warning("stop pressed: %s; planner: %s", held or "no joint state to hold at", answer.message)
        if not held:
            return Reply(answer.ok, f"no joint state seen: only the planner was asked to stop ({answer.message})")
        return Reply(True, "stopped: the spoon holds still" + ("" if answer.ok else f" ({answer.message})"))

    def reset(self) -> Reply:
        """Ask the safety monitor to reset after a trip (it refuses unless the arm is still and nothing presses)."""
        for reply in self.session.get(self.keys.safety_reset, timeout=QUERY_TIMEOUT_S):
            if reply.ok is None:
                why = reply.err.payload.to_string() if reply.err is not None else "an error"
                return Reply(False, f"the safety monitor refused: {why}")
            try:
                r = SafetyResetReply.decode(reply.ok.payload.to_bytes())
            except (DecodeError, ValidationError) as exc:
                return Reply(False, f"the safety monitor's answer did not decode: {exc}")
            return Reply(r.ok, r.reason)
        return Reply(False, f"no answer from the safety monitor within {QUERY_TIMEOUT_S:g} s: is it running?")

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
