"""``feeding demo``: every service as a child process on localhost, one feeding cycle, one recording.

The sim, the recorder, the IK service and the planner (``--auto --cycles 1``)
run as children; the planner drives the paper's eight-waypoint cycle (PTP
transport, LIN feeding) and the demo follows it on ``planner/status``, printing
a line per waypoint reached (its error on the actual pose, from
``robot/joint_states`` by FK) and a one-screen summary at the end. All traffic
is recorded to ``runs/<UTC time>/run.mcap``. Ctrl-C stops every child cleanly;
a child that dies ends the demo with its error.

By default the demo runs the secure deployment, generated into the run directory
(services.launcher.secure): a ``feeding router`` and every service as its client, with TLS client
certificates, one user/password per service, and the router's access control, so that only the
planner moves the arm and only the safety service speaks for safety; the demo itself watches with
the read-only observer credential. ``--insecure`` runs the open bus instead (Zenoh peers, or with
``--router`` an open router), on which any process that can reach it can move the arm: the demo
says so at start, in ``logs/demo.log`` and (``--app``) on the app's page.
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

from common.config import load_config, load_section
from common.errors import FeedingError, ServiceError
from common.keys import Keys
from common.messages import Contacts, JointState, PersonPercept, PlannerStatus, SafetyStatus, decode_any
from common.model import RobotModel, build_robot_model
from common.session import SessionOptions, ik_answers, open_session
from services.launcher.children import Child
from services.launcher.policy import OBSERVER, OPERATOR
from services.launcher.secure import Deployment, SecureSpec, generate
from services.planner.path import tilt
from services.planner.task import PlannerConfig, load_planner_config
from services.report.paper import paper_threshold, paper_value

logger = logging.getLogger(__name__)

OPEN_BUS_WARNING = (
    "WARNING: --insecure: the open bus on {hub}, without credentials or access control: any process that can "
    "reach the bus can read every key and move the arm. Leave --insecure out for the secure deployment."
)
"""What the demo says at start on the open bus (``hub``: its endpoint), on stdout and in logs/demo.log."""


@dataclass(frozen=True, slots=True)
class DemoConfig:
    startup_timeout: float  # s of wall time for every service to come up


def _accepts(port: int) -> bool:
    """Something listens on loopback ``port``."""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class CycleWatch:
    """What the demo learns from the bus about the cycle: waypoints reached, peaks, tilt, contacts (thread-safe)."""

    def __init__(self, robot: RobotModel, planner: PlannerConfig) -> None:
        self.robot = robot
        self.planner = planner
        self._data = robot.new_data()
        self._lock = threading.Lock()
        self.js: JointState | None = None
        self.status: PlannerStatus | None = None
        self.first_running_ns: int | None = None
        self.peak_velocity = 0.0  # rad/s, any joint, whole cycle
        self.max_lin_tilt = 0.0  # rad, spoon tilt during the feeding segment (the task's LIN waypoints)
        self.max_contact = 0.0  # N, robot-scene contact force
        self.contact_samples = 0  # sim/truth/contacts messages with a contact
        self.percepts = 0  # perception/person frames seen
        self.statuses = 0
        self.safety: SafetyStatus | None = None  # latest verdict of the safety service
        self.safety_trips = 0  # transitions into tripped
        self.reached: list[tuple[int, float, float]] = []  # waypoint index, position m, orientation rad

    def on_sample(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode_any(sample.payload.to_bytes())
        except FeedingError:
            return
        with self._lock:
            if isinstance(msg, JointState):
                self.js = msg
                if self.status is not None and self.status.state == "running":
                    self.peak_velocity = max(self.peak_velocity, max(abs(v) for v in msg.velocity))
                    if self.planner.waypoints[self.status.index].mode == "lin":  # the feeding segment
                        pose = self.robot.frame_pose(self._data, np.array(msg.position))
                        self.max_lin_tilt = max(self.max_lin_tilt, tilt(pose.rotation))
            elif isinstance(msg, PlannerStatus):
                self.status = msg
                self.statuses += 1
                if msg.cycle >= 1 and msg.reached > len(self.reached):
                    # Every reach is published at once, with that waypoint's error on the actual pose.
                    self.reached.append((msg.reached - 1, msg.reached_position_error, msg.reached_orientation_error))
                if msg.state == "running" and self.first_running_ns is None:
                    self.first_running_ns = msg.stamp_ns
            elif isinstance(msg, SafetyStatus):
                if msg.state == "tripped" and (self.safety is None or self.safety.state != "tripped"):
                    self.safety_trips += 1
                self.safety = msg
            elif isinstance(msg, PersonPercept):
                self.percepts += 1
            elif isinstance(msg, Contacts):
                self.max_contact = max(self.max_contact, msg.max_n)
                self.contact_samples += msg.count > 0

    def percept_count(self) -> int:
        with self._lock:
            return self.percepts

    def safety_state(self) -> str:
        with self._lock:
            return self.safety.state if self.safety is not None else ""

    def snapshot(self) -> tuple[PlannerStatus | None, JointState | None]:
        with self._lock:
            return self.status, self.js

    def reached_since(self, n: int) -> list[tuple[int, float, float]]:
        """Waypoints reached after the first ``n``: (index, position error m, orientation error rad)."""
        with self._lock:
            return list(self.reached[n:])


class Demo:
    """Runs the services and one planner cycle, follows it, records it; always cleans up."""

    def __init__(
        self, args: argparse.Namespace, stop: threading.Event, *, run_dir: Path | None = None, report: bool = True
    ) -> None:
        """``run_dir``: where the recording and logs go (default: ``args.runs``/<UTC time>); ``report``: write
        the report at the end (``feeding replicate`` writes its own, even after an aborted cycle)."""
        self.t_launch = time.monotonic()  # wall clock of the start-up figure (launch to services up)
        self.args = args
        self.stop = stop
        self.write_report = report
        self.cfg = load_section(args.config, "demo", DemoConfig)
        self.planner_cfg = load_planner_config(args.config, strategy=args.strategy)
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        self.run_dir = run_dir or Path(args.runs) / stamp
        self.log_dir = self.run_dir / "logs"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.mcap = self.run_dir / "run.mcap"
        self.keys = Keys(args.namespace)
        self.secure: Deployment | None = None
        self.insecure = bool(getattr(args, "insecure", False))  # the open bus, only when asked for by name
        if not self.insecure:
            # Fresh secrets for every run, in the run directory (0700): nothing outlives the run's own files.
            spec = SecureSpec(namespace=args.namespace, host="localhost", bind="127.0.0.1", port=_free_port())
            self.secure = generate(self.run_dir / "secure", spec)
            self.hub = spec.connect
        else:
            self.hub = f"tcp/127.0.0.1:{_free_port()}"
        self.routed = self.secure is not None or bool(args.router)  # every service a client of a router, no peers
        self.children: list[Child] = []
        self.recorder: Child | None = None
        self.feeding = load_config(args.config)
        self.watch = CycleWatch(build_robot_model(self.feeding), self.planner_cfg)
        self.results: list[tuple[str, float, float]] = []  # waypoint, position error m, orientation error rad
        self.done_ns = 0  # sim time the planner reported done
        self.app_port: int | None = getattr(args, "app", None)  # --app: the feeding app instead of one cycle
        self.transcript = self.log_dir / "demo.log"  # what the demo says, stamped: the run's own log of it
        self.t_up: float | None = None  # wall clock when every service was up
        self.t_running: float | None = None  # wall clock when the demo first saw the planner running
        self.t_done: float | None = None  # wall clock when it saw the planner done

    # -- output

    def say(self, text: str) -> None:
        print(text, flush=True)
        stamp = datetime.now(UTC).isoformat(timespec="milliseconds")
        with self.transcript.open("a", encoding="utf-8") as f:
            f.writelines(f"{stamp} {line}\n" for line in text.splitlines() or [""])

    # -- services

    def _common(self, service: str) -> list[str]:
        """The options every service gets: config, logging, namespace, and how it reaches the others."""
        out = ["--config", str(self.args.config), "--log-level", self.args.log_level]
        if self.args.namespace:
            out += ["--namespace", self.args.namespace]
        return out + self._link(service)

    def _link(self, service: str) -> list[str]:
        if self.secure is not None:
            # Its own credential; the file names the router and says client (no listener, no peer links).
            return ["--zenoh-config", str(self.secure.client_config(service))]
        if self.routed:
            return ["--mode", "client", "--connect", self.hub]  # every service talks through the router only
        return ["--listen", self.hub] if service == "sim" else ["--connect", self.hub]

    @property
    def lockstep(self) -> bool:
        return bool(getattr(self.args, "lockstep", False))

    def _lockstep_flag(self) -> list[str]:
        return ["--lockstep"] if self.lockstep else []

    @property
    def rigid_spoon(self) -> bool:
        return bool(getattr(self.args, "rigid_spoon", False) or getattr(self.args, "paper", False))

    def _spoon_flag(self) -> list[str]:
        """The sim and the monitor agree on the holder: the monitor faults on a holder it expects and never hears."""
        return ["--rigid-spoon"] if self.rigid_spoon else []

    def start_router(self) -> None:
        if self.secure is not None:
            args = ["router", "--zenoh-config", str(self.secure.router_config)]
        else:
            args = ["router", "--listen", self.hub]
        if self.args.speed > 0 and not self.lockstep:
            # Every joint state reaches the safety monitor through the router: at normal priority on a busy
            # machine it delayed them past the monitor's 100 ms staleness limit, so it runs as the sim does.
            args += ["--realtime-priority", str(self.feeding.sim.realtime_priority)]
        self.children.append(Child("router", "services.launcher", args, self.log_dir))

    def start_services(self) -> None:
        speed = "max" if self.args.speed == 0 else str(self.args.speed)
        if self.routed:
            self.start_router()
            # A client that finds no router at start exits (Zenoh's client connect timeout is 0): on a busy
            # machine the router's start-up took longer than the next child's, and that child died.
            port = int(self.hub.rsplit(":", 1)[1])
            self.wait(lambda: _accepts(port), self.cfg.startup_timeout, "the router to listen")
        sim_args = [*self._common("sim"), "--speed", speed]
        if self.lockstep:
            # The sim's first step waits for every consumer started here, so each run starts the same.
            wait = ["perception", "recorder", "planner"] + ([] if self.args.no_safety else ["safety"])
            sim_args += ["--lockstep", "--lockstep-wait", ",".join(wait)]
        if self.args.no_safety:
            sim_args.append("--no-require-safety")  # a bare sim: the gate arms only if a monitor appears
        if getattr(self.args, "head_motion", None):
            sim_args += ["--head-motion", self.args.head_motion, "--head-seed", str(self.args.head_seed)]
        sim_args += self._spoon_flag()
        self.children.append(Child("sim", "services.sim", sim_args, self.log_dir))
        self.recorder = Child(
            "recorder",
            "services.recorder",
            [*self._common("recorder"), "--output", str(self.mcap), *self._lockstep_flag()],
            self.log_dir,
        )
        self.children.append(self.recorder)
        self.children.append(Child("ik", "services.ik", self._common("ik"), self.log_dir))
        # The camera pipeline's stand-in, on the sim's side of the line: the safety service sees the person through it.
        self.children.append(
            Child(
                "perception", "services.perception", [*self._common("perception"), *self._lockstep_flag()], self.log_dir
            )
        )

    def start_safety(self) -> None:
        args = [*self._common("safety"), *self._lockstep_flag(), *self._spoon_flag()]
        if self.args.paper_safety or getattr(self.args, "paper", False):
            args.append("--paper")  # the paper's monitor exactly (§2.5)
        self.children.append(Child("safety", "services.safety", args, self.log_dir))

    def start_planner(self) -> None:
        auto = [] if self.app_port is not None else ["--auto"]  # with the app, the person starts each bite
        args = [*self._common("planner"), *auto, "--cycles", "1", "--strategy", self.args.strategy]
        args += self._lockstep_flag()
        if self.args.fixed_duration is not None:
            args += ["--fixed-duration", f"{self.args.fixed_duration:g}"]  # the paper's 8-10 s segments (§3.1)
        if self.args.no_safety:
            args.append("--no-require-safety")  # said out loud at start-up
        self.children.append(Child("planner", "services.planner", args, self.log_dir))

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

    # -- the job

    def run(self) -> int:
        self.say(f"feeding demo: run directory {self.run_dir}")
        if self.insecure:
            self.say(OPEN_BUS_WARNING.format(hub=self.hub))
        self.start_services()
        if self.secure is not None:
            session = open_session(SessionOptions(mode="", zenoh_config=self.secure.client_config(OBSERVER)))
        elif self.routed:
            session = open_session(SessionOptions(mode="client", connect=(self.hub,)))
        else:
            session = open_session(SessionOptions(connect=(self.hub,), listen=("tcp/127.0.0.1:0",)))
        keys = self.keys
        subs = [
            session.declare_subscriber(k, self.watch.on_sample)
            for k in (keys.joint_states, keys.planner_status, keys.truth_contacts, keys.safety_status, keys.person)
        ]
        try:
            timeout = self.cfg.startup_timeout
            if self.lockstep:
                # The sim takes its first step once every consumer is there: start them all now. Nothing is
                # timed on the wall in lockstep, so no start-up can starve another past a deadline.
                self.start_planner()
                if not self.args.no_safety:
                    self.start_safety()
            self.wait(lambda: self.watch.snapshot()[1] is not None, timeout, "the sim's joint states")
            self.wait(lambda: self.watch.percept_count() > 0, timeout, "the perception stand-in's first frame")
            self.wait(self.mcap.exists, timeout, "the recorder to open its file")
            self.wait(lambda: self._ik_ready(session), timeout, "the IK service")
            if self.args.no_safety:
                self.say("WARNING: --no-safety: no safety monitor runs; nothing will stop the arm on a contact")
            # The planner before the monitor: its start-up (imports, the scene's collision model) is
            # seconds of CPU, and on a small machine it starved a running monitor past its 100 ms
            # staleness limit. It waits (--auto, require_safety) for the monitor's ok to start.
            if not self.lockstep:
                self.start_planner()
            self.wait(lambda: self.watch.snapshot()[0] is not None, timeout, "the planner's status")
            if not self.args.no_safety:
                if not self.lockstep:
                    self.start_safety()
                self.wait(lambda: self.watch.safety_state() == "ok", timeout, "the safety monitor's ok")
            how = "clients of the router on" if self.routed else "Zenoh peers on"
            self.t_up = time.monotonic()
            self.say(
                f"services up: {', '.join(c.name for c in self.children)} ({how} {self.hub}) "
                f"in {self.t_up - self.t_launch:.1f} s"
            )
            if self.rigid_spoon:
                self.say(
                    "WARNING: --rigid-spoon: the paper's rigid spoon, no force-limited holder: a person who moves "
                    "into the spoon meets the arm's whole reflected mass (a cough at the lips: 140 N and more)"
                )
            else:
                c = self.feeding.tool.compliance
                self.say(
                    f"spoon holder: force-limited (slides back past {c.preload_n:g} N, lets go at {c.release_n:g} N "
                    f"along, {c.lateral_release_n:g} N across; robot/holder)"
                )
            if self.secure is not None:
                auth = "a TLS client certificate and a password" if self.secure.spec.tls else "a password"
                self.say(
                    f"secure: each service has its own credential ({auth}) and the router's access control "
                    f"decides what it may put, serve and ask; credentials in {self.secure.root}"
                )
            if self.app_port is None:
                self.follow_cycle()
            else:
                self.serve_app()
        finally:
            for s in subs:
                s.undeclare()
            session.close()
            self.stop_services()
        self.summary()
        if self.write_report:
            self.report()
        return 0

    def report(self) -> None:
        """The dashboard and metrics table next to the recording (feeding report), trip moments drawn."""
        from services.report import metrics_markdown, write_report

        try:
            out, rep = write_report(self.mcap, config=self.args.config, render_trips=True)
        except (FeedingError, OSError, ValueError) as exc:
            self.say(f"report: could not be written: {exc}")
            return
        self.say("")
        self.say(metrics_markdown(rep, self.mcap).rstrip())
        self.say(f"report: {out / 'dashboard.png'}, {out / 'metrics.md'}")

    def _ik_ready(self, session: zenoh.Session) -> bool:
        """The IK queryable answers a real FK request."""
        return ik_answers(session, self.keys.ik_fk, 0.5)

    def serve_app(self) -> None:
        """--app: the feeding app beside the stack, until Ctrl-C (then the report is written as after a cycle)."""
        args = [*self._common("app"), "--port", str(self.app_port)]
        if self.secure is not None:
            args += ["--operator-link", str(self.secure.operator_link)]
        else:
            args.append("--insecure")  # the page says that anyone on the bus can move the arm
        self.children.append(Child("app", "services.app", args, self.log_dir))
        self.say(f"feeding app: open http://127.0.0.1:{self.app_port}/ in a browser; Ctrl-C stops everything")
        if self.secure is not None:
            where = self.secure.client_config(OPERATOR)
            self.say(
                f"a reset from the page asks for the operator's password: transport.auth.usrpwd.password in {where}"
            )
        while not self.stop.is_set():
            self.check_children()
            self.stop.wait(0.2)

    def follow_cycle(self) -> None:
        """Print a line per waypoint reached, until the planner is done; raise if it aborts or goes silent."""
        n = len(self.planner_cfg.waypoints)
        printed = 0
        last_count, last_wall = -1, time.monotonic()
        while True:
            self.check_children()
            if self.stop.is_set():
                raise KeyboardInterrupt
            st, js = self.watch.snapshot()
            if st is not None and st.state == "running" and self.t_running is None:
                self.t_running = time.monotonic()
            if self.watch.statuses != last_count:
                last_count, last_wall = self.watch.statuses, time.monotonic()
            elif time.monotonic() - last_wall > self.cfg.startup_timeout:
                raise ServiceError(f"no planner/status for {self.cfg.startup_timeout:.0f} s; see {self.log_dir}")
            if st is not None and st.cycle >= 1:
                for index, perr, rerr in self.watch.reached_since(printed):
                    w = self.planner_cfg.waypoints[index]
                    self.results.append((w.name, perr, rerr))
                    printed += 1
                    self.say(
                        f"[{printed}/{n}] {w.phase:<9} -> {w.name:<12} ({self.planner_cfg.mode_of(index)}) reached, "
                        f"error {perr * 1e3:.2f} mm {np.degrees(rerr):.2f}°"
                    )
                if st.state == "done":
                    self.done_ns = st.stamp_ns
                    self.t_done = time.monotonic()
                    self.say("demo finished: the arm is back home")
                    return
                if st.state in ("aborted", "fault"):
                    what = "aborted the cycle" if st.state == "aborted" else "faulted"
                    raise ServiceError(f"the planner {what}: {st.reason}; see {self.log_dir}/planner.log")
            self.stop.wait(0.02)

    def summary(self) -> None:
        w = self.watch
        if not self.done_ns:
            self.say(f"summary: no cycle completed; waypoints reached {len(self.results)}")
            self.say(f"recording: {self.mcap}")
            self.say(f"logs: {self.log_dir}")
            return
        start = w.first_running_ns or 0
        worst_p = max((r[1] for r in self.results), default=float("nan"))
        worst_r = max((r[2] for r in self.results), default=float("nan"))
        self.say("summary")
        self.say(
            f"  waypoints reached {len(self.results)}/{len(self.planner_cfg.waypoints)}: "
            + ", ".join(f"{name} {p * 1e3:.2f} mm" for name, p, _ in self.results)
        )
        self.say(f"  worst waypoint error     {worst_p * 1e3:.2f} mm, {np.degrees(worst_r):.2f}° (actual pose, by FK)")
        cycle = (self.done_ns - start) / 1e9
        self.say(f"  cycle time               {cycle:.2f} s of sim time (paper: {paper_value('total_time_s')})")
        if self.t_up is not None and self.t_running is not None and self.t_done is not None:
            self.say(
                f"  wall time                start-up {self.t_up - self.t_launch:.1f} s (launch to services up), "
                f"cycle {self.t_done - self.t_running:.1f} s (planner running to done), {self.bus_words()}"
            )
        self.say(
            f"  peak joint velocity      {w.peak_velocity:.3f} rad/s "
            f"(paper: {paper_value('peak_joint_velocity')}, bound < {paper_threshold('peak_joint_velocity'):g} rad/s)"
        )
        tilt_deg, paper_tilt = np.degrees(w.max_lin_tilt), paper_value("feeding_orientation_deviation")
        self.say(f"  feeding spoon tilt (max) {tilt_deg:.3f}° from level (paper: {paper_tilt})")
        self.say(f"  contacts                 {w.contact_samples} samples with contact, max {w.max_contact:.2f} N")
        self.say(
            f"  safety trips             {w.safety_trips} (paper: {paper_value('safety_violations')} in nominal runs)"
        )
        self.say(f"  perception frames        {w.percept_count()} (the safety service's only view of the person)")
        self.say(f"recording: {self.mcap}")
        self.say(f"  {self._describe_recording()}")
        self.say(f"logs: {self.log_dir}")

    def bus_words(self) -> str:
        """The bus the figures were taken on, in a few words."""
        if self.secure is not None:
            return "secure deployment"
        return "open bus through a router (--insecure --router)" if self.routed else "open peer bus (--insecure)"

    def _describe_recording(self) -> str:
        from common.recording.files import recording_info

        try:
            info = recording_info(self.mcap)
        except FeedingError as exc:
            return f"(could not read its summary: {exc})"
        return (
            f"{info.message_count} messages on {len(info.raw_topics)} keys (each with its JSON copy), "
            f"{info.duration_ns / 1e9:.1f} s, {self.mcap.stat().st_size / 1e6:.2f} MB"
        )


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
