"""The sim's Zenoh node: steps the world, executes trajectories, publishes state.

Threading: Zenoh callbacks only enqueue (the inboxes, services/sim/safety_link.py for the safety gate,
services/sim/lockstep_gate.py for lockstep); the loop thread owns MuJoCo and everything else. Pacing
(services/sim/pacing.py): real time x ``speed`` (0 = as fast as possible), measured as a real-time factor over
each wall second. Every stamp is sim time.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass

import numpy as np
import zenoh

from common.config import FeedingConfig
from common.keys import Keys
from common.lockstep import grid_ns, on_grid
from common.messages import HOLDER_RELEASED, SafetyStatus
from common.rejects import Rejects
from common.session import track_token
from common.trajectory import Limits
from services.sim import intake, outputs, watchdog
from services.sim.core import Executor
from services.sim.head_motion import draw
from services.sim.lockstep_gate import LockstepGate
from services.sim.pacing import Pacer, Viewer
from services.sim.physics import SimWorld
from services.sim.safety_link import SafetyLink
from services.sim.scene_driver import SceneDriver
from services.sim.truth import head_truth

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class SimOptions:
    speed: float  # requested real-time factor; 0 = as fast as possible
    viewer: bool = False
    duration: float = 0.0  # s of sim time to run; 0 = until stopped
    require_safety: bool = True  # refuse motion until the trusted monitor says ok (False: armed at its first heartbeat)
    lockstep: bool = False  # advance only as the registered consumers judge (common/lockstep.py); speed is ignored
    lockstep_wait: tuple[str, ...] = ()  # lockstep consumers to wait for before the first step


class SimNode:
    def __init__(self, cfg: FeedingConfig, session: zenoh.Session, keys: Keys, opts: SimOptions) -> None:
        self.cfg, self.session, self.keys, self.opts = cfg, session, keys, opts
        self.world = w = SimWorld(cfg)
        self.limits = Limits(
            lower=w.lower,
            upper=w.upper,
            velocity=np.array(cfg.sim.velocity_limits),
            start_tolerance=cfg.sim.start_tolerance,
            samples_per_segment=cfg.sim.sample_checks_per_segment,
        )
        self.executor = Executor(self.limits, w.q())
        self.inbox: queue.SimpleQueue[tuple[str, bytes, bool]] = queue.SimpleQueue()  # key, payload, from the monitor
        self.scene_inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self.every = outputs.Every.of(cfg)  # physics steps between publications of each output
        self.seq = 0
        self.pacer = Pacer(0.0 if opts.lockstep else opts.speed, w.time)  # and the real-time factor reached
        self._last_status: tuple[str, str] = ("", "")
        self.safety = SafetyLink(
            require_safety=opts.require_safety,
            timeout_s=cfg.sim.safety_timeout_s,
            lockstep=opts.lockstep,
            hold=lambda reason: self._hold(reason, by="watchdog"),
        )
        motion = draw(cfg.sim.head_motion, cfg.sim.head_motion_seed) if cfg.sim.head_motion else None
        self.scene = SceneDriver(w, cfg.scene.neck, motion)
        self.period_ns = grid_ns(cfg.sim.lockstep.period_s, cfg.sim.timestep)
        # The outputs lockstep waits for with the acks: the planner's and the monitor's motions, its verdicts.
        watched = (keys.trajectory, keys.safety_trajectory, keys.safety_status)
        self.lockstep = LockstepGate(cfg.sim.lockstep, expected=opts.lockstep_wait, watched=watched)

        # Real time: high-rate state drops on a congested link. Lockstep: every consumer acks every grid state.
        cc = zenoh.CongestionControl.BLOCK if opts.lockstep else zenoh.CongestionControl.DROP
        self.pub_js = session.declare_publisher(keys.joint_states, congestion_control=cc)
        # Ground truth only under sim/truth/**: for judging, and for the perception stand-in (its own process).
        self.pub_contacts = session.declare_publisher(keys.truth_contacts, congestion_control=cc)
        self.pub_head = session.declare_publisher(keys.truth_head, congestion_control=cc)
        self.pub_status = session.declare_publisher(keys.sim_status)
        self.pub_holder = session.declare_publisher(keys.holder, congestion_control=cc)
        self.pub_errors = session.declare_publisher(keys.errors("sim"), reliability=zenoh.Reliability.RELIABLE)
        self.rejects = Rejects(self.pub_errors, "sim", lambda: self.world.stamp_ns, logger)
        self.alive_tokens: set[str] = set()  # touched only on the liveliness callback thread
        self.consumers: set[str] = set()  # touched only on the liveliness callback thread
        self._subs = [
            session.declare_subscriber(keys.trajectory, self._on_trajectory),
            # The monitor's own motions (its holds and retract) come on its own key: in secure mode only the
            # safety service may put there; a field of the message proves nothing.
            session.declare_subscriber(keys.safety_trajectory, self._on_safety_trajectory),
            session.declare_subscriber(keys.safety_status, self._on_safety_status),
            # A stop button's line: a controlled stop from its own reference, whatever the gate says (no motion).
            session.declare_subscriber(keys.stop, self._on_stop),
            session.declare_subscriber(keys.scene_command, self._on_scene),
            session.liveliness().declare_subscriber(keys.safety_alive_any, self._on_safety_alive, history=True),
        ]
        if opts.lockstep:
            self._subs += [
                session.declare_subscriber(keys.lockstep_ack_any, self._on_lockstep_ack),
                session.liveliness().declare_subscriber(
                    keys.lockstep_consumer_any, self._on_lockstep_consumer, history=True
                ),
            ]

    # -- zenoh callbacks (other threads): enqueue only

    def _on_trajectory(self, sample: zenoh.Sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes(), False))
        self._arrived(self.keys.trajectory, sample)

    def _on_safety_trajectory(self, sample: zenoh.Sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes(), True))
        self._arrived(self.keys.safety_trajectory, sample)

    def _on_stop(self, sample: zenoh.Sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes(), False))

    def _arrived(self, key: str, sample: zenoh.Sample) -> None:
        if self.opts.lockstep:
            self.lockstep.arrived(key, sample.attachment)

    def _on_scene(self, sample: zenoh.Sample) -> None:
        self.scene_inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

    def _on_lockstep_ack(self, sample: zenoh.Sample) -> None:
        why = self.lockstep.ack(sample)
        if why is not None:
            self.rejects.report(str(sample.key_expr), why, len(sample.payload.to_bytes()))

    def _on_lockstep_consumer(self, sample: zenoh.Sample) -> None:
        self.lockstep.consumers(track_token(self.consumers, sample))

    def _on_safety_alive(self, sample: zenoh.Sample) -> None:
        self.safety.alive(track_token(self.alive_tokens, sample))

    def _on_safety_status(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        st = self.rejects.decoded(SafetyStatus, payload, str(sample.key_expr), "malformed safety status ignored")
        if st is not None:  # else not a heartbeat: the watchdog will notice the silence; the sender is told why
            self.safety.heartbeat(st, self.world.stamp_ns)  # the world's clock, read as it runs
        self._arrived(self.keys.safety_status, sample)

    # -- loop thread

    def _take_trajectories(self) -> None:
        while True:
            try:
                key, payload, from_monitor = self.inbox.get_nowait()
            except queue.Empty:
                return
            ex, w, decel = self.executor, self.world, self.cfg.sim.stop_deceleration
            if key == self.keys.stop:  # a stop line: whatever arrives stops the arm
                report = intake.stop(ex, w, payload, deceleration=decel)
            else:
                report = intake.take(ex, w, self.limits, self.safety, payload, from_monitor=from_monitor, decel=decel)
            if report:
                self.rejects.report(key, report, len(payload))
            self._publish_status()

    def _on_silent(self, missing: list[str], waited: float, t: int) -> None:
        """Lockstep: a consumer did not judge the grid time ``t`` in time: the arm holds (the monitor's silence
        also counts as a lost heartbeat at the gate)."""
        names = ", ".join(missing)
        if "safety" in missing:
            self.safety.event(watchdog.Tick(waited))
        why = f"did not judge sim time {t * 1e-9:.3f} s within {self.cfg.sim.lockstep.timeout_s:g} s: holding"
        self._hold(f"lockstep: {names} {why}", by="lockstep")

    def _hold(self, reason: str, *, by: str, decel: float = 0.0) -> None:
        """Hold the arm as trajectory ``by`` (who held it): where it is now, or a controlled stop at ``decel``."""
        self.executor.halt(self.world.time, self.world.q(), reason=reason, deceleration=decel)
        self.executor.trajectory_id, self.executor.phase, self.executor.waypoint = by, "hold", ""
        self._publish_status()

    def _publish_state(self, *, truth: bool = True) -> None:
        """robot/joint_states; with ``truth``, sim/truth/contacts and sim/truth/head of the same step too."""
        js = outputs.joint_state(self.world, self.seq)
        self.pub_js.put(js.encode())
        self.seq += 1
        if truth:
            self.pub_contacts.put(outputs.contacts(self.world, js.seq).encode())
            self.pub_head.put(head_truth(self.world).encode())
        if self.world.holder.present and self.world.steps % self.every.holder == 0:
            self.pub_holder.put(outputs.holder(self.world, self.world.steps // self.every.holder).encode())

    def _publish_status(self) -> None:
        ex = self.executor
        age = self.safety.take_verdict_age()
        st = outputs.status(ex, self.world, rtf=self.pacer.rtf, speed=self.opts.speed, verdict_age_ns=age)
        self.pub_status.put(st.encode())
        self._last_status = (ex.state.value, ex.trajectory_id)

    def run(self, stop: threading.Event) -> None:
        w, ex, dt, lockstep = self.world, self.executor, self.cfg.sim.timestep, self.opts.lockstep
        viewer = Viewer(w.open_viewer() if self.opts.viewer else None)
        if lockstep:
            self.lockstep.await_start(stop)
        pacer = self.pacer
        pacer.restart(w.time)  # paced from the first step, not from start-up (or the lockstep consumers' arrival)
        logger.info(
            "sim running: %.0f Hz physics, joint_states at %.0f Hz, speed %s",
            1 / dt,
            1 / (dt * self.every.publish),
            f"lockstep ({self.period_ns / 1e6:g} ms grid)" if lockstep else (self.opts.speed or "max"),
        )
        self._publish_state()
        self._publish_status()
        n = self.every.control  # physics steps a control period: commands, servo targets and the head once a period
        while not stop.is_set():
            if lockstep:
                # Commands are taken only at grid times, once every consumer has judged the state of that time
                # (and sent what it had to say about it first): each takes effect at the same sim time every run.
                if on_grid(w.stamp_ns, self.period_ns):
                    self.lockstep.await_consumers(w.stamp_ns, stop, self._on_silent)
                    self.safety.handle(w.time)
                    self.scene.take(self.scene_inbox, self.rejects)
                    self._take_trajectories()
                self.scene.step(dt * n)
            else:
                self.safety.handle(w.time)
                self.scene.take(self.scene_inbox, self.rejects)
                self.scene.step(dt * n)
                self._take_trajectories()
            w.advance(*ex.reference(w.time + dt), n)  # the reference after the period's first step, at t + dt
            if w.holder_let_go:  # its switch on the controller's safety input: a controlled stop (the spoon is off)
                why, decel = f"{HOLDER_RELEASED} (it let go {w.holder.why})", self.cfg.sim.stop_deceleration
                self._hold(why, by="holder", decel=decel)
            if w.steps % self.every.publish == 0:
                self._publish_state(truth=w.steps % self.every.truth == 0)
            if w.steps % self.every.status == 0 or (ex.state.value, ex.trajectory_id) != self._last_status:
                self._publish_status()
            ahead = pacer.after_step(w.time)
            if not viewer.frame():
                break
            if self.opts.duration and w.time >= self.opts.duration:
                logger.info("reached --duration %.1f s of sim time", self.opts.duration)
                break
            if ahead:
                stop.wait(ahead)
        viewer.close()

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
