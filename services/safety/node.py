"""The safety service's Zenoh node: I/O only. Callbacks put what arrived into the worker's inbox
(services/safety/worker.py, the one thread that owns the pure Monitor); a timer thread puts a
heartbeat tick there on *wall* time (in lockstep the worker beats at every grid time instead).

No thread waits on a lock another holds (under SCHED_FIFO there are no time slices, and a worker that
is never idle would keep a lock from the callbacks that wait on it). A hold is published the moment it
is judged, before anything else, reliably with real-time priority.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
import uuid

import numpy as np
import zenoh

from common.collision import SceneChecker
from common.config import FeedingConfig
from common.keys import Keys
from common.lockstep_link import Participant, read_output_tag
from common.messages import (
    SafetyResetReply,
)
from common.model import build_robot_model
from common.plausible import JointStateFilter
from common.rejects import Rejects
from common.trajectory import Limits
from services.safety.config import SafetyConfig
from services.safety.core import Monitor, Outgoing
from services.safety.holder import HolderWatch
from services.safety.proximity import person_guard
from services.safety.speed import speed_check
from services.safety.worker import JS_MAX_AHEAD_S, Inbox, MonitorWorker

logger = logging.getLogger(__name__)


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
            holder=HolderWatch(expected=cfg.tool.compliance.enabled, stale_after_s=scfg.holder_stale_s),
            instance=f"{os.getpid()}-{uuid.uuid4().hex[:8]}",
        )
        self.inbox: Inbox = queue.SimpleQueue()  # what arrived, in order (services/safety/worker.py)
        self.seq = 0
        self.lockstep_ns = lockstep_ns
        self.lockstep: Participant | None = None  # declared last, once everything it vouches for is set up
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
            session.declare_subscriber(keys.holder, self._on_holder),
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
        js_filter = JointStateFilter(
            robot.lower,
            robot.upper,
            velocity=cfg.sim.velocity_limits,
            resync_after_s=scfg.stale_after_s,
            max_ahead_s=JS_MAX_AHEAD_S,
        )
        self.worker = MonitorWorker(
            self.monitor, self.inbox, self, self.rejects, js_filter, lockstep=self.lockstep, lockstep_ns=lockstep_ns
        )

    # -- Outputs (worker.Outputs), called on the worker thread

    def send(self, out: Outgoing) -> None:
        """Publish holds first, then a status at once if the state changed. Called on the worker thread."""
        for traj in out.trajectories:
            self._put(self.pub_traj, self.keys.safety_trajectory, traj.encode())
            logger.warning("%s published (%s): %s", traj.id, traj.phase, self.monitor.reason)
        if out.changed:
            self.status()

    def status(self) -> None:
        self._put(self.pub_status, self.keys.safety_status, self.monitor.status(self.seq).encode())
        self.seq += 1

    def _put(self, pub: zenoh.Publisher, key: str, payload: bytes) -> None:
        """Publish ``payload``; in lockstep tagged with its index and counted (common.lockstep_link)."""
        if self.lockstep is None:
            pub.put(payload)
        else:
            pub.put(payload, attachment=self.lockstep.tag(key))
            self.lockstep.sent(key)

    # -- callbacks (Zenoh threads): enqueue only

    def _on_joint_state(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("js", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_trajectory(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("traj", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_sim_status(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("sim", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_holder(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("holder", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_person(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("person", str(sample.key_expr), sample.payload.to_bytes()))
        if self.lockstep is not None:  # in the inbox: an ack counting it may be taken now
            self.lockstep.arrived(self.keys.person, read_output_tag(sample.attachment))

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

    # -- heartbeat timer thread

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / self.scfg.heartbeat_hz
        logger.info(
            "safety monitor: estimators %s, reaction %s, heartbeat %.0f Hz",
            "+".join(self.scfg.estimators),
            self.scfg.reaction,
            self.scfg.heartbeat_hz,
        )
        work = self.worker.work if self.lockstep is None else self.worker.work_lockstep
        worker = threading.Thread(target=work, args=(stop,), name="safety-monitor", daemon=True)
        worker.start()
        if self.lockstep is not None:
            stop.wait()  # heartbeats go with the grid times judged, in sim time (MonitorWorker.work_lockstep)
            worker.join(1.0)
            return
        next_t = time.monotonic()
        while not stop.is_set():
            self.inbox.put(("tick", "", None))
            next_t += period
            delay = next_t - time.monotonic()
            if delay < 0:
                next_t = time.monotonic()  # fell behind (or was stopped): do not burst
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
