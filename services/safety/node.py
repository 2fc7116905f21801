"""The safety service's Zenoh node: decodes inputs, calls the Monitor, publishes holds and heartbeats.

Threads: Zenoh callbacks (joint_states, trajectories, sim/status, perception/person, the
reset queryable) only put what arrived into one inbox, in arrival order; a timer thread
puts a heartbeat tick there on *wall* time. One worker thread owns the pure Monitor and
takes everything from the inbox in order, keeping only the newest of the joint states
waiting (a monitor that falls behind judges the latest state, not a backlog). So a sim
status or a trajectory is never judged out of order with the joint states around it, and
no thread waits on a lock another holds (under SCHED_FIFO there are no time slices, and a
worker that is never idle would keep a lock from the callbacks that wait on it). A hold is
published by the worker the moment it judges the trip, before anything else, reliably with
real-time priority.
"""

from __future__ import annotations

import contextlib
import heapq
import logging
import os
import queue
import threading
import time
import uuid
from collections import deque

import numpy as np
import zenoh

from common.collision import SceneChecker
from common.config import FeedingConfig
from common.errors import DecodeError, ValidationError
from common.keys import Keys
from common.lockstep import on_grid
from common.lockstep_link import Participant
from common.messages import (
    JointState,
    JointTrajectory,
    PersonPercept,
    SafetyResetReply,
    SimStatus,
)
from common.model import build_robot_model
from common.plausible import JointStateFilter, StampOrder, outside_workspace
from common.rejects import Rejects
from common.trajectory import Limits
from services.safety.config import SafetyConfig
from services.safety.core import Monitor, Outgoing
from services.safety.proximity import person_guard
from services.safety.speed import speed_check

logger = logging.getLogger(__name__)


def _stamp_or_none(payload: bytes) -> int | None:
    """The stamp of a sim status, to keep it in order with the joint states; None when it does not decode."""
    try:
        return SimStatus.decode(payload).stamp_ns
    except (DecodeError, ValidationError):
        return None


JS_MAX_AHEAD_S = 0.5
"""s of sim time: a joint state further ahead of the last one is not the live stream (at the speeds the monitor
runs at, a real gap that long has faulted it on staleness already)."""

RESYNC_S = 1.0
"""s of wall time with no sim/status (or percept) taken: a new sequence of stamps is taken (a restarted sim)."""


class SafetyNode:
    def __init__(
        self, cfg: FeedingConfig, scfg: SafetyConfig, session: zenoh.Session, keys: Keys, *, lockstep_ns: int = 0
    ) -> None:
        self.cfg, self.scfg, self.session, self.keys = cfg, scfg, session, keys
        robot = build_robot_model(cfg)
        limits = Limits(
            lower=robot.lower,
            upper=robot.upper,
            velocity=np.full(6, 1e3),  # the sim enforces limits; the mirror only needs the path
            start_tolerance=cfg.sim.start_tolerance,
            samples_per_segment=1,
        )
        self.monitor = Monitor(
            scfg,
            robot,
            head_center=np.array(cfg.scene.head_center),
            limits=limits,
            guard=person_guard(cfg, scfg.proximity),
            scene=SceneChecker(cfg, margin=scfg.retract.clearance, self_collision=True),
            joint_velocity=min(cfg.sim.velocity_limits),
            speed=speed_check(cfg, robot) if scfg.speed_check else None,
            instance=f"{os.getpid()}-{uuid.uuid4().hex[:8]}",
        )
        # What arrived, in order: (kind, key, payload); kind js | traj | sim | person | tick | reset.
        self.inbox: queue.SimpleQueue[tuple[str, str, object]] = queue.SimpleQueue()
        # Forged or replayed joint states never reach the monitor: they would trip it, or plan a retract from
        # nowhere. Used by the worker only.
        self.js_filter = JointStateFilter(
            robot.lower,
            robot.upper,
            velocity=cfg.sim.velocity_limits,
            resync_after_s=scfg.stale_after_s,
            max_ahead_s=JS_MAX_AHEAD_S,
        )
        # Worker only: an old sim status would move the mirror's hold back in time, an old percept would run the
        # person filter backwards.
        self.status_order = StampOrder(strict=False, resync_after_s=RESYNC_S)
        self.person_order = StampOrder(strict=True, resync_after_s=RESYNC_S)
        self.seq = 0
        self.frames: list[tuple[int, int, PersonPercept]] = []  # lockstep: (released ns, seq, frame), a heap
        self.clock = time.monotonic  # the monitor's clock: wall time, or in lockstep the sim time judged
        self.wall = time.monotonic  # the plausibility filters' clock (stream resyncs), wall time in every mode
        # Lockstep (common/lockstep.py): every joint state judged, in order, the frames taken at their release
        # times once the perception stand-in has acknowledged them, a heartbeat and an ack at each grid time.
        self.lockstep_ns = lockstep_ns
        self.lockstep: Participant | None = None  # declared last, once everything it vouches for is set up
        self.sim_now = 0.0  # s, lockstep: the stamp of the state being judged
        if lockstep_ns:
            self.clock = lambda: self.sim_now
        self.pub_traj = session.declare_publisher(
            keys.safety_trajectory,  # the sim lets motion on this key (only) through a blocked gate
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self.pub_status = session.declare_publisher(
            keys.safety_status,
            reliability=zenoh.Reliability.RELIABLE,
            # In lockstep the sim and the planner count the verdicts: every one must arrive.
            congestion_control=zenoh.CongestionControl.BLOCK if lockstep_ns else zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self.pub_errors = session.declare_publisher(keys.errors("safety"), reliability=zenoh.Reliability.RELIABLE)
        # Stamped with the monitor's latest joint state (read on the worker thread, where every rejection is made).
        self.rejects = Rejects(
            self.pub_errors, "safety", lambda: self.monitor.last_js.stamp_ns if self.monitor.last_js else 0, logger
        )
        self.subs = [
            session.declare_subscriber(keys.joint_states, self._on_joint_state),
            session.declare_subscriber(keys.trajectory, self._on_trajectory),
            session.declare_subscriber(keys.safety_trajectory, self._on_trajectory),  # ours: mirrored the same way
            session.declare_subscriber(keys.sim_status, self._on_sim_status),
            session.declare_subscriber(keys.person, self._on_person),  # the person: perception only, never sim/truth
        ]
        self.queryable = session.declare_queryable(keys.safety_reset, self._on_reset)
        # One token per instance: the sim follows the one instance whose token is alive, and its heartbeats
        # name it; a replaced instance's token vanishing does not read as this one dying.
        self.token = session.liveliness().declare_token(keys.safety_alive(self.monitor.instance))
        self.lockstep = (
            Participant(
                session,
                keys,
                "safety",
                on_change=lambda: self.inbox.put(("wake", "", None)),
                outputs=(keys.safety_status, keys.safety_trajectory),
                watched=(keys.person,),
            )
            if lockstep_ns
            else None
        )

    # -- helpers

    def _send(self, out: Outgoing) -> None:
        """Publish holds first, then a status at once if the state changed. Called on the worker thread."""
        for traj in out.trajectories:
            self.pub_traj.put(traj.encode())
            if self.lockstep is not None:
                self.lockstep.sent(self.keys.safety_trajectory)
            logger.warning("%s published (%s): %s", traj.id, traj.phase, self.monitor.reason)
        if out.changed:
            self._publish_status()

    def _publish_status(self) -> None:
        self.pub_status.put(self.monitor.status(self.seq).encode())
        self.seq += 1
        if self.lockstep is not None:
            self.lockstep.sent(self.keys.safety_status)

    # -- callbacks (Zenoh threads): enqueue only

    def _on_joint_state(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("js", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_trajectory(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("traj", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_sim_status(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("sim", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_person(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("person", str(sample.key_expr), sample.payload.to_bytes()))
        if self.lockstep is not None:
            self.lockstep.arrived(self.keys.person)  # in the inbox: an ack counting it may be taken now

    def _on_reset(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        if payload:
            # A reset has no parameters: a payload is someone else's request sent here, and must not clear a latch.
            reason = f"safety/reset takes an empty request, got {len(payload)} bytes: nothing was reset"
            # Refused here, on Zenoh's thread, without a look at the monitor (the worker's alone): stamp 0.
            query.reply_err(self.rejects.report(self.keys.safety_reset, reason, len(payload), stamp_ns=0).encode())
            return
        done, cancelled = threading.Event(), threading.Event()
        answer: list[SafetyResetReply] = []
        self.inbox.put(("reset", str(query.key_expr), (answer, done, cancelled)))
        if not done.wait(2.0):  # the worker is stuck: say so rather than leave the caller waiting
            cancelled.set()  # and never grant it later, behind the caller's back
            query.reply_err(b"safety monitor busy: its worker did not answer within 2 s")
            return
        query.reply(self.keys.safety_reset, answer[0].encode())

    # -- the worker: the only thread that touches the monitor

    def _work(self, stop: threading.Event) -> None:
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
                    self._send(self.monitor.on_joint_state(js, self.clock()))
                # else: an older joint state waiting behind a newer one: judge the newest only

    def _work_lockstep(self, stop: threading.Event) -> None:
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
                        pending.append((js.stamp_ns, "js", key, js))
                elif kind == "sim":
                    assert isinstance(payload, bytes)
                    stamp = _stamp_or_none(payload)
                    pending.append((stamp if stamp is not None else -1, kind, key, payload))
                elif kind != "wake":
                    self._handle(kind, key, payload)
            took, batch = bool(batch), []
            released = bool(pending) and pending[0][0] <= covered
            while pending and pending[0][0] <= covered:
                stamp, kind, key, item = pending.popleft()
                if kind == "sim":
                    assert isinstance(item, bytes)
                    self._handle_message(kind, key, item)
                    continue
                assert isinstance(item, JointState)
                while self.frames and self.frames[0][0] <= stamp:
                    self.monitor.on_person(heapq.heappop(self.frames)[2])
                self.sim_now = stamp * 1e-9
                self._send(self.monitor.on_joint_state(item, self.clock()))
                if on_grid(stamp, self.lockstep_ns):
                    self._send(self.monitor.tick(self.clock()))
                    self._publish_status()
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
            self._send(self.monitor.tick(self.clock()))
            self._publish_status()
        elif kind == "reset":
            assert isinstance(payload, tuple)
            answer: list[SafetyResetReply] = payload[0]
            done: threading.Event = payload[1]
            if payload[2].is_set():
                return  # the caller was told the monitor was busy
            out = self.monitor.reset(self.clock())
            self._send(out)
            assert out.reply is not None
            logger.info("reset requested: %s", out.reply.reason)
            answer.append(SafetyResetReply(ok=out.reply.ok, state=self.monitor.state.wire, reason=out.reply.reason))
            done.set()
        else:
            assert isinstance(payload, bytes)
            self._handle_message(kind, key, payload)

    def _handle_message(self, kind: str, key: str, payload: bytes) -> None:
        if kind == "traj":
            # The sim refuses a malformed one too (and holds); the mirror says so for its own part: nothing mirrored.
            traj = self.rejects.decoded(JointTrajectory, payload, key, "malformed trajectory not mirrored")
            if traj is None:
                return
            self.monitor.on_trajectory(traj)
        elif kind == "sim":
            st = self.rejects.decoded(SimStatus, payload, key, "malformed sim status ignored")
            if st is None:
                return
            why = self.status_order.problem(st.stamp_ns, self.wall(), what="sim status")
            if why is not None:
                self.rejects.report(key, f"implausible sim status ignored: {why}", len(payload))
                return
            self.status_order.accept(st.stamp_ns, self.wall())
            # When it began, not when this status was sent: the status of the change itself may be dropped
            # on a congested link (DROP), and a plan started one status late (up to 50 ms of sim time) would
            # read as millimetres of tracking error at speed.
            began = st.started_ns if st.state in ("executing", "holding") and st.started_ns > 0 else st.stamp_ns
            self.monitor.on_sim_status(began * 1e-9, st.state, st.trajectory_id)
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

    # -- heartbeat timer thread

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / self.scfg.heartbeat_hz
        logger.info(
            "safety monitor: estimators %s, reaction %s, heartbeat %.0f Hz",
            "+".join(self.scfg.estimators),
            self.scfg.reaction,
            self.scfg.heartbeat_hz,
        )
        work = self._work if self.lockstep is None else self._work_lockstep
        worker = threading.Thread(target=work, args=(stop,), name="safety-monitor", daemon=True)
        worker.start()
        if self.lockstep is not None:
            stop.wait()  # heartbeats go with the grid times judged, in sim time (_work_lockstep)
            worker.join(1.0)
            return
        next_t = self.clock()
        while not stop.is_set():
            self.inbox.put(("tick", "", None))
            next_t += period
            delay = next_t - self.clock()
            if delay < 0:
                next_t = self.clock()  # fell behind (or was stopped): do not burst
            else:
                stop.wait(delay)
        worker.join(1.0)

    def close(self) -> None:
        if self.lockstep is not None:
            self.lockstep.close()
        for s in self.subs:
            s.undeclare()
        self.queryable.undeclare()
        self.token.undeclare()
