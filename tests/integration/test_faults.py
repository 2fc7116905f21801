"""Faults, each service in turn (issue 12, requirement 4): SIGKILL and SIGSTOP mid-cycle, then recovery.

One stack for the module: sim (real time), recorder, IK, perception, safety and planner, every one a
peer connected to this test's own session, which listens on the hub endpoint: killing any service
leaves the others a way to find each other again. Each case runs a feeding cycle, signals one service
while the arm is in the middle of it, checks that the arm holds or ends its segment and that every
other process lives and keeps publishing, then brings the service back (SIGCONT, or a restart with the
same arguments), resets the monitor where it holds, and runs one whole cycle to the end. The transport runs at
twice the default joint speed here (0.9 rad/s): what is tested is the recovery, and each cycle takes ~7 s less.
"""

from __future__ import annotations

import re
import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.keys import Keys
from common.messages import (
    Contacts,
    JointState,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    SafetyResetReply,
    SafetyStatus,
    SimStatus,
    decode_any,
)
from common.session import ik_answers
from tests.scenarios.delivery import faster_transport
from tests.support import REPO, Collector, ServiceProcess, free_port, open_zenoh, wait_for

pytestmark = pytest.mark.integration
KEYS = Keys()
SERVICES = ("sim", "ik", "planner", "safety", "recorder")
# Faults and recovery are about what each process does, not about the monitor's timing limits (their own
# tests: test_safety.py, test_safety_scenarios.py). On 2 shared cores recovery cycles aborted on a 103 ms
# joint-state gap and on a face track 236 ms old, and a recovery cycle after the sim's SIGSTOP held on perception
# silent for 244 ms (the sim catching up after SIGCONT). The monitor here allows 0.3 s, 10 lost frames (~0.4 s)
# and 12 silent frames (~0.44 s).
SAFETY_STALE_AFTER_S = 0.3
LOST_AFTER_FRAMES = 10
SILENT_AFTER_FRAMES = 12
TRANSPORT_VELOCITY = 0.9  # rad/s, [planner.limits.transport] joint_velocity here (0.45 in config/feeding.toml)
FAULT_WINDOW_S = 2.0  # s of wall time the fault lasts before the service is brought back
CYCLE_TIMEOUT_S = 150.0  # s of wall time for a whole cycle at real time (about 23 s when nothing is wrong)


@dataclass
class Stack:
    hub: str
    logdir: Path
    bus: zenoh.Session
    procs: dict[str, ServiceProcess] = field(default_factory=dict)
    starts: dict[str, int] = field(default_factory=dict)
    cols: dict[str, Collector] = field(default_factory=dict)
    last_reset: SafetyResetReply | None = None  # the last reply to a reset (why a start did not come)

    def args(self, service: str) -> tuple[str, list[str]]:
        link = ["--connect", self.hub, "--listen", "tcp/127.0.0.1:0", "--config", str(self.logdir / "feeding.toml")]
        n = self.starts.get(service, 0)
        extra = {
            "sim": ["--speed", "1"],  # real time: the sim then runs SCHED_FIFO, as in the demo
            "recorder": ["--output", str(self.logdir / f"run-{n}.mcap")],
            "planner": ["--cycles", "1"],
        }.get(service, [])
        return f"services.{service}", [*link, *extra]

    def start(self, service: str) -> ServiceProcess:
        module, args = self.args(service)
        n = self.starts.get(service, 0)
        self.starts[service] = n + 1
        proc = ServiceProcess(module, args, self.logdir, name=f"{service}-{n}")
        self.procs[service] = proc
        return proc

    def latest(self, name: str) -> object | None:
        return self.cols[name].last()

    def since(self, name: str, count: int) -> list[object]:
        return self.cols[name].snapshot()[count:]

    def control(self, command: str, cycles: int = 0) -> PlannerReply | None:
        payload = PlannerCommand(command=command, cycles=cycles).encode()
        for reply in self.bus.get(KEYS.planner_control, payload=payload, timeout=2.0):
            if reply.ok is not None:
                msg = decode_any(reply.ok.payload.to_bytes())
                return msg if isinstance(msg, PlannerReply) else None
        return None

    def reset(self) -> SafetyResetReply | None:
        for reply in self.bus.get(KEYS.safety_reset, timeout=2.0):
            if reply.ok is not None:
                self.last_reset = SafetyResetReply.decode(reply.ok.payload.to_bytes())
                return self.last_reset
        return None

    def ik_answers(self) -> bool:
        """The IK queryable serves (any reply, even an error to a bad payload)."""
        return ik_answers(self.bus, KEYS.ik_fk, 1.0)

    def check_alive(self, but: str = "") -> None:
        dead = [n for n, p in self.procs.items() if n != but and not p.alive()]
        assert not dead, "died: " + "; ".join(f"{n}: {self.procs[n].log()[-3000:]}" for n in dead)

    def wait(self, predicate: Callable[[], object], timeout: float, what: str, *, but: str = "") -> object:
        def check() -> object:
            self.check_alive(but)
            return predicate()

        try:
            return wait_for(check, timeout, what, interval=0.02)
        except AssertionError as exc:  # say where the stack stood: a start that never came has a reason
            where = {k: self.latest(k) for k in ("safety", "planner")}
            raise AssertionError(f"{exc}; the last reset's reply: {self.last_reset}; latest {where}") from None


STREAMS = {
    "js": KEYS.joint_states,
    "sim": KEYS.sim_status,
    "safety": KEYS.safety_status,
    "planner": KEYS.planner_status,
    "ik": KEYS.ik_status,
    "person": KEYS.person,
    "recorder": KEYS.recorder_status,
    "contacts": KEYS.truth_contacts,
}


@pytest.fixture(scope="module")
def stack(logdir: Path) -> Iterator[Stack]:
    hub = f"tcp/127.0.0.1:{free_port()}"
    bus = open_zenoh("peer", listen=(hub,))
    text = (REPO / "config" / "feeding.toml").read_text()
    lenient, n = re.subn(r"(?m)^stale_after_s = [0-9.]+", f"stale_after_s = {SAFETY_STALE_AFTER_S}", text)
    lenient, m = re.subn(r"(?m)^lost_after_frames = [0-9]+", f"lost_after_frames = {LOST_AFTER_FRAMES}", lenient)
    lenient, k = re.subn(r"(?m)^silent_after_frames = [0-9]+", f"silent_after_frames = {SILENT_AFTER_FRAMES}", lenient)
    # The holder's reading travels with the joint states (every second one): it may be as late as they are.
    lenient, h = re.subn(r"(?m)^holder_stale_s = [0-9.]+", f"holder_stale_s = {SAFETY_STALE_AFTER_S}", lenient)
    assert n == m == k == h == 1, (
        "config/feeding.toml lacks [safety] stale_after_s, lost/silent_after_frames or holder_stale_s"
    )
    # The transport twice as fast (paper Table 2's 0.45 rad/s bound is the replication's, not what faults test):
    # each of the module's ~15 cycles at real time takes ~7 s less.
    lenient = faster_transport(lenient, TRANSPORT_VELOCITY)
    (logdir / "feeding.toml").write_text(lenient)
    st = Stack(hub, logdir, bus)
    st.cols = {name: Collector(bus, key) for name, key in STREAMS.items()}
    try:
        for service in ("sim", "recorder", "ik", "perception", "safety", "planner"):
            st.start(service)
        st.wait(lambda: st.control("status") is not None, 60, "the planner answering planner/control")
        yield st
    finally:
        for proc in reversed(list(st.procs.values())):
            proc.stop()
        for c in st.cols.values():
            c.close()
        bus.close()


def _planner(st: Stack) -> PlannerStatus | None:
    msg = st.latest("planner")
    return msg if isinstance(msg, PlannerStatus) else None


def _ready_to_start(st: Stack) -> bool:
    """IK answers, the monitor is ok (reset if it holds) and the planner takes a start."""
    if not st.ik_answers():
        return False
    beat = st.latest("safety")
    if not isinstance(beat, SafetyStatus):
        return False
    # Granted while ok too: a gate that held (a heartbeat gap, a new monitor) reopens only on a granted
    # reset. Refused while the arm moves or inputs are stale; the next poll asks again.
    granted = st.reset()
    if beat.state != "ok" or granted is None or not granted.ok:
        return False
    reply = st.control("start", 1)
    return reply is not None and reply.ok


def _full_cycle(st: Stack, what: str) -> PlannerStatus:
    """Start one cycle (resetting the monitor first where needed) and wait until it is done."""
    # A monitor that is new to the sim, or was lost by it, is ok yet must grant one reset (_ready_to_start).
    st.wait(lambda: _ready_to_start(st), 60, f"{what}: the planner starting a cycle")
    st.wait(lambda: (p := _planner(st)) is not None and p.state == "running", 10, f"{what}: the planner running")
    done = st.wait(
        lambda: (p := _planner(st)) is not None and p.state in ("done", "aborted", "fault") and p,
        CYCLE_TIMEOUT_S,
        f"{what}: the cycle ending",
    )
    assert isinstance(done, PlannerStatus)
    assert done.state == "done" and done.reached == 8, f"{what}: {done}"
    return done


def _peak_person_n(st: Stack, since: int) -> float:
    forces = [m.person_n for m in st.since("contacts", since) if isinstance(m, Contacts)]
    return max(forces, default=0.0)


def _publishing(st: Stack, name: str, t0_count: int) -> bool:
    return len(st.since(name, t0_count)) > 0


# Which streams must keep flowing while a service is down (perception needs the sim's truth).
FLOWING = {
    "sim": ("safety", "planner", "ik"),
    "ik": ("js", "safety", "planner", "person"),
    "planner": ("js", "safety", "ik", "person"),
    "safety": ("js", "planner", "ik", "person"),
    "recorder": ("js", "safety", "planner", "ik", "person"),
}


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["sigkill", "sigstop"])
@pytest.mark.parametrize("service", SERVICES)
def test_a_fault_mid_cycle_holds_or_ends_the_segment_and_the_stack_recovers(
    stack: Stack, service: str, sig: signal.Signals
) -> None:
    """SIGKILL or SIGSTOP of one service mid-cycle: the arm holds or ends its segment, no other process dies
    or stops publishing, no force on the person; back (SIGCONT or restarted), a reset and a whole cycle run."""
    st = stack
    st.wait(lambda: _ready_to_start(st), 90, "a first cycle starting")
    st.wait(lambda: (p := _planner(st)) is not None and p.state == "running", 10, "the planner saying it runs")
    under_way = st.wait(
        lambda: (p := _planner(st)) is not None and (p.state in ("done", "aborted", "fault") or p.index >= 2) and p,
        60,
        "the cycle under way (third segment)",
    )
    assert isinstance(under_way, PlannerStatus) and under_way.state == "running", under_way
    counts = {name: c.count() for name, c in st.cols.items()}
    victim = st.procs[service]
    victim.signal(sig)
    t_fault = time.monotonic()
    # While it is down: every other process lives and keeps publishing.
    for name in FLOWING[service]:
        st.wait(lambda name=name: _publishing(st, name, counts[name]), 10, f"{name} publishing", but=service)
    if service == "safety":
        st.wait(
            lambda: any(isinstance(s, SimStatus) and s.state == "holding" for s in st.since("sim", counts["sim"])),
            1.0,
            "the sim holding on the lost monitor",
            but=service,
        )
    if service == "sim":
        st.wait(
            lambda: any(
                isinstance(s, SafetyStatus) and s.state == "fault" for s in st.since("safety", counts["safety"])
            ),
            2.0,
            "the monitor faulting on stale joint states",
            but=service,
        )
    remaining = FAULT_WINDOW_S - (time.monotonic() - t_fault)
    if remaining > 0:
        st.wait(lambda: time.monotonic() - t_fault >= FAULT_WINDOW_S, remaining + 1, "the fault window", but=service)
    st.check_alive(but=service)
    if service != "sim":
        # The arm ends the fault window still: held, or at the end of its segment (nothing new was started
        # without the missing service). The recorder is the exception: the cycle does not need it.
        js = [m for m in st.since("js", counts["js"]) if isinstance(m, JointState)]
        assert js, "no joint states during the fault"
        if service in ("safety", "planner", "ik"):
            speed = float(np.max(np.abs(js[-1].velocity)))
            st.wait(
                lambda: (m := st.latest("js")) is not None and float(np.max(np.abs(m.velocity))) < 0.05,  # type: ignore[attr-defined]
                15,
                f"the arm at rest (it moved at {speed:.2f} rad/s at the end of the window)",
                but=service,
            )
    assert _peak_person_n(st, counts["contacts"]) == 0.0
    # Back.
    if sig is signal.SIGSTOP:
        victim.signal(signal.SIGCONT)
    else:
        victim.stop()
        st.start(service)
    st.wait(lambda: st.control("status") is not None, 60, "the planner answering again")
    # What was running when the fault hit ends (done, or aborted by the fault) before the next start.
    st.wait(
        lambda: (p := _planner(st)) is not None and p.state in ("done", "aborted", "fault", "idle"),
        CYCLE_TIMEOUT_S,
        "the interrupted cycle ending",
    )
    before = st.cols["contacts"].count()
    _full_cycle(st, f"after {service} {sig.name}")
    assert _peak_person_n(st, before) == 0.0
    st.check_alive()
    if service == "recorder":
        rec = st.procs["recorder"]
        st.wait(lambda: _publishing(st, "recorder", counts["recorder"]), 10, "the recorder's status again")
        assert rec.alive()
