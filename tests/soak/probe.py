"""The benches' own view of the bus: every joint state and safety heartbeat, with its arrival time.

Used by bench/load.py and bench/soak.py beside tests/fuzz/stack.py's FuzzStack (which starts the
stack). Arrival times are ``time.monotonic_ns`` of this process; stamps are the sim's.
"""

from __future__ import annotations

import signal
import threading
import time
from array import array
from collections import Counter
from dataclasses import dataclass

import msgpack
import zenoh

from common.errors import FeedingError
from common.keys import Keys
from common.messages import PlannerCommand, PlannerReply, PlannerStatus, SafetyResetReply, SafetyStatus, decode_any
from tests.fuzz.stack import KEYS, FuzzStack


class Probe:
    """Joint states (arrival, stamp, seq), heartbeats (arrival, stamp, judged, state) and the planner's states."""

    def __init__(self, session: zenoh.Session, keys: Keys, *, keep_joint_states: bool = True) -> None:
        self._lock = threading.Lock()
        self.keep_joint_states = keep_joint_states  # False: only the latest (a soak's hours would fill memory)
        self.js_t = array("q")
        self.js_stamp = array("q")
        self.js_seq = array("q")
        self.latest_seq = -1
        self.latest_stamp = -1
        self.beat_t = array("q")
        self.beat_stamp = array("q")
        self.beat_judged = array("q")
        self.beat_lag = array("q")  # ns of sim time: the latest joint-state stamp here minus the heartbeat's
        self.beat_states: list[str] = []
        self.safety: SafetyStatus | None = None
        self.safety_entries: Counter[str] = Counter()  # entries into each non-ok state (trips, faults)
        self.safety_reasons: list[str] = []  # the reason of each entry into tripped or fault
        self.planner: PlannerStatus | None = None
        self.running_entries = 0  # planner statuses that went from another state into running
        self._subs = [
            session.declare_subscriber(keys.joint_states, self._on_js),
            session.declare_subscriber(keys.safety_status, self._on_safety),
            session.declare_subscriber(keys.planner_status, self._on_planner),
        ]

    def _on_js(self, sample: zenoh.Sample) -> None:
        now = time.monotonic_ns()
        # Only the envelope, not the validated message (10x cheaper): at 1 kHz a full decode here made this
        # process fall seconds behind on a loaded 2-core machine, and every figure timed here with it.
        try:
            data = msgpack.unpackb(sample.payload.to_bytes())["data"]
            seq, stamp = int(data["seq"]), int(data["stamp_ns"])
        except (ValueError, TypeError, KeyError, msgpack.ExtraData):
            return
        with self._lock:
            self.latest_seq, self.latest_stamp = seq, stamp
            if self.keep_joint_states:
                self.js_t.append(now)
                self.js_stamp.append(stamp)
                self.js_seq.append(seq)

    def _on_safety(self, sample: zenoh.Sample) -> None:
        now = time.monotonic_ns()
        try:
            st = SafetyStatus.decode(sample.payload.to_bytes())
        except FeedingError:
            return
        with self._lock:
            if st.state != "ok" and (self.safety is None or self.safety.state != st.state):
                self.safety_entries[st.state] += 1
                self.safety_reasons.append(f"{st.state}: {st.reason}")
            self.safety = st
            self.beat_t.append(now)
            self.beat_stamp.append(st.stamp_ns)
            self.beat_judged.append(st.judged)
            self.beat_lag.append(self.latest_stamp - st.stamp_ns if self.latest_stamp >= 0 else 0)
            self.beat_states.append(st.state)

    def _on_planner(self, sample: zenoh.Sample) -> None:
        try:
            st = PlannerStatus.decode(sample.payload.to_bytes())
        except FeedingError:
            return
        with self._lock:
            if st.state == "running" and (self.planner is None or self.planner.state != "running"):
                self.running_entries += 1
            self.planner = st

    def latest(self) -> tuple[int, int]:
        """(seq, stamp ns) of the latest joint state here (-1, -1 before any)."""
        with self._lock:
            return self.latest_seq, self.latest_stamp

    def planner_state(self) -> tuple[int, PlannerStatus | None]:
        with self._lock:
            return self.running_entries, self.planner

    def safety_state(self) -> str:
        with self._lock:
            return self.safety.state if self.safety is not None else ""

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


START_RETRY_S = 10.0
"""s of wall time a refused start is asked again (the planner sees the monitor's ok after a reset a little late)."""


@dataclass(frozen=True, slots=True)
class CycleResult:
    """One feeding cycle started on planner/control: how it ended and how long it took."""

    state: str  # the planner's final state: done | aborted (or "refused: ..." when the start was refused)
    reached: int  # waypoints reached
    reason: str  # why it aborted ('' when done)
    wall_s: float  # s of wall time from the start request to the final status
    sim_s: float  # s of sim time from the first running status to the final one


def run_cycle(stack: FuzzStack, probe: Probe, *, timeout: float) -> CycleResult:
    """Start one cycle (PlannerCommand start, cycles=1), wait for it to run and end; back to back with the last.

    A planner left ``done`` by the cycle before takes a new start; the new cycle is the next entry into
    ``running`` (a ``done`` status from before the start does not count as its end)."""
    assert stack.session is not None
    entries, _ = probe.planner_state()
    t0 = time.monotonic()
    reply = None
    command = PlannerCommand(command="start", cycles=1).encode()
    while True:  # a planner that has not yet seen the monitor's ok after a reset refuses: ask again, for a while
        for r in stack.session.get(KEYS.planner_control, payload=command, timeout=5.0):
            if r.ok is not None:
                reply = decode_any(r.ok.payload.to_bytes())
        if isinstance(reply, PlannerReply) and reply.ok:
            break
        if time.monotonic() - t0 > START_RETRY_S:
            return CycleResult(f"refused: {reply}", 0, str(reply), time.monotonic() - t0, 0.0)
        time.sleep(0.1)  # the retry interval, not a synchronisation: the reply says whether it took
    running = stack.wait(
        lambda: probe.planner_state()[0] > entries and probe.planner_state()[1], 30, "the cycle to run"
    )
    assert isinstance(running, PlannerStatus)
    first_ns = running.stamp_ns

    def ended() -> PlannerStatus | None:
        st = probe.planner_state()[1]
        return st if st is not None and st.state in ("done", "aborted", "fault") else None

    final = stack.wait(ended, timeout, "the feeding cycle's end")
    assert isinstance(final, PlannerStatus)
    return CycleResult(
        final.state, final.reached, final.reason, time.monotonic() - t0, (final.stamp_ns - first_ns) / 1e9
    )


def grant_reset(stack: FuzzStack, *, timeout: float = 20.0) -> SafetyResetReply:
    """Ask safety/reset until the monitor grants one (it refuses while the arm moves or an estimate is high).

    Needed after any aborted cycle, not only after a trip: a sim whose gate lost the monitor (a heartbeat gap
    over its timeout) reopens only on a reset granted by it, even while the monitor itself says ok."""
    assert stack.session is not None
    session = stack.session

    def granted() -> SafetyResetReply | None:
        for reply in session.get(KEYS.safety_reset, timeout=5.0):
            if reply.ok is not None:
                msg = decode_any(reply.ok.payload.to_bytes())
                if isinstance(msg, SafetyResetReply) and msg.ok:
                    return msg
        return None

    out = stack.wait(granted, timeout, "a granted safety/reset")
    assert isinstance(out, SafetyResetReply)
    return out


def interruptible() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt in a bench, so its ``finally`` stops the stack it started
    (a bench started in the background of a script inherits SIGINT ignored; SIGTERM's default leaves the
    services running)."""

    def interrupt(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
