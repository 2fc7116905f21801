"""The safety service's worker: the only thread that touches the pure Monitor (services/safety/core.py).

The node's Zenoh callbacks put what arrived into one inbox, in arrival order, as (kind, key,
payload) with kind js | traj | sim | person | holder | tick | reset | wake; :meth:`MonitorWorker.work`
takes everything from it in order, keeping only the newest of the joint states waiting (a
monitor that falls behind judges the latest state, not a backlog), so a sim status or a
trajectory is never judged out of order with the joint states around it. In lockstep,
:meth:`MonitorWorker.work_lockstep` judges every joint state in order instead, each once the
frames released by its time are in, and the sim's statuses and holder readings in stamp order
among them. Every input is decoded and checked here; a refusal is logged and reported
(common.rejects). What the monitor decides goes out through :class:`Outputs`: holds first, the
moment a trip is judged.
"""

from __future__ import annotations

import contextlib
import heapq
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Protocol, TypeVar

from common.errors import DecodeError, ValidationError
from common.lockstep import on_grid
from common.messages import HolderState, JointState, JointTrajectory, PersonPercept, SafetyResetReply, SimStatus
from common.plausible import JointStateFilter, StampOrder, outside_workspace
from common.rejects import Rejects
from services.safety.core import Monitor, Outgoing

S = TypeVar("S", HolderState, SimStatus)  # the stamped inputs taken only in order

logger = logging.getLogger(__name__)

Inbox = queue.SimpleQueue[tuple[str, str, object]]

JS_MAX_AHEAD_S = 0.5
"""s of sim time: a joint state further ahead of the last one is not the live stream (at the speeds the monitor
runs at, a real gap that long has faulted it on staleness already)."""

RESYNC_S = 1.0
"""s of wall time with no sim/status (or percept) taken: a new sequence of stamps is taken (a restarted sim)."""


class Outputs(Protocol):
    def send(self, out: Outgoing) -> None:
        """Publish the monitor's holds first, then a status at once if its state changed."""

    def status(self) -> None:
        """Publish the monitor's status (a heartbeat)."""


class LockstepLink(Protocol):
    """The monitor's part in lockstep (common.lockstep_link.Participant)."""

    def upstream_done(self) -> int: ...

    def ack(self, stamp_ns: int) -> None: ...


STAMPED: dict[str, type[HolderState] | type[SimStatus]] = {"sim": SimStatus, "holder": HolderState}
"""The sim's other outputs (inbox kind: class), judged in lockstep in stamp order with the joint states."""


def _stamp_or_none(kind: str, payload: bytes) -> int | None:
    """The stamp of a sim status or a holder reading, to keep it in order with the joint states; None when it does
    not decode."""
    try:
        return STAMPED[kind].decode(payload).stamp_ns
    except (DecodeError, ValidationError):
        return None


def _in_stamp_order(pending: deque[tuple[int, str, str, object]], item: tuple[int, str, str, object]) -> None:
    """Append ``item`` to ``pending``, before any later-stamped one (Zenoh keeps no order between keys)."""
    i = len(pending)
    while i > 0 and pending[i - 1][0] > item[0]:
        i -= 1
    pending.insert(i, item)


class MonitorWorker:
    def __init__(
        self,
        monitor: Monitor,
        inbox: Inbox,
        out: Outputs,
        rejects: Rejects,
        filter_: JointStateFilter,
        *,
        lockstep: LockstepLink | None = None,
        lockstep_ns: int = 0,
    ) -> None:
        self.monitor, self.inbox, self.out, self.rejects = monitor, inbox, out, rejects
        # Forged or replayed joint states never reach the monitor: they would trip it, or plan a retract from
        # nowhere.
        self.js_filter = filter_
        # An old sim status would move the mirror's hold back in time, an old percept would run the person filter
        # backwards.
        self.status_order = StampOrder(strict=False, resync_after_s=RESYNC_S)
        self.person_order = StampOrder(strict=True, resync_after_s=RESYNC_S)
        self.holder_order = StampOrder(strict=True, resync_after_s=RESYNC_S)  # a restarted sim: anew after 1 s
        self.frames: list[tuple[int, int, PersonPercept]] = []  # lockstep: (released ns, seq, frame), a heap
        self.wall: Callable[[], float] = time.monotonic  # the plausibility filters' clock (stream resyncs), wall
        # Lockstep (common/lockstep.py): every joint state judged, in order, the frames taken at their release
        # times once the perception stand-in has acknowledged them, a heartbeat and an ack at each grid time.
        self.lockstep, self.lockstep_ns = lockstep, lockstep_ns
        self.sim_now = 0.0  # s, lockstep: the stamp of the state being judged
        # The monitor's clock: wall time, or in lockstep the sim time judged.
        self.clock: Callable[[], float] = (lambda: self.sim_now) if lockstep is not None else time.monotonic

    def work(self, stop: threading.Event) -> None:
        """Take the inbox in arrival order (real time), judging the newest joint state waiting at its place."""
        while not stop.is_set():
            try:
                first = self.inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            batch = [first]
            while True:
                try:
                    batch.append(self.inbox.get_nowait())
                except queue.Empty:
                    break
            # Every joint state is decoded and checked, in order (each refusal reported, none dropped unseen);
            # only the newest plausible one is judged, at its place among the other inputs.
            states = {
                i: self._joint_state(key, payload) for i, (kind, key, payload) in enumerate(batch) if kind == "js"
            }
            newest_js = max((i for i, js in states.items() if js is not None), default=-1)
            for i, (kind, key, payload) in enumerate(batch):
                if kind != "js":
                    self._handle(kind, key, payload)
                elif i == newest_js:
                    js = states[i]
                    assert js is not None
                    self.out.send(self.monitor.on_joint_state(js, self.clock()))
                elif (js := states[i]) is not None:
                    # An older joint state waiting behind a newer one: judge the newest only, but the mirror keeps
                    # where the arm was (a hold the sim took between the two begins there).
                    self.monitor.mirror_joint_state(js)

    def work_lockstep(self, stop: threading.Event) -> None:
        """The worker in lockstep: every joint state judged in order, each once the frames released by its time are in.

        The perception stand-in acknowledges a grid time after it has published the frames due by then; what
        came from the sim (joint states, sim statuses) waits here until that acknowledgement covers its stamp.
        The upstream's progress is read before the inbox is drained, so the frames it covers are taken first.
        """
        assert self.lockstep is not None
        pending: deque[tuple[int, str, str, object]] = deque()  # (stamp ns, kind, key, joint state | payload)
        batch: list[tuple[str, str, object]] = []
        while not stop.is_set():
            covered = self.lockstep.upstream_done()  # before the drain: the frames it covers are in the inbox
            while True:
                try:
                    batch.append(self.inbox.get_nowait())
                except queue.Empty:
                    break
            for kind, key, payload in batch:
                if kind == "js":
                    js = self._joint_state(key, payload)
                    if js is not None:
                        _in_stamp_order(pending, (js.stamp_ns, "js", key, js))
                elif kind in STAMPED:
                    # A holder reading too: taken at once, before the joint states stamped before it, a coupling that
                    # let go at 24.834 s was judged with the state of 24.824 s (the hold stamped before the release).
                    assert isinstance(payload, bytes)
                    stamp = _stamp_or_none(kind, payload)
                    _in_stamp_order(pending, (stamp if stamp is not None else -1, kind, key, payload))
                elif kind != "wake":
                    self._handle(kind, key, payload)
            took, batch = bool(batch), []
            released = bool(pending) and pending[0][0] <= covered
            while pending and pending[0][0] <= covered:
                stamp, kind, key, item = pending.popleft()
                if kind != "js":
                    assert isinstance(item, bytes)
                    self._handle_message(kind, key, item)
                    continue
                assert isinstance(item, JointState)
                while self.frames and self.frames[0][0] <= stamp:
                    self.monitor.on_person(heapq.heappop(self.frames)[2])
                self.sim_now = stamp * 1e-9
                self.out.send(self.monitor.on_joint_state(item, self.clock()))
                if on_grid(stamp, self.lockstep_ns):
                    self.out.send(self.monitor.tick(self.clock()))
                    self.out.status()
                    self.lockstep.ack(stamp)
            if not took and not released:
                with contextlib.suppress(queue.Empty):  # nothing to do: sleep until something arrives (an ack wakes)
                    batch = [self.inbox.get(timeout=0.05)]

    def _joint_state(self, key: str, payload: object) -> JointState | None:
        """The joint state in ``payload`` if it decodes and can be a measurement of the arm; else report why."""
        assert isinstance(payload, bytes)
        js = self.rejects.decoded(JointState, payload, key, "malformed joint state ignored")
        if js is None:
            return None
        why = self.js_filter.check(js, self.wall())
        if why is not None:
            self.rejects.report(key, f"implausible joint state ignored: {why}", len(payload))
            return None
        return js

    def _handle(self, kind: str, key: str, payload: object) -> None:
        if kind == "tick":
            self.out.send(self.monitor.tick(self.clock()))
            self.out.status()
        elif kind == "reset":
            assert isinstance(payload, tuple)
            answer: list[SafetyResetReply] = payload[0]
            done: threading.Event = payload[1]
            if payload[2].is_set():
                return  # the caller was told the monitor was busy
            out = self.monitor.reset(self.clock())
            self.out.send(out)
            assert out.reply is not None
            logger.info("reset requested: %s", out.reply.reason)
            answer.append(SafetyResetReply(ok=out.reply.ok, state=self.monitor.state.wire, reason=out.reply.reason))
            done.set()
        else:
            assert isinstance(payload, bytes)
            self._handle_message(kind, key, payload)

    def _in_order(self, cls: type[S], payload: bytes, key: str, order: StampOrder, what: str) -> S | None:
        """``payload`` decoded as ``cls`` if it is and its stamp is not older than the last taken; else None,
        reported to its sender."""
        msg = self.rejects.decoded(cls, payload, key, f"malformed {what} ignored")
        if msg is None:
            return None
        why = order.problem(msg.stamp_ns, self.wall(), what=what)
        if why is not None:
            self.rejects.report(key, f"implausible {what} ignored: {why}", len(payload))
            return None
        order.accept(msg.stamp_ns, self.wall())
        return msg

    def _handle_message(self, kind: str, key: str, payload: bytes) -> None:
        if kind == "traj":
            # The sim refuses a malformed one too (and holds); the mirror says so for its own part: nothing mirrored.
            traj = self.rejects.decoded(JointTrajectory, payload, key, "malformed trajectory not mirrored")
            if traj is None:
                return
            self.monitor.on_trajectory(traj)
        elif kind == "holder":
            # An old reading (a replay, a stranger) would make a fresh holder read stale, or a seated one released.
            hs = self._in_order(HolderState, payload, key, self.holder_order, "holder state")
            if hs is None:  # unheard: it goes stale, and that is a fault
                return
            self.out.send(self.monitor.on_holder(hs, self.clock()))
        elif kind == "sim":
            st = self._in_order(SimStatus, payload, key, self.status_order, "sim status")
            if st is None:
                return
            # When it began, not when this status was sent: the status of the change itself may be dropped
            # on a congested link (DROP), and a plan started one status late (up to 50 ms of sim time) would
            # read as millimetres of tracking error at speed.
            began = st.started_ns if st.state in ("executing", "holding") and st.started_ns > 0 else st.stamp_ns
            self.monitor.on_sim_status(began * 1e-9, st.state, st.trajectory_id, st.stopping_s)
        else:
            percept = self.rejects.decoded(PersonPercept, payload, key, "malformed person percept ignored")
            if percept is None:
                return
            why = self.person_order.problem(percept.stamp_ns, self.wall(), what="percept") or outside_workspace(
                "PersonPercept",
                {"head_center": percept.head_center, "mouth": percept.mouth, "hand_center": percept.hand_center},
            )
            if why is not None:
                self.rejects.report(key, f"implausible person percept ignored: {why}", len(payload))
                return
            self.person_order.accept(percept.stamp_ns, self.wall())
            if self.lockstep is not None and percept.released_ns > 0:
                heapq.heappush(self.frames, (percept.released_ns, percept.seq, percept))
            else:
                self.monitor.on_person(percept)
