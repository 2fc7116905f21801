"""The sim's Zenoh node: steps the world, executes trajectories, publishes state.

Threading: Zenoh callbacks only enqueue payloads; the loop thread owns MuJoCo.
Pacing: real time × ``speed`` (0 = as fast as possible), measured as a
real-time factor over each wall second. Every stamp is sim time.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from common.config import FeedingConfig
from common.errors import DecodeError, ValidationError
from common.keys import Keys
from common.lockstep import Acks, grid_ns, on_grid
from common.lockstep_link import read_ack, sent_counts
from common.messages import (
    JOINT_NAMES,
    Contacts,
    JointState,
    JointTrajectory,
    SafetyStatus,
    SceneCommand,
    SimStatus,
)
from common.rejects import Rejects
from common.session import track_token
from common.trajectory import Limits
from services.sim import watchdog
from services.sim.core import ExecState, Executor, is_hold
from services.sim.head_motion import HeadMotion, draw
from services.sim.physics import SimWorld
from services.sim.scene_command import scene_command_problem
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
        self.cfg = cfg
        self.session = session
        self.keys = keys
        self.opts = opts
        self.world = SimWorld(cfg)
        w = self.world
        self.limits = Limits(
            lower=w.lower,
            upper=w.upper,
            velocity=np.array(cfg.sim.velocity_limits),
            start_tolerance=cfg.sim.start_tolerance,
            samples_per_segment=cfg.sim.sample_checks_per_segment,
        )
        self.executor = Executor(self.limits, w.q())
        self.inbox: queue.SimpleQueue[tuple[str, bytes, bool]] = queue.SimpleQueue()  # key, payload, from the monitor
        steps_per_s = 1.0 / cfg.sim.timestep
        self.publish_every = max(1, round(steps_per_s / cfg.sim.publish_rate_hz))
        truth_hz = cfg.sim.truth_rate_hz or cfg.sim.publish_rate_hz
        self.truth_every = self.publish_every * max(1, round(cfg.sim.publish_rate_hz / truth_hz))  # steps
        self.status_every = max(1, round(steps_per_s / cfg.sim.status_rate_hz))
        self.seq = 0
        self.rtf = 0.0
        self._last_status: tuple[str, str] = ("", "")
        # Safety gate (services.sim.watchdog): heartbeats and liveliness changes arrive on Zenoh threads,
        # the loop thread owns the gate; wall time from time.monotonic.
        self.gate = watchdog.Gate(watchdog.GateState.WAITING if opts.require_safety else watchdog.GateState.DISARMED)
        # (wall s at arrival, the event, for a heartbeat the sim time then minus the judged state's, ns)
        self.heartbeats: queue.SimpleQueue[tuple[float, watchdog.Heartbeat | watchdog.Alive, int | None]] = (
            queue.SimpleQueue()
        )
        self.verdict_age_ns: int | None = None  # the oldest trusted verdict since the last sim/status
        self.last_heartbeat: float | None = None
        self.safety_reason = ""

        self.pub_js = session.declare_publisher(keys.joint_states, congestion_control=zenoh.CongestionControl.DROP)
        # Ground truth only under sim/truth/**: for judging, and for the perception stand-in (its own process).
        drop = zenoh.CongestionControl.DROP
        self.pub_contacts = session.declare_publisher(keys.truth_contacts, congestion_control=drop)
        self.pub_status = session.declare_publisher(keys.sim_status)
        self.pub_errors = session.declare_publisher(keys.errors("sim"), reliability=zenoh.Reliability.RELIABLE)
        self.rejects = Rejects(self.pub_errors, "sim", lambda: self.world.stamp_ns, logger)
        self.pub_head = session.declare_publisher(keys.truth_head, congestion_control=drop)
        self.sub_traj = session.declare_subscriber(keys.trajectory, self._on_trajectory)
        # The monitor's own motions (its holds and retract) come on its own key: in secure mode only the
        # safety service may put there; a field of the message proves nothing.
        self.sub_safety_traj = session.declare_subscriber(keys.safety_trajectory, self._on_safety_trajectory)
        self.sub_safety = session.declare_subscriber(keys.safety_status, self._on_safety_status)
        self.sub_scene = session.declare_subscriber(keys.scene_command, self._on_scene)
        self.alive_tokens: set[str] = set()  # touched only on the liveliness callback thread
        self.sub_alive = session.liveliness().declare_subscriber(
            keys.safety_alive_any, self._on_safety_alive, history=True
        )
        self.scene_inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self.head_offset = np.zeros(3)
        self.head_target = np.zeros(3)
        self.head_speed = 0.06
        self.yaw = self.yaw_target = 0.0  # rad, the head's turn and where it is turning to
        self.yaw_speed = 1.0
        self.motion: HeadMotion | None = None  # a scripted head motion playing since motion_start (sim s)
        self.motion_start = 0.0
        if cfg.sim.head_motion:
            self._play(draw(cfg.sim.head_motion, cfg.sim.head_motion_seed))
        # Lockstep: acknowledgements and registrations arrive on Zenoh threads, the loop thread owns the barrier.
        self.period_ns = grid_ns(cfg.sim.lockstep.period_s, cfg.sim.timestep)
        # The outputs it waits for with the acks: the planner's and the monitor's motions, the monitor's verdicts.
        self.watched = (keys.trajectory, keys.safety_trajectory, keys.safety_status)
        self.barrier = Acks(expected=opts.lockstep_wait, watched=self.watched)
        # ("", consumers alive) | (consumer, (stamp, sent per key)) | (key, None): a watched output arrived
        self.lockstep_q: queue.SimpleQueue[tuple[str, frozenset[str] | tuple[int, dict[str, int]] | None]] = (
            queue.SimpleQueue()
        )
        self.consumers: set[str] = set()  # touched only on the liveliness callback thread
        self.lockstep_subs = []
        if opts.lockstep:
            self.lockstep_subs = [
                session.declare_subscriber(keys.lockstep_ack_any, self._on_lockstep_ack),
                session.liveliness().declare_subscriber(
                    keys.lockstep_consumer_any, self._on_lockstep_consumer, history=True
                ),
            ]

    # -- zenoh callbacks (other threads): enqueue only

    def _on_trajectory(self, sample: zenoh.Sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes(), False))
        self._arrived(self.keys.trajectory)

    def _on_safety_trajectory(self, sample: zenoh.Sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes(), True))
        self._arrived(self.keys.safety_trajectory)

    def _arrived(self, key: str) -> None:
        """Lockstep: a watched output is in its queue (an ack that vouches for it may have come first)."""
        if self.opts.lockstep:
            self.lockstep_q.put((key, None))

    def _on_scene(self, sample: zenoh.Sample) -> None:
        self.scene_inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

    def _handle_scene(self, dt: float) -> None:
        """Apply scene commands; move the head towards its target at the commanded speed."""
        self._take_scene_commands()
        self._move_head(dt)

    def _take_scene_commands(self) -> None:
        while True:
            try:
                key, payload = self.scene_inbox.get_nowait()
            except queue.Empty:
                break
            cmd = self.rejects.decoded(SceneCommand, payload, key, "malformed scene command ignored")
            if cmd is None:
                continue
            neck = self.cfg.scene.neck
            why = scene_command_problem(cmd, neck_range=neck.range, yaw_range=neck.yaw_range)
            if why is not None:
                self.rejects.report(key, f"scene command refused, nothing changed: {why}", len(payload))
                continue
            if cmd.head_offset is not None or cmd.head_yaw is not None:
                self._stop_motion()
            if cmd.head_offset is not None:
                self.head_target = np.array(cmd.head_offset)
                self.head_speed = cmd.head_speed
            if cmd.head_yaw is not None:
                self.yaw_target = float(cmd.head_yaw)
                self.yaw_speed = cmd.head_yaw_speed
            if cmd.head_motion:
                self._play(draw(cmd.head_motion, cmd.head_motion_seed))
            if cmd.park_hand:
                self.world.set_hand(None)
            elif cmd.hand_center is not None:
                self.world.set_hand(np.array(cmd.hand_center), tracked=not cmd.hand_untracked, speed=cmd.hand_speed)
            logger.info("scene command: %s", cmd)

    def _move_head(self, dt: float) -> None:
        """One step of the head: the scripted motion playing, or towards the commanded pose at its speed."""
        if self.motion is not None:
            target = self.motion.target(self.world.time - self.motion_start)
            neck = self.cfg.scene.neck
            self.head_offset = self.head_target = np.clip(target.offset, -neck.range, neck.range)
            self.yaw = self.yaw_target = float(np.clip(target.yaw, -neck.yaw_range, neck.yaw_range))
            self.world.set_head_offset(self.head_offset)
            self.world.set_head_yaw(self.yaw)
            self.world.set_head_pitch(float(np.clip(target.pitch, -neck.pitch_range, neck.pitch_range)))
            return
        turn = self.yaw_target - self.yaw
        if turn != 0.0:
            self.yaw += float(np.clip(turn, -self.yaw_speed * dt, self.yaw_speed * dt))
            self.world.set_head_yaw(self.yaw)
        delta = self.head_target - self.head_offset
        dist = float(np.linalg.norm(delta))
        if dist > 0:
            step = min(dist, self.head_speed * dt)
            self.head_offset = self.head_offset + delta * (step / dist)
            self.world.set_head_offset(self.head_offset)

    def _play(self, motion: HeadMotion) -> None:
        self.motion, self.motion_start = motion, self.world.time
        logger.info(
            "head motion %s (seed %d) from sim time %.3f s: %s",
            motion.profile,
            motion.seed,
            self.motion_start,
            ", ".join(f"{k} {v:.4g}" for k, v in motion.params),
        )

    def _stop_motion(self) -> None:
        """A commanded head pose replaces a playing motion, from where the head is driven now."""
        if self.motion is not None:
            self.motion = None
            self.world.set_head_pitch(0.0)

    def _on_lockstep_ack(self, sample: zenoh.Sample) -> None:
        ack, why = read_ack(sample)
        if ack is None:
            self.rejects.report(str(sample.key_expr), why, len(sample.payload.to_bytes()))
            return
        self.lockstep_q.put((ack.consumer, (ack.stamp_ns, sent_counts(ack))))

    def _on_lockstep_consumer(self, sample: zenoh.Sample) -> None:
        self.lockstep_q.put(("", track_token(self.consumers, sample)))

    def _take_lockstep(self, timeout: float | None) -> bool:
        """Feed what arrived to the barrier, waiting up to ``timeout`` s for a first item; whether any came."""
        try:
            item = self.lockstep_q.get(timeout=timeout) if timeout else self.lockstep_q.get_nowait()
        except queue.Empty:
            return False
        while True:
            name, value = item
            if isinstance(value, frozenset):
                if value != self.barrier.registered:
                    logger.info("lockstep consumers: %s", ", ".join(sorted(value)) or "none")
                self.barrier.register(value)
            elif value is None:
                self.barrier.arrived(name)
            else:
                self.barrier.ack(name, *value)
            try:
                item = self.lockstep_q.get_nowait()
            except queue.Empty:
                return True

    def _await_start(self, stop: threading.Event) -> None:
        """Lockstep: wait for the consumers told to expect (``--lockstep-wait``) before the first step."""
        want = set(self.opts.lockstep_wait)
        deadline = time.monotonic() + self.cfg.sim.lockstep.start_timeout_s
        while not stop.is_set() and not want <= self.barrier.registered:
            if time.monotonic() > deadline:
                logger.warning(
                    "lockstep: %s not registered after %.0f s of wall time: starting without waiting for them",
                    ", ".join(sorted(want - self.barrier.registered)),
                    self.cfg.sim.lockstep.start_timeout_s,
                )
                return
            self._take_lockstep(0.1)
        logger.info("lockstep: starting with %s", ", ".join(sorted(self.barrier.registered)) or "no consumer")

    def _await_consumers(self, stop: threading.Event) -> None:
        """Lockstep, at a grid time: wait until every registered consumer has acknowledged it.

        One that takes longer than ``timeout_s`` of wall time holds the arm (the safety monitor through
        the gate, as a lost heartbeat); the sim goes on waiting, held.
        """
        t = self.world.stamp_ns
        timeout = self.cfg.sim.lockstep.timeout_s
        since = time.monotonic()
        held = False
        self._take_lockstep(None)
        while (missing := self.barrier.missing(t)) and not stop.is_set():
            waited = time.monotonic() - since
            if waited > timeout and not held:
                held = True
                names = ", ".join(missing)
                logger.warning(
                    "lockstep: %s silent for %.1f s of wall time at sim time %.3f s: holding", names, waited, t * 1e-9
                )
                if "safety" in missing:
                    self._gate_event(watchdog.Tick(waited))
                reason = f"lockstep: {names} did not judge sim time {t * 1e-9:.3f} s within {timeout:g} s: holding"
                self._hold(reason, by="lockstep")
            self._take_lockstep(0.05)

    def _on_safety_alive(self, sample: zenoh.Sample) -> None:
        alive = track_token(self.alive_tokens, sample)
        self.heartbeats.put((time.monotonic(), watchdog.Alive(alive), None))

    def _on_safety_status(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        st = self.rejects.decoded(SafetyStatus, payload, str(sample.key_expr), "malformed safety status ignored")
        if st is None:  # not a heartbeat: the watchdog will notice the silence; the sender is told why
            self._arrived(self.keys.safety_status)
            return
        age = self.world.stamp_ns - st.stamp_ns if st.stamp_ns > 0 else None  # the world's clock, read as it runs
        self.heartbeats.put((time.monotonic(), watchdog.Heartbeat(st.state, st.instance, st.resets, st.reason), age))
        self._arrived(self.keys.safety_status)

    def _handle_safety(self) -> None:
        """Feed liveliness changes, heartbeats and the heartbeats' age to the gate; hold when it says so.

        The age is wall time, or in lockstep sim time (the sim waits for the monitor at every grid time).
        """
        lockstep = self.opts.lockstep
        while True:
            try:
                wall, event, verdict_age = self.heartbeats.get_nowait()
            except queue.Empty:
                break
            self._gate_event(event)
            if isinstance(event, watchdog.Heartbeat) and event.instance == self.gate.trusted:
                self.last_heartbeat, self.safety_reason = (self.world.time if lockstep else wall), event.reason
                if verdict_age is not None:
                    old = self.verdict_age_ns
                    self.verdict_age_ns = verdict_age if old is None else max(old, verdict_age)
            elif isinstance(event, watchdog.Alive) and self.gate.trusted is None:
                self.last_heartbeat = None  # nobody followed: the age of a stranger's heartbeats means nothing
        now = self.world.time if lockstep else time.monotonic()
        age = None if self.last_heartbeat is None else now - self.last_heartbeat
        self._gate_event(watchdog.Tick(age))

    def _gate_event(self, event: watchdog.GateEvent) -> None:
        before = self.gate
        self.gate, commands = watchdog.step(self.gate, event, timeout_s=self.cfg.sim.safety_timeout_s)
        if self.gate.state is not before.state or self.gate.trusted != before.trusted:
            logger.info(
                "safety gate %s -> %s (following %s)", before.state.value, self.gate.state.value, self.gate.trusted
            )
        for cmd in commands:
            logger.warning("%s", cmd.reason)
            self._hold(cmd.reason, by="watchdog")

    def _hold(self, reason: str, *, by: str) -> None:
        """Hold the arm where it is now, as trajectory ``by`` (who held it), and say so on sim/status."""
        self.executor.hold(self.world.time, self.world.q(), reason=reason)
        self.executor.trajectory_id, self.executor.phase, self.executor.waypoint = by, "hold", ""
        self._publish_status()

    # -- loop thread

    def _handle_inbox(self) -> None:
        while True:
            try:
                key, payload, from_monitor = self.inbox.get_nowait()
            except queue.Empty:
                return
            w, ex = self.world, self.executor
            t = w.time
            try:
                traj = JointTrajectory.decode(payload)
            except (DecodeError, ValidationError) as exc:
                reason = f"malformed trajectory rejected: {exc}"
                ex.reject(t, w.q(), reason)
                self.rejects.report(key, reason, len(payload))
                self._publish_status()
                continue
            if not is_hold(traj, w.q(), self.limits.start_tolerance) and not watchdog.accepts(
                self.gate.state, from_monitor=from_monitor
            ):
                reason = f"refused by the safety gate ({self.gate.state.value}): " + watchdog.refusal(
                    self.gate.state, self.safety_reason
                )
                ex.reject(t, w.q(), reason, traj.id)
                self.rejects.report(
                    key, f"trajectory {traj.id!r} from {traj.source!r} rejected: {reason}", len(payload)
                )
                self._publish_status()
                continue
            outcome = ex.command(traj, t, w.q(), w.qd())
            if outcome.accepted:
                logger.info(
                    "trajectory %s from %s (%s, %d points, %.2f s) %s",
                    traj.id,
                    traj.source,
                    traj.phase,
                    len(traj.points),
                    ex.plan.duration if ex.queued is None else ex.queued[1].duration,
                    outcome.reason or outcome.state.value,
                )
            else:
                self.rejects.report(
                    key, f"trajectory {traj.id!r} from {traj.source!r} rejected: {outcome.reason}", len(payload)
                )
            self._publish_status()

    def _publish_state(self, *, truth: bool = True) -> None:
        """robot/joint_states; with ``truth``, sim/truth/contacts and sim/truth/head of the same step too."""
        w = self.world
        stamp = w.stamp_ns
        q, qd, tau = w.measured()
        js = JointState(
            stamp_ns=stamp,
            seq=self.seq,
            name=JOINT_NAMES,
            position=tuple(q),
            velocity=tuple(qd),
            effort=tuple(tau),
        )
        self.pub_js.put(js.encode())
        self.seq += 1
        if not truth:
            return
        head = head_truth(w)
        c = w.contacts()
        contacts = Contacts(
            stamp_ns=stamp,
            seq=js.seq,  # the joint state of the same step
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
        )
        self.pub_contacts.put(contacts.encode())
        self.pub_head.put(head.encode())

    def _publish_status(self) -> None:
        ex, w = self.executor, self.world
        status = SimStatus(
            stamp_ns=w.stamp_ns,
            real_time_factor=self.rtf,
            speed=self.opts.speed,
            state=ex.state.value,
            trajectory_id=ex.trajectory_id,
            phase=ex.phase if ex.state is ExecState.EXECUTING or ex.phase == "hold" else "none",
            waypoint=ex.waypoint,
            progress=ex.progress(w.time),
            reason=ex.reason,
            started_ns=round(ex.t_start * 1e9),
            verdict_age_ms=None if self.verdict_age_ns is None else max(0.0, self.verdict_age_ns / 1e6),
        )
        self.verdict_age_ns = None
        self.pub_status.put(status.encode())
        self._last_status = (ex.state.value, ex.trajectory_id)

    def run(self, stop: threading.Event) -> None:
        w, ex = self.world, self.executor
        dt = self.cfg.sim.timestep
        viewer = self._open_viewer() if self.opts.viewer else None
        wall0 = time.perf_counter()
        sim0 = w.time
        rtf_wall, rtf_sim = wall0, sim0
        last_view = wall0
        lockstep = self.opts.lockstep
        if lockstep:
            self._await_start(stop)
            wall0 = rtf_wall = time.perf_counter()
        logger.info(
            "sim running: %.0f Hz physics, joint_states at %.0f Hz, speed %s",
            1 / dt,
            1 / (dt * self.publish_every),
            f"lockstep ({self.period_ns / 1e6:g} ms grid)" if lockstep else (self.opts.speed or "max"),
        )
        self._publish_state()
        self._publish_status()
        while not stop.is_set():
            if lockstep:
                # Commands are taken only at grid times, once every consumer has judged the state of that time
                # (and sent what it had to say about it first): each takes effect at the same sim time every run.
                if on_grid(w.stamp_ns, self.period_ns):
                    self._await_consumers(stop)
                    self._handle_safety()
                    self._take_scene_commands()
                    self._handle_inbox()
                self._move_head(dt)
            else:
                self._handle_safety()
                self._handle_scene(dt)
                self._handle_inbox()
            q, qd, qdd = ex.reference(w.time + dt)  # the state after this step is at t + dt
            w.step(q, qd, qdd)
            if w.steps % self.publish_every == 0:
                self._publish_state(truth=w.steps % self.truth_every == 0)
            if w.steps % self.status_every == 0 or (ex.state.value, ex.trajectory_id) != self._last_status:
                self._publish_status()
            now = time.perf_counter()
            if now - rtf_wall >= 1.0:
                self.rtf = (w.time - rtf_sim) / (now - rtf_wall)
                rtf_wall, rtf_sim = now, w.time
            if viewer is not None and now - last_view > 1 / 60:
                if not viewer.is_running():
                    logger.info("viewer closed")
                    break
                viewer.sync()
                last_view = now
            if self.opts.duration and w.time >= self.opts.duration:
                logger.info("reached --duration %.1f s of sim time", self.opts.duration)
                break
            if self.opts.speed > 0 and not lockstep:
                ahead = (w.time - sim0) / self.opts.speed - (time.perf_counter() - wall0)
                if ahead > 0.001:
                    stop.wait(ahead)
        if viewer is not None:
            viewer.close()

    def _open_viewer(self):  # type: ignore[no-untyped-def]
        import os

        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            logger.warning("--viewer: no display here (DISPLAY unset); running headless")
            return None
        import mujoco.viewer

        return mujoco.viewer.launch_passive(self.world.model, self.world.data)

    def close(self) -> None:
        for sub in self.lockstep_subs:
            sub.undeclare()
        self.sub_traj.undeclare()
        self.sub_safety.undeclare()
        self.sub_scene.undeclare()
        self.sub_alive.undeclare()
