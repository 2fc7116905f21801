"""Delivery trials over real processes (issue 13): the stack, a head motion at near_person, and the judge.

Shared by tests/integration/test_delivery.py and bench/delivery.py. The whole stack runs as
processes on loopback Zenoh (sim with its imperfections, IK, perception stand-in with the
default camera, safety monitor, recorder, planner); a trial is one feeding cycle in which the
head starts a scripted motion (services/sim/head_motion.py) when the planner heads for
near_person. Judged on the sim's ground truth, which neither the planner nor the monitor reads.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from common.config import load_config
from common.keys import Keys
from common.messages import (
    Contacts,
    HeadPose,
    JointState,
    Message,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    SafetyResetReply,
    SafetyStatus,
    SceneCommand,
)
from common.model import build_robot_model
from common.session import ik_answers
from services.planner.path import tilt
from services.planner.segments import waypoint_pose
from services.planner.task import load_planner_config
from tests.support import REPO, Collector, ServiceProcess, free_port, open_test_session, wait_for

KEYS = Keys()
DELIVERED_M, LEVEL_DEG, HOLD_S = 0.015, 5.0, 0.5  # issue 13: within 1.5 cm of the target and 5 deg of level, 0.5 s
_CFG = load_planner_config(REPO / "config" / "feeding.toml")
_ROBOT = build_robot_model(load_config())
_AT_MOUTH_OUT = 0.57 - float(waypoint_pose(_CFG.waypoints[_CFG.index_of("at_mouth")]).translation[0])  # m out, 0.02
REST_MOUTH = np.array([0.57, 0.0, 0.26])


class Timed(Collector):
    """A collector that also keeps each decoded message's wall arrival time."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.timed: list[tuple[float, Message]] = []
        super().__init__(session, key)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        super()._on_sample(sample)
        with self._lock:
            if self.messages and len(self.timed) < len(self.messages):
                self.timed.append((now, self.messages[-1]))

    def since(self, t0: float) -> list[Message]:
        with self._lock:
            return [m for t, m in self.timed if t >= t0]


def faster_transport(text: str, velocity: float) -> str:
    """The config ``text`` with [planner.limits.transport] joint_velocity (0.45 rad/s, under the paper's Table 2
    bound) set to ``velocity``: for tests of what happens near the person, or of recovery, not of the transport."""
    text, n = re.subn(
        r"(?ms)^(\[planner\.limits\.transport\][^\[]*?^joint_velocity = )0\.45", rf"\g<1>{velocity}", text
    )
    assert n == 1, "config/feeding.toml lacks [planner.limits.transport] joint_velocity = 0.45"
    return text


def config_with(tmp: Path, *, transport_velocity: float | None = None, **values: float) -> Path:
    """config/feeding.toml with top-level ``key = number`` lines replaced (each must occur once), and the transport's
    joint velocity if given (:func:`faster_transport`)."""
    text = (REPO / "config" / "feeding.toml").read_text()
    if transport_velocity is not None:
        text = faster_transport(text, transport_velocity)
    for key, value in values.items():
        text, n = re.subn(rf"(?m)^{key} = [0-9.]+", f"{key} = {value}", text)
        assert n == 1, f"config/feeding.toml has not exactly one {key} line"
    path = tmp / "feeding.toml"
    path.write_text(text)
    return path


@dataclass
class Stack:
    bus: zenoh.Session
    procs: dict[str, ServiceProcess]
    streams: dict[str, Timed]
    mcap: Path
    hub: str = ""  # the sim's listening endpoint, for more processes to connect to

    def ask(self, command: str) -> PlannerReply | None:
        replies = list(self.bus.get(KEYS.planner_control, payload=PlannerCommand(command=command).encode(), timeout=5))
        if not replies or replies[0].ok is None:
            return None
        return PlannerReply.decode(replies[0].ok.payload.to_bytes())

    def control(self, command: str) -> PlannerReply:
        reply = self.ask(command)
        assert reply is not None, f"no reply to {command}"
        return reply

    def scene(self, cmd: SceneCommand) -> None:
        self.bus.put(KEYS.scene_command, cmd.encode())

    def status_since(self, t0: float) -> list[PlannerStatus]:
        return [m for m in self.streams["planner"].since(t0) if isinstance(m, PlannerStatus)]

    def alive(self, name: str, predicate, timeout: float, what: str):  # type: ignore[no-untyped-def]
        proc = self.procs[name]

        def check():  # type: ignore[no-untyped-def]
            if not proc.alive():
                raise AssertionError(f"{proc.name} exited with {proc.proc.returncode}:\n{proc.log()[-3000:]}")
            return predicate()

        return wait_for(check, timeout, what)

    def why_not_ok(self) -> str:
        """The monitor's last status and the tails of the logs it depends on (a start-up that never got ok)."""
        last = next((m for m in reversed(self.streams["safety"].snapshot()) if isinstance(m, SafetyStatus)), None)
        said = "no safety/status at all" if last is None else f"last safety/status: {last.state}: {last.reason}"
        logs = [
            f"--- {n} log:\n{self.procs[n].log()[-2000:]}" for n in ("safety", "perception", "sim") if n in self.procs
        ]
        return "\n".join([said, *logs])

    def this_cycle(self, t0: float) -> list[PlannerStatus]:
        """Statuses of the cycle started at ``t0``: from its first 'running' on (a heartbeat of the last cycle's
        end can arrive after the start)."""
        ss = self.status_since(t0)
        i = next((k for k, s in enumerate(ss) if s.state == "running"), None)
        return [] if i is None else ss[i:]

    def run_cycle(self, at_near_person: SceneCommand | None, timeout: float = 180.0) -> tuple[float, PlannerStatus]:
        """Start a cycle and send ``at_near_person`` when the planner heads for near_person; the final status."""
        t0 = time.monotonic()
        reply = self.control("start")
        assert reply.ok, reply
        if at_near_person is not None:
            self.alive(
                "planner",
                lambda: any(
                    (s.waypoint == "near_person" and s.state == "running") or s.state in ("done", "aborted", "fault")
                    for s in self.this_cycle(t0)
                ),
                90,
                "the planner heading for near_person",
            )
            self.scene(at_near_person)
        final = self.alive(
            "planner",
            lambda: next((s for s in self.this_cycle(t0) if s.state in ("done", "aborted", "fault")), None),
            timeout,
            "the cycle to end",
        )
        return t0, final

    def rest_head(self) -> None:
        self.scene(SceneCommand(head_offset=(0.0, 0.0, 0.0), head_speed=0.1, head_yaw=0.0, head_yaw_speed=1.0))

    def reset_safety(self) -> SafetyResetReply | None:
        replies = list(self.bus.get(KEYS.safety_reset, timeout=5.0))
        if not replies or replies[0].ok is None:
            return None
        return SafetyResetReply.decode(replies[0].ok.payload.to_bytes())


@contextmanager
def stack(
    config: Path, logdir: Path, *, speed: float = 1.0, lockstep: bool = False, keep: tuple[str, ...] | None = None
) -> Iterator[Stack]:
    """The whole stack as processes on a fresh loopback hub, ready (safety ok, planner and IK answering).

    ``lockstep``: the sim and every consumer in lockstep (common/lockstep.py; ``speed`` is ignored): as fast as
    the machine allows, and no verdict can go stale however busy the machine is. ``keep``: the streams kept once
    it is ready (default all; the 250 Hz ones cost a test process that must also keep up with a browser).
    """
    hub = f"tcp/127.0.0.1:{free_port()}"
    logdir.mkdir(parents=True, exist_ok=True)
    mcap = logdir / "delivery.mcap"
    common = ["--config", str(config), "--connect", hub]
    procs: dict[str, ServiceProcess] = {}
    bus: zenoh.Session | None = None  # opened once the sim listens
    streams: dict[str, Timed] = {}
    try:
        step = ["--lockstep"] if lockstep else []
        waits = ["--lockstep-wait", "perception,safety,recorder,planner"] if lockstep else []
        procs["sim"] = ServiceProcess(
            "services.sim",
            ["--config", str(config), "--listen", hub, "--speed", f"{speed:g}", "--imperfect", *step, *waits],
            logdir,
            name="sim",
        )
        bus = open_test_session(hub)
        streams = {
            k: Timed(bus, key)
            for k, key in (
                ("js", KEYS.joint_states),
                ("head", KEYS.truth_head),
                ("contacts", KEYS.truth_contacts),
                ("planner", KEYS.planner_status),
                ("safety", KEYS.safety_status),
            )
        }
        st = Stack(bus, procs, streams, mcap, hub)
        if not lockstep:  # in lockstep the sim's first step waits for the consumers below
            st.alive("sim", lambda: streams["js"].count() > 0, 90, "joint states")
        procs["recorder"] = ServiceProcess("services.recorder", [*common, "--output", str(mcap), *step], logdir)
        procs["ik"] = ServiceProcess("services.ik", common, logdir)
        procs["perception"] = ServiceProcess("services.perception", [*common, *step], logdir)
        procs["safety"] = ServiceProcess("services.safety", [*common, *step], logdir)
        procs["planner"] = ServiceProcess("services.planner", [*common, *step], logdir)
        st.alive("sim", lambda: streams["js"].count() > 0, 90, "joint states")
        st.alive("planner", lambda: streams["planner"].count() > 0, 90, "planner/status")
        st.alive("planner", lambda: st.ask("status") is not None, 30, "planner/control")
        st.alive("ik", lambda: ik_answers(bus, KEYS.ik_fk, 1.0), 90, "IK")
        try:
            st.alive(
                "safety",
                lambda: any(isinstance(m, SafetyStatus) and m.state == "ok" for m in streams["safety"].snapshot()),
                90,
                "safety ok",
            )
        except AssertionError as e:  # say why: the monitor's last word and the logs of those it judges on
            raise AssertionError(f"{e}\n{st.why_not_ok()}") from None
        for name in [n for n in streams if keep is not None and n not in keep]:
            streams.pop(name).close()
        yield st
    finally:
        for name in ("planner", "safety", "perception", "ik", "recorder", "sim"):
            if name in procs:
                procs[name].stop()
        for c in streams.values():
            c.close()
        if bus is not None:
            bus.close()


@dataclass(frozen=True, slots=True)
class Judged:
    """One trial, judged on ground truth."""

    delivered_s: float  # s, the longest stretch the tip stayed within 1.5 cm of the mouth target and 5 deg of level
    time_to_mouth: float  # s of sim time from near_person's start to the first delivered moment (nan: never)
    mouth_moved: float  # m, the true mouth's largest distance from rest
    waits: int  # waits the planner announced (planner/status waiting going from '' to a reason)
    gave_up: bool
    trips: tuple[str, ...]  # safety trip reasons
    peak_person_n: float  # N, largest true force on the person
    final: str  # the cycle's final state and reason
    peak_self_n: float = 0.0  # N, largest true contact force of the arm with itself (a self-collision)

    @property
    def delivered(self) -> bool:
        return self.delivered_s >= HOLD_S


def judge(st: Stack, t0: float, final: PlannerStatus) -> Judged:
    heads = [m for m in st.streams["head"].since(t0) if isinstance(m, HeadPose) and m.mouth is not None]
    states = [m for m in st.streams["js"].since(t0) if isinstance(m, JointState)]
    statuses = st.this_cycle(t0)
    stamps = np.array([m.stamp_ns for m in heads])
    near = next((s.stamp_ns * 1e-9 for s in statuses if s.waypoint == "near_person" and s.state == "running"), math.nan)
    best = run = 0.0
    first = math.nan
    last = None
    moved = 0.0
    data = _ROBOT.new_data()
    for js in states[::5]:  # 50 Hz
        i = int(np.searchsorted(stamps, js.stamp_ns, side="right")) - 1
        if i < 0:
            continue
        h = heads[i]
        f = np.array([h.facing[0], h.facing[1], 0.0])  # type: ignore[index]
        f /= max(float(np.linalg.norm(f)), 1e-9)
        target = np.array(h.mouth) + f * _AT_MOUTH_OUT  # the at_mouth point, carried as the planner carries it
        moved = max(moved, float(np.linalg.norm(np.array(h.mouth) - REST_MOUTH)))
        pose = _ROBOT.frame_pose(data, np.array(js.position))
        ok = (
            float(np.linalg.norm(pose.translation - target)) <= DELIVERED_M
            and math.degrees(tilt(pose.rotation)) <= LEVEL_DEG
        )
        t = js.stamp_ns * 1e-9
        run = run + (t - last) if ok and last is not None else 0.0
        if ok and math.isnan(first):
            first = t
        best = max(best, run)
        last = t if ok else None
    waits, before = 0, ""
    for s in statuses:
        if s.waiting and not before:
            waits += 1
        before = s.waiting
    contacts = [m for m in st.streams["contacts"].since(t0) if isinstance(m, Contacts)]
    trips = tuple(
        m.reason for m in st.streams["safety"].since(t0) if isinstance(m, SafetyStatus) and m.state == "tripped"
    )
    return Judged(
        delivered_s=best,
        time_to_mouth=first - near,
        mouth_moved=moved,
        waits=waits,
        gave_up=final.reason.startswith("gave up"),
        trips=tuple(dict.fromkeys(trips)),
        peak_person_n=max((c.person_n for c in contacts), default=0.0),
        final=f"{final.state}: {final.reason}" if final.reason else final.state,
        peak_self_n=max((c.self_n for c in contacts), default=0.0),
    )


def _safety_ok_again(st: Stack) -> bool:
    """The monitor is ok, or is asked for a reset (refused while the arm still moves: asked again later)."""
    latest = st.streams["safety"].last()
    if isinstance(latest, SafetyStatus) and latest.state == "ok":
        return True
    st.reset_safety()
    return False


def _head_at_rest(st: Stack) -> bool:
    h = st.streams["head"].last()
    return (
        isinstance(h, HeadPose)
        and h.facing is not None
        and float(np.linalg.norm(h.offset)) < 0.003
        and h.facing[0] < math.cos(math.radians(2.0)) * -1.0
    )


class NotSettled(AssertionError):
    """The trial ran and was judged, but the stack did not come back after it (head or monitor)."""

    def __init__(self, judged: Judged, why: str, *, refused: bool = False) -> None:
        super().__init__(why)
        self.judged = judged
        self.refused = refused  # the monitor refused every reset (its reply in ``why``): no new monitor gets past it


def trial(st: Stack, profile: str, seed: int) -> Judged:
    """One cycle with ``profile`` (a head motion, or 'gone': turned away for good) from near_person; the head
    is put back at rest after it, and a tripped monitor reset. Raises :class:`NotSettled`, carrying the
    judged trial, when the stack does not come back; AssertionError when the cycle itself did not end."""
    cmd = (
        SceneCommand(head_yaw=1.3, head_yaw_speed=1.0)
        if profile == "gone"
        else SceneCommand(head_motion=profile, head_motion_seed=seed)
    )
    try:
        t0, final = st.run_cycle(cmd)
        judged = judge(st, t0, final)
    finally:
        st.rest_head()
    try:
        wait_for(lambda: _head_at_rest(st), 30, "the head back at rest")
    except AssertionError as exc:
        raise NotSettled(judged, str(exc)) from exc
    try:
        wait_for(lambda: _safety_ok_again(st), 60, "safety ok after the trial", interval=0.5)
    except AssertionError as exc:
        reply = st.reset_safety()
        said = reply.reason if reply is not None else "no reply on safety/reset"
        raise NotSettled(judged, f"{exc}; the monitor's reply: {said}", refused=True) from exc
    return judged
