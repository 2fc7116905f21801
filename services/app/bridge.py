"""The feeding app's link to the bus: the latest statuses in, the person's and caregiver's commands out.

Zenoh callbacks store the latest planner, safety and sim status, the true contacts and the latest
joint state (for a stop's hold) and head pose (for the scene view), each with its arrival on the
wall clock, under one lock. Commands are Zenoh queries (planner/control, safety/reset) answered
with a :class:`Reply`; nothing here waits on the web server's event loop.

Stop: the app puts a StopRequest on robot/stop, on which the sim holds at its own current state
whatever its safety gate says (the request carries no motion), and asks the planner to pause (it
holds and can resume): the arm stops even with no planner.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from common.errors import DecodeError, ValidationError
from common.keys import OPERATOR, Keys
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
    StopRequest,
)
from common.rejects import Rejects
from services.app.words import Inputs

logger = logging.getLogger(__name__)

SERVICE = "app"
QUERY_TIMEOUT_S = 2.0  # s of wall time a command waits for the planner's or the monitor's answer


@dataclass(frozen=True, slots=True)
class Reply:
    ok: bool
    message: str


class Bridge:
    def __init__(self, session: zenoh.Session, keys: Keys, *, operator_link: Path | None = None) -> None:
        """``operator_link``: secure mode's Zenoh config of the operator's credential less its password (written by
        `feeding secure-config` as app/operator-link.json5): a reset then needs the password, typed on the page."""
        self.session, self.keys, self.operator_link = session, keys, operator_link
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[object, float]] = {}  # key -> (message, monotonic s at arrival)
        self.pub_stop = session.declare_publisher(
            keys.stop,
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
        return _answer(self._ask_planner(command, **fields), "the planner", _planner_reply)

    def _ask_planner(self, command: str, **fields: float | int | None) -> zenoh.Handler:
        cmd = PlannerCommand(command=command, **fields)  # type: ignore[arg-type]
        return self.session.get(self.keys.planner_control, payload=cmd.encode(), timeout=QUERY_TIMEOUT_S)

    def hold(self) -> zenoh.Handler:
        """A stop, sent: the planner asked to pause (first, so that it pauses rather than finds its segment
        preempted), then a StopRequest on robot/stop (the sim holds at once, at its own state). Nothing here waits:
        the web server calls it on its event loop itself. Returns the planner's replies (for :meth:`stopped`)."""
        replies = self._ask_planner("pause")
        js, _ = self._get(self.keys.joint_states)
        stamp = js.stamp_ns if isinstance(js, JointState) else 0
        self.pub_stop.put(
            StopRequest(source=SERVICE, reason="stop pressed in the feeding app", stamp_ns=stamp).encode()
        )
        return replies

    def stopped(self, replies: zenoh.Handler) -> Reply:
        """The answer to a stop :meth:`hold` sent, once the planner answered (or did not)."""
        answer = _answer(replies, "the planner", _planner_reply)
        logger.warning("stop pressed: holding on %s; planner: %s", self.keys.stop, answer.message)
        return Reply(True, "stopped: the spoon holds still" + ("" if answer.ok else f" ({answer.message})"))

    def stop(self) -> Reply:
        """Hold the arm now and wait for the planner's answer."""
        return self.stopped(self.hold())

    @property
    def reset_needs_password(self) -> bool:
        return self.operator_link is not None

    def reset(self, password: str | None = None) -> Reply:
        """Ask the safety monitor to reset after a trip (it refuses unless the arm is still and nothing presses).

        In secure mode (``operator_link``) the app's own credential may not reset: the request goes over a session
        of its own opened with the operator's credential and ``password``, which the router checks, and is closed."""
        if self.operator_link is None:
            return self._reset_on(self.session)
        if not password:
            return Reply(False, "a reset needs the operator's password")
        try:
            conf = zenoh.Config.from_file(str(self.operator_link))
        except zenoh.ZError as exc:
            logger.error("reset impossible: the operator link %s does not load (%s)", self.operator_link, exc)
            return Reply(False, f"the app's operator link does not load: {exc}")
        try:  # zenoh's errors here quote the whole config, the password with it: never shown, never logged
            conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": OPERATOR, "password": password}))
        except zenoh.ZError:
            return Reply(False, "the operator's password is not one zenoh takes")
        try:
            operator = zenoh.open(conf)
        except zenoh.ZError as exc:
            logger.warning("reset refused: no session with the operator's credential (%s)", exc)
            return Reply(False, "the operator's credential was refused: check the password")
        try:
            logger.info("reset asked with the operator's credential")
            return self._reset_on(operator)
        finally:
            operator.close()

    def _reset_on(self, session: zenoh.Session) -> Reply:
        replies = session.get(self.keys.safety_reset, timeout=QUERY_TIMEOUT_S)
        return _answer(replies, "the safety monitor", _reset_reply)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def _answer(replies: zenoh.Handler, who: str, read: Callable[[bytes], Reply]) -> Reply:
    """The first reply of a query to ``who``, ``read`` from its payload; a refusal, an answer that does not
    decode, or none within the timeout, in words."""
    for reply in replies:
        if reply.ok is None:
            why = reply.err.payload.to_string() if reply.err is not None else "an error"
            return Reply(False, f"{who} refused: {why}")
        try:
            return read(reply.ok.payload.to_bytes())
        except (DecodeError, ValidationError) as exc:
            return Reply(False, f"{who}'s answer did not decode: {exc}")
    return Reply(False, f"no answer from {who} within {QUERY_TIMEOUT_S:g} s: is it running?")


def _planner_reply(payload: bytes) -> Reply:
    r = PlannerReply.decode(payload)
    return Reply(r.ok, r.message)


def _reset_reply(payload: bytes) -> Reply:
    r = SafetyResetReply.decode(payload)
    return Reply(r.ok, r.reason)
