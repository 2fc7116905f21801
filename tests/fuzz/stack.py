"""The fuzz run over the bus: the real stack as processes, the cases sent, the verdicts read off the bus.

Used by tests/integration/test_fuzz.py (500 cases per target) and bench/fuzz.py (10 000). Every wait
is a condition with a deadline; the only pacing is the send rate, which is not a synchronisation.
What is judged is what the bus and the recording show: ErrorReports on ``*/errors``, the replies of
the queryables, the sim's own joint states and status (samples without the fuzz attachment), the
processes' exit codes and the MCAP file.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from common.config import load_config
from common.errors import FeedingError
from common.keys import Keys
from common.messages import (
    ErrorReport,
    JointState,
    Message,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    RecorderStatus,
    SafetyResetReply,
    SafetyStatus,
    SimStatus,
    decode_any,
)
from common.model import build_robot_model
from common.recording.core import RecordingError
from common.recording.files import read_messages
from common.session import ik_answers
from tests.fuzz.cases import FUZZ_TAG, TARGETS, Case, Context, Target, stream
from tests.support import ServiceProcess, free_port, open_test_session, wait_for

KEYS = Keys()
SERVICES = ("sim", "recorder", "ik", "perception", "planner", "safety")
"""Started in this order (the demo's): the planner before the monitor, whose start-up CPU would starve it."""

ARM_TOLERANCE_RAD = 1e-3
"""The arm 'did not move': every joint of every sim joint state within this of where it was before."""

QUERY_TIMEOUT_S = 5.0

WINDOW = 100
"""Cases sent before the fuzzer waits for their ErrorReports (keeps every receiver within ~0.1 s of its input)."""


def _tagged(sample: zenoh.Sample) -> bool:
    att = sample.attachment
    return att is not None and att.to_bytes() == FUZZ_TAG


class Observer:
    """What the fuzzer watches on the bus: the arm, the stamps, the sim's state, every ErrorReport."""

    def __init__(self, session: zenoh.Session) -> None:
        self._lock = threading.Lock()
        self.q: tuple[float, ...] | None = None  # rad, the sim's latest joint state
        self.stamps: dict[str, int] = {}  # ns, latest stamp per target name (services' own samples only)
        self.errors: Counter[tuple[str, str]] = Counter()  # (service, key) -> ErrorReports seen
        self.error_samples: list[ErrorReport] = []
        self.reference: np.ndarray | None = None  # rad, where the arm was when watching began
        self.max_displacement = 0.0  # rad, largest |q - reference| of any joint since
        self.sim_states: Counter[str] = Counter()  # sim/status states seen since watching began
        self.safety: SafetyStatus | None = None
        self.safety_states: Counter[str] = Counter()
        self.planner: PlannerStatus | None = None
        self.recorder: tuple[float, RecorderStatus] | None = None  # the latest, with its arrival (monotonic s)
        self.untagged_errors: list[str] = []
        keys = KEYS
        self._subs = [
            session.declare_subscriber(keys.joint_states, self._on(self._joint_state, "robot/joint_states")),
            session.declare_subscriber(keys.sim_status, self._on(self._sim_status, "sim/status")),
            session.declare_subscriber(keys.truth_head, self._on(None, "sim/truth/head")),
            session.declare_subscriber(keys.person, self._on(None, "perception/person")),
            session.declare_subscriber(keys.safety_status, self._on(self._safety, "safety/status")),
            session.declare_subscriber(keys.planner_status, self._on(self._planner, "planner/status")),
            session.declare_subscriber(keys.all_errors, self._on_error),
            session.declare_subscriber(keys.recorder_status, self._on(self._recorder, "recorder/status")),
        ]

    def _on(self, handler: Callable[[Message], None] | None, name: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            if _tagged(sample):
                return  # the fuzzer's own: not what the services did
            try:
                msg = decode_any(sample.payload.to_bytes())
            except FeedingError:
                return
            with self._lock:
                stamp = getattr(msg, "stamp_ns", None)
                if isinstance(stamp, int):
                    self.stamps[name] = max(stamp, self.stamps.get(name, 0))
                if handler is not None:
                    handler(msg)

        return on_sample

    def _joint_state(self, msg: Message) -> None:
        if not isinstance(msg, JointState):
            return
        self.q = msg.position
        if self.reference is not None:
            d = float(np.max(np.abs(np.array(msg.position) - self.reference)))
            self.max_displacement = max(self.max_displacement, d)

    def _sim_status(self, msg: Message) -> None:
        if isinstance(msg, SimStatus) and self.reference is not None:
            self.sim_states[msg.state] += 1

    def _safety(self, msg: Message) -> None:
        if isinstance(msg, SafetyStatus):
            self.safety = msg
            if self.reference is not None:
                self.safety_states[msg.state] += 1

    def _planner(self, msg: Message) -> None:
        if isinstance(msg, PlannerStatus):
            self.planner = msg

    def _recorder(self, msg: Message) -> None:
        if isinstance(msg, RecorderStatus):
            self.recorder = (time.monotonic(), msg)

    def recorder_caught_up(self, since: float) -> RecorderStatus | None:
        """The recorder's status sent after monotonic time ``since`` if it has nothing queued, else None."""
        with self._lock:
            if self.recorder is None or self.recorder[0] <= since or self.recorder[1].queued:
                return None
            return self.recorder[1]

    def _on_error(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode_any(sample.payload.to_bytes())
        except FeedingError as exc:
            with self._lock:
                self.untagged_errors.append(f"{sample.key_expr}: undecodable ErrorReport: {exc}")
            return
        if not isinstance(msg, ErrorReport):
            return
        with self._lock:
            self.errors[(msg.service, msg.key)] += 1
            if len(self.error_samples) < 200_000:
                self.error_samples.append(msg)

    def watch_arm(self) -> None:
        """From now on, measure the arm's displacement from where it is and count the sim's states."""
        with self._lock:
            assert self.q is not None
            self.reference = np.array(self.q)
            self.max_displacement = 0.0
            self.sim_states.clear()
            self.safety_states.clear()

    def context(self, lower: tuple[float, ...], upper: tuple[float, ...]) -> Context:
        with self._lock:
            assert self.q is not None
            return Context(q=self.q, lower=lower, upper=upper, stamps=dict(self.stamps))

    def error_counts(self) -> Counter[tuple[str, str]]:
        with self._lock:
            return Counter(self.errors)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


@dataclass
class TargetResult:
    """What fuzzing one target did."""

    target: str
    sent: int
    expected: Counter[str]  # service -> ErrorReports it must publish
    published: Counter[str]  # service -> ErrorReports it published on this target's key
    answers: Counter[str] = field(default_factory=Counter)  # queries: "error", "no", or what went wrong
    bad_answers: list[str] = field(default_factory=list)
    alive: dict[str, bool] = field(default_factory=dict)
    displacement: float = 0.0  # rad, the arm's largest joint displacement so far
    seconds: float = 0.0
    hashes: Counter[bytes] = field(default_factory=Counter)  # puts: digests of the payloads sent
    timed_out: bool = False  # the owed ErrorReports did not all arrive in time


@dataclass
class FuzzStack:
    """The whole stack as processes on one loopback hub, and the fuzzer's session and observer."""

    logdir: Path
    mcap: Path
    speed: str = "1"
    config: Path | None = None  # every service's --config (None: config/feeding.toml); bench/load.py's 1 kHz sim
    sim_args: tuple[str, ...] = ()  # more options for the sim (e.g. --imperfect)
    hub: str = ""
    procs: dict[str, ServiceProcess] = field(default_factory=dict)
    session: zenoh.Session | None = None
    observer: Observer | None = None

    def __post_init__(self) -> None:
        self.hub = f"tcp/127.0.0.1:{free_port()}"
        robot = build_robot_model(load_config() if self.config is None else load_config(self.config))
        self.lower = tuple(float(x) for x in robot.lower)
        self.upper = tuple(float(x) for x in robot.upper)

    def _start(self, name: str, args: list[str]) -> ServiceProcess:
        if self.config is not None:
            args = [*args, "--config", str(self.config)]
        proc = ServiceProcess(f"services.{name}", args, self.logdir, name=name)
        self.procs[name] = proc
        return proc

    def wait(self, predicate: Callable[[], object], timeout: float, what: str) -> object:
        """wait_for that fails at once, with the log, if any service died."""

        def check() -> object:
            for proc in self.procs.values():
                if not proc.alive():
                    raise AssertionError(f"{proc.name} exited with {proc.proc.returncode}:\n{proc.log()[-3000:]}")
            return predicate()

        return wait_for(check, timeout, what)

    def start(self) -> None:
        self.session = open_test_session(self.hub)
        connect = ["--connect", self.hub]
        self._start("sim", ["--listen", self.hub, "--speed", self.speed, *self.sim_args])
        obs = self.observer = Observer(self.session)
        self.wait(lambda: obs.q is not None, 60, "the sim's joint states")
        self._start("recorder", [*connect, "--output", str(self.mcap)])
        self._start("ik", connect)
        self._start("perception", connect)
        self.wait(lambda: "perception/person" in obs.stamps, 60, "the perception stand-in's first frame")
        self.wait(self.mcap.exists, 60, "the recorder's file")
        self.wait(self._ik_answers, 60, "the IK service")
        self._start("planner", connect)
        self.wait(lambda: obs.planner is not None, 60, "the planner's status")
        self._start("safety", connect)
        self.wait(lambda: obs.safety is not None and obs.safety.state == "ok", 60, "the safety monitor's ok")

    def _ik_answers(self) -> bool:
        assert self.session is not None
        return ik_answers(self.session, KEYS.ik_fk, 0.5)

    def alive(self) -> dict[str, bool]:
        return {name: p.alive() for name, p in self.procs.items()}

    def stop(self) -> dict[str, int | None]:
        """Stop the producers, then the recorder (so it records to the end); exit codes by service."""
        codes: dict[str, int | None] = {}
        for name in reversed(SERVICES):
            if name != "recorder" and name in self.procs:
                codes[name] = self.procs[name].stop()
        if self.observer is not None:
            self.observer.close()
        if self.session is not None:
            self.session.close()
        if "recorder" in self.procs:
            # SIGINT: it writes what it has queued and finishes the file (a backlog on a busy machine takes a while)
            codes["recorder"] = self.procs["recorder"].stop(timeout=90.0)
        return codes

    # -- fuzzing

    def fuzz(
        self, target: Target, n: int, *, seed: int, rate: float, window: int = WINDOW, settle_s: float = 30.0
    ) -> TargetResult:
        """Send ``n`` cases to ``target`` at ``rate`` per second, ``window`` at a time: before the next window,
        wait until every ErrorReport the cases so far are owed has arrived; at the end, wait for all of them.

        The window keeps a receiver from falling far behind its inputs: one that lags the fuzzer's view of
        the live stream by seconds judges a case built from that view against an older state of its own
        (measured: a planner 0.8 s behind took a 3.3 rad jump as possible, rightly)."""
        assert self.session is not None and self.observer is not None
        obs, key = self.observer, target.key(KEYS)
        before = obs.error_counts()
        result = TargetResult(target.name, 0, Counter(), Counter())

        def owed() -> bool:
            now = obs.error_counts()
            return all(now[(s, key)] - before[(s, key)] >= k for s, k in result.expected.items())

        def settle(timeout: float) -> None:
            try:
                self.wait(owed, timeout, f"the ErrorReports owed for {target.name}")
            except AssertionError as exc:
                if "timed out" not in str(exc):
                    raise  # a service died: nothing more to learn
                result.timed_out = True  # fewer reports than owed: the counts say which

        t0 = time.monotonic()
        try:
            for i, case in enumerate(stream(target, n, seed, lambda: obs.context(self.lower, self.upper))):
                for service in case.rejected_by:
                    result.expected[service] += 1
                if target.kind == "put":
                    self.session.put(
                        key, case.payload, attachment=FUZZ_TAG, congestion_control=zenoh.CongestionControl.BLOCK
                    )
                    result.hashes[hashlib.blake2b(case.payload, digest_size=16).digest()] += 1
                else:
                    self._ask(key, case, result)
                result.sent += 1
                if result.sent % window == 0 and not result.timed_out:
                    settle(settle_s)
                ahead = t0 + (i + 1) / rate - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)  # the send rate, not a synchronisation
            settle(settle_s)
        finally:
            now = obs.error_counts()
            for (service, k), count in now.items():
                if k == key and count > before[(service, k)]:
                    result.published[service] = count - before[(service, k)]
            result.seconds = time.monotonic() - t0
            result.alive = self.alive()
            result.displacement = obs.max_displacement
        return result

    def _ask(self, key: str, case: Case, result: TargetResult) -> None:
        assert self.session is not None
        replies = list(self.session.get(key, payload=case.payload, timeout=QUERY_TIMEOUT_S))
        verdict = _judge_reply(case, replies)
        result.answers[verdict] += 1
        if verdict != case.answer and len(result.bad_answers) < 20:
            result.bad_answers.append(f"{case.category}: wanted {case.answer}, got {verdict}")

    # -- afterwards

    def reset_safety_if_needed(self) -> str:
        """Clear the monitor's latch if the fuzz left it tripped or faulted; what was done."""
        assert self.observer is not None and self.session is not None
        st = self.observer.safety
        if st is not None and st.state == "ok":
            return "ok, no reset needed"

        def granted() -> SafetyResetReply | None:
            assert self.session is not None
            for reply in self.session.get(KEYS.safety_reset, timeout=QUERY_TIMEOUT_S):
                if reply.ok is not None:
                    msg = decode_any(reply.ok.payload.to_bytes())
                    if isinstance(msg, SafetyResetReply) and msg.ok:
                        return msg
            return None

        reply = self.wait(granted, 20, "a granted safety/reset")
        return f"{st.state if st else 'none'}: {st.reason if st else ''}; reset: {reply}"

    def cycle(self, timeout: float = 120.0) -> PlannerStatus:
        """One nominal feeding cycle started on planner/control; the planner's final status."""
        assert self.observer is not None and self.session is not None
        obs = self.observer
        self.wait(lambda: obs.safety is not None and obs.safety.state == "ok", 20, "the safety monitor's ok")
        self.wait(lambda: obs.planner is not None and obs.planner.state == "idle", 20, "an idle planner")
        reply = None
        for r in self.session.get(
            KEYS.planner_control, payload=PlannerCommand(command="start", cycles=1).encode(), timeout=QUERY_TIMEOUT_S
        ):
            if r.ok is not None:
                reply = decode_any(r.ok.payload.to_bytes())
        assert isinstance(reply, PlannerReply) and reply.ok, f"start refused: {reply}"
        final = self.wait(
            lambda: obs.planner is not None and obs.planner.state in ("done", "aborted", "fault") and obs.planner,
            timeout,
            "the feeding cycle's end",
        )
        assert isinstance(final, PlannerStatus)
        return final


def _judge_reply(case: Case, replies: list[zenoh.Reply]) -> str:
    """What a query's replies amount to: 'error' (reply_err with an ErrorReport with a reason), 'no', or a fault."""
    if len(replies) != 1:
        return f"{len(replies)} replies"
    reply = replies[0]
    if reply.err is not None:
        try:
            msg = decode_any(reply.err.payload.to_bytes())
        except FeedingError:
            return f"reply_err without an ErrorReport: {reply.err.payload.to_bytes()[:80]!r}"
        if not isinstance(msg, ErrorReport) or not msg.reason:
            return "reply_err without a reason"
        return "error"
    assert reply.ok is not None
    try:
        msg = decode_any(reply.ok.payload.to_bytes())
    except FeedingError as exc:
        return f"undecodable reply: {exc}"
    ok = getattr(msg, "ok", None)
    if ok is False:
        return "no"  # IkReply / PlannerReply / SafetyResetReply refusing
    if getattr(msg, "within_limits", None) is False:
        return "no"  # FkReply of joints outside the limits
    return f"accepted: {type(msg).__name__}"


def read_recording(path: Path, topics: set[str], after_ns: int) -> tuple[Counter[tuple[str, bytes]], int]:
    """One pass over a finished recording: (topic, digest) of every raw message on ``topics``, and how many
    messages were logged after ``after_ns`` (ns since the epoch)."""
    digests: Counter[tuple[str, bytes]] = Counter()
    after = 0
    for m in read_messages(path):
        if m.topic in topics:
            digests[(m.topic, hashlib.blake2b(m.data, digest_size=16).digest())] += 1
        after += m.log_time_ns > after_ns
    return digests, after


@dataclass
class Campaign:
    """A whole fuzz run: each target's result, what the safety monitor needed, the cycle after, the recording."""

    results: list[TargetResult] = field(default_factory=list)
    safety_after: str = ""
    cycle: PlannerStatus | None = None
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    missing_in_recording: dict[str, int] = field(default_factory=dict)  # target -> fuzz payloads not recorded
    recorded_after: int = 0  # messages the recording holds from after the fuzz (the cycle's)
    sim_states: Counter[str] = field(default_factory=Counter)  # the sim's own sim/status states during the fuzz
    safety_states: Counter[str] = field(default_factory=Counter)  # the monitor's own verdicts during the fuzz
    seconds: float = 0.0
    recording_error: str = ""  # the recording could not be read (not finished: the recorder was killed)

    def problems(self) -> list[str]:
        """Every assertion of the requirement that failed, in words (empty: all held)."""
        out = []
        for r in self.results:
            if not all(r.alive.values()):
                out.append(f"{r.target}: dead after it: {[n for n, a in r.alive.items() if not a]}")
            if r.displacement > ARM_TOLERANCE_RAD:
                out.append(f"{r.target}: the arm moved {r.displacement:.4f} rad")
            if r.published != r.expected:
                out.append(f"{r.target}: ErrorReports published {dict(r.published)}, owed {dict(r.expected)}")
            if r.bad_answers:
                out.append(f"{r.target}: wrong answers {dict(r.answers)}: {r.bad_answers[:3]}")
        if self.safety_states.get("tripped"):
            out.append(f"the fuzz tripped the safety monitor: {dict(self.safety_states)}")
        if self.sim_states.get("executing"):
            out.append(f"the sim executed a trajectory during the fuzz: {dict(self.sim_states)}")
        if self.cycle is None or self.cycle.state != "done":
            out.append(f"the nominal cycle after the fuzz did not complete: {self.cycle}")
        for name, code in self.exit_codes.items():
            if code != 0:
                out.append(f"{name} exited with {code} when stopped")
        for name, n in self.missing_in_recording.items():
            if n:
                out.append(f"{name}: {n} fuzz payloads are not in the recording")
        if self.recording_error:
            out.append(f"the recording cannot be read: {self.recording_error}")
        elif self.recorded_after == 0:
            out.append("the recording holds nothing from after the fuzz")
        return out


def run_campaign(
    logdir: Path,
    mcap: Path,
    *,
    per_key: int,
    seed: int,
    rate: float,
    speed: str = "1",
    names: list[str] | None = None,
    progress: Callable[[TargetResult], None] | None = None,
) -> Campaign:
    """Start the stack, fuzz every target (or ``names``), run a nominal cycle, stop, read the recording."""
    chosen = [t for t in TARGETS if not names or t.name in names]
    camp = Campaign()
    t0 = time.monotonic()
    fuzz_end_ns = 0
    stack = FuzzStack(logdir, mcap, speed=speed)
    try:
        stack.start()
        assert stack.observer is not None
        stack.observer.watch_arm()
        for target in chosen:
            result = stack.fuzz(target, per_key, seed=seed, rate=rate)
            camp.results.append(result)
            if progress is not None:
                progress(result)
        camp.sim_states = Counter(stack.observer.sim_states)
        camp.safety_states = Counter(stack.observer.safety_states)
        fuzz_end_ns, fuzz_end = time.time_ns(), time.monotonic()
        # The recorder writes the fuzz's backlog (10 MB payloads among it) before the cycle competes for the CPU.
        stack.wait(
            lambda: stack.observer is not None and stack.observer.recorder_caught_up(fuzz_end),
            120,
            "the recorder to write its backlog",
        )
        camp.safety_after = stack.reset_safety_if_needed()
        camp.cycle = stack.cycle()
    finally:
        camp.exit_codes = stack.stop()
    camp.seconds = time.monotonic() - t0
    put_targets = {r.target: r for r in camp.results if r.hashes}
    try:
        recorded, camp.recorded_after = read_recording(mcap, set(put_targets), fuzz_end_ns)
    except RecordingError as exc:
        camp.recording_error = str(exc)
        return camp
    for name, r in put_targets.items():
        camp.missing_in_recording[name] = sum(max(0, n - recorded[(name, h)]) for h, n in r.hashes.items())
    return camp
