"""``feeding demo``: every service as a child process on localhost, one scripted job, one recording.

Until the planner exists (issue #4) the job is the scripted demonstration in
``[demo]`` of the config: joint-space waypoints the sim moves through, a
trajectory per segment. All traffic is recorded to ``runs/<UTC time>/run.mcap``.
Ctrl-C stops every child cleanly; a child that dies ends the demo with its error.
"""

from __future__ import annotations

import argparse
import logging
import socket
import sys
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import zenoh

from common.config import load_section
from common.errors import ConfigError, FeedingError, ServiceError
from common.keys import Keys
from common.messages import JOINT_NAMES, JointState, JointTrajectory, SimStatus, TrajectoryPoint, decode_any
from common.session import SessionOptions, open_session
from services.launcher.children import Child

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class DemoWaypoint:
    name: str  # waypoint name, shown in progress and sent in the trajectory
    phase: str  # task phase (paper Table 1)
    positions: tuple[float, ...]  # rad, six joints
    duration: float  # s, time to reach it from the previous one


@dataclass(frozen=True, slots=True)
class DemoConfig:
    waypoints: tuple[DemoWaypoint, ...]  # the scripted demonstration, in order
    startup_timeout: float  # s of wall time for every service to come up
    segment_timeout_factor: float  # a segment may take this many times its duration (wall, at --speed 1)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Demo:
    """Runs the services, the scripted job and the recording; always cleans up."""

    def __init__(self, args: argparse.Namespace, stop: threading.Event) -> None:
        self.args = args
        self.stop = stop
        self.cfg = load_section(args.config, "demo", DemoConfig)
        if not self.cfg.waypoints:
            raise ConfigError("[demo] needs at least one waypoint")
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        self.run_dir = Path(args.runs) / stamp
        self.log_dir = self.run_dir / "logs"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.mcap = self.run_dir / "run.mcap"
        self.hub = f"tcp/127.0.0.1:{_free_port()}"
        self.keys = Keys(args.namespace)
        self.children: list[Child] = []
        self.recorder: Child | None = None
        self._lock = threading.Lock()
        self._js: JointState | None = None
        self._status: SimStatus | None = None

    # -- output

    def say(self, text: str) -> None:
        print(text, flush=True)

    # -- services

    def _common(self) -> list[str]:
        out = ["--config", str(self.args.config), "--log-level", self.args.log_level]
        if self.args.namespace:
            out += ["--namespace", self.args.namespace]
        return out

    def start_services(self) -> None:
        common = self._common()
        speed = "max" if self.args.speed == 0 else str(self.args.speed)
        self.children.append(
            Child("sim", "services.sim", [*common, "--listen", self.hub, "--speed", speed], self.log_dir)
        )
        self.recorder = Child(
            "recorder", "services.recorder", [*common, "--connect", self.hub, "--output", str(self.mcap)], self.log_dir
        )
        self.children.append(self.recorder)
        self.children.append(Child("ik", "services.ik", [*common, "--connect", self.hub], self.log_dir))

    def check_children(self) -> None:
        for child in self.children:
            child.check()

    def wait(self, predicate, timeout: float, what: str):  # type: ignore[no-untyped-def]
        """Wait on a condition, watching the children and Ctrl-C."""
        deadline = time.monotonic() + timeout
        while not self.stop.is_set():
            self.check_children()
            value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                raise ServiceError(f"timed out after {timeout:.0f} s waiting for {what}; see logs in {self.log_dir}")
            self.stop.wait(0.02)
        raise KeyboardInterrupt

    def stop_services(self) -> None:
        producers = [c for c in self.children if c is not self.recorder]
        for child in reversed(producers):
            child.stop()
        if self.recorder is not None:
            self.recorder.stop(timeout=10.0)

    # -- bus

    def _on_js(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode_any(sample.payload.to_bytes())
        except FeedingError:
            return
        with self._lock:
            if isinstance(msg, JointState):
                self._js = msg
            elif isinstance(msg, SimStatus):
                self._status = msg

    def joint_state(self) -> JointState | None:
        with self._lock:
            return self._js

    def status(self) -> SimStatus | None:
        with self._lock:
            return self._status

    # -- the job

    def run(self) -> int:
        self.say(f"feeding demo: run directory {self.run_dir}")
        self.start_services()
        session = open_session(SessionOptions(connect=(self.hub,), listen=("tcp/127.0.0.1:0",)))
        subs = [
            session.declare_subscriber(self.keys.joint_states, self._on_js),
            session.declare_subscriber(self.keys.sim_status, self._on_js),
        ]
        try:
            self.wait(lambda: self.joint_state() is not None, self.cfg.startup_timeout, "the sim's joint states")
            self.wait(self.mcap.exists, self.cfg.startup_timeout, "the recorder to open its file")
            self.wait(lambda: self._ik_ready(session), self.cfg.startup_timeout, "the IK service")
            self.say(f"services up: {', '.join(c.name for c in self.children)} (Zenoh peers on {self.hub})")
            self.run_script(session)
            self.say("demo finished: the arm is back home")
        finally:
            for s in subs:
                s.undeclare()
            session.close()
            self.stop_services()
        self.say(f"recording: {self.mcap}")
        self.say(f"  {self._describe_recording()}")
        self.say(f"logs: {self.log_dir}")
        return 0

    def _describe_recording(self) -> str:
        from services.recorder.files import recording_info

        try:
            info = recording_info(self.mcap)
        except FeedingError as exc:
            return f"(could not read its summary: {exc})"
        return (
            f"{info.message_count} messages on {len(info.raw_topics)} keys (each with its JSON copy), "
            f"{info.duration_ns / 1e9:.1f} s, {self.mcap.stat().st_size / 1e6:.2f} MB"
        )

    def _ik_ready(self, session: zenoh.Session) -> bool:
        """The IK queryable answers (any reply, even an error, means it is serving)."""
        replies = session.get(self.keys.ik_fk, payload=b"ping", timeout=0.5)
        return any(True for _ in replies)

    def run_script(self, session: zenoh.Session) -> None:
        pub = session.declare_publisher(
            self.keys.trajectory,
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
        )
        n = len(self.cfg.waypoints)
        speed = self.args.speed or 50.0  # 'max': allow for a fast machine, but still time out
        for i, wp in enumerate(self.cfg.waypoints, 1):
            tid = f"demo-{i}-{wp.name}"
            traj = JointTrajectory(
                id=tid,
                source="demo",
                phase=wp.phase,
                waypoint=wp.name,
                joint_names=JOINT_NAMES,
                points=(TrajectoryPoint(positions=wp.positions, time_from_start=wp.duration),),
            )
            pub.put(traj.encode())
            print(f"[{i}/{n}] {wp.phase:<9} -> {wp.name:<12} ({wp.duration:4.1f} s) ", end="", flush=True)
            shown = -1

            def done(tid: str = tid) -> bool:
                st = self.status()
                if st is None or st.trajectory_id != tid:
                    return False
                if st.state in ("rejected", "holding"):
                    raise ServiceError(f"the sim stopped segment {tid}: {st.state}: {st.reason}")
                return st.state == "idle"

            deadline = time.monotonic() + wp.duration / speed * self.cfg.segment_timeout_factor + 5
            while True:
                self.check_children()
                if self.stop.is_set():
                    raise KeyboardInterrupt
                if done():
                    break
                st = self.status()
                if st is not None and st.trajectory_id == tid and st.state == "executing":
                    quarter = int(st.progress * 4)
                    if quarter > shown:
                        print(f"{quarter * 25}% ", end="", flush=True)
                        shown = quarter
                if time.monotonic() > deadline:
                    raise ServiceError(f"segment {tid} did not finish in time; see {self.log_dir}/sim.log")
                self.stop.wait(0.05)
            js = self.joint_state()
            err = float(np.abs(np.array(js.position) - np.array(wp.positions)).max()) if js else float("nan")
            self.say(f"done, joint error {err * 1e3:.2f} mrad")
        pub.undeclare()


def run_demo(args: argparse.Namespace, stop: threading.Event) -> int:
    demo = Demo(args, stop)
    try:
        return demo.run()
    except KeyboardInterrupt:
        demo.say("interrupted: stopping every service")
        demo.stop_services()
        return 130
    except FeedingError as exc:
        print(f"demo failed: {exc}", file=sys.stderr, flush=True)
        demo.stop_services()
        return 1
