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
from common.messages import (
    JOINT_NAMES,
    Contacts,
    ErrorReport,
    JointState,
    JointTrajectory,
    SimStatus,
)
from services.sim.core import ExecState, Executor
from services.sim.physics import SimWorld
from services.sim.trajectory import Limits

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class SimOptions:
    speed: float  # requested real-time factor; 0 = as fast as possible
    viewer: bool = False
    duration: float = 0.0  # s of sim time to run; 0 = until stopped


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
        self.inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        steps_per_s = 1.0 / cfg.sim.timestep
        self.publish_every = max(1, round(steps_per_s / cfg.sim.publish_rate_hz))
        self.status_every = max(1, round(steps_per_s / cfg.sim.status_rate_hz))
        self.seq = 0
        self.rtf = 0.0
        self._last_status: tuple[str, str] = ("", "")

        self.pub_js = session.declare_publisher(keys.joint_states, congestion_control=zenoh.CongestionControl.DROP)
        self.pub_contacts = session.declare_publisher(keys.contacts, congestion_control=zenoh.CongestionControl.DROP)
        self.pub_status = session.declare_publisher(keys.sim_status)
        self.pub_errors = session.declare_publisher(keys.errors("sim"), reliability=zenoh.Reliability.RELIABLE)
        self.sub_traj = session.declare_subscriber(keys.trajectory, self._on_trajectory)

    # -- zenoh callbacks (other threads): enqueue only

    def _on_trajectory(self, sample: zenoh.Sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

    # -- loop thread

    def _handle_inbox(self) -> None:
        while True:
            try:
                key, payload = self.inbox.get_nowait()
            except queue.Empty:
                return
            w, ex = self.world, self.executor
            t = w.time
            try:
                traj = JointTrajectory.decode(payload)
            except (DecodeError, ValidationError) as exc:
                reason = f"malformed trajectory rejected: {exc}"
                ex.reject(t, w.q(), reason)
                self._error(key, reason, len(payload))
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
                    ex.plan.duration,
                    outcome.state.value,
                )
            else:
                self._error(
                    key, f"trajectory {traj.id!r} from {traj.source!r} rejected: {outcome.reason}", len(payload)
                )
            self._publish_status()

    def _error(self, key: str, reason: str, size: int) -> None:
        logger.warning("%s: %s", key, reason)
        report = ErrorReport(stamp_ns=self.world.stamp_ns, service="sim", key=key, reason=reason, received_bytes=size)
        self.pub_errors.put(report.encode())

    def _publish_state(self) -> None:
        w = self.world
        stamp = w.stamp_ns
        js = JointState(
            stamp_ns=stamp,
            seq=self.seq,
            name=JOINT_NAMES,
            position=tuple(w.q()),
            velocity=tuple(w.qd()),
            effort=tuple(w.effort()),
        )
        c = w.contacts()
        contacts = Contacts(
            stamp_ns=stamp,
            seq=self.seq,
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
        )
        self.pub_js.put(js.encode())
        self.pub_contacts.put(contacts.encode())
        self.seq += 1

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
        )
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
        logger.info(
            "sim running: %.0f Hz physics, joint_states at %.0f Hz, speed %s",
            1 / dt,
            1 / (dt * self.publish_every),
            self.opts.speed or "max",
        )
        self._publish_state()
        self._publish_status()
        while not stop.is_set():
            self._handle_inbox()
            q, qd, qdd = ex.reference(w.time + dt)  # the state after this step is at t + dt
            w.step(q, qd, qdd)
            if w.steps % self.publish_every == 0:
                self._publish_state()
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
            if self.opts.speed > 0:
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
        self.sub_traj.undeclare()
