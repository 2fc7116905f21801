"""The IK service as a process, over real Zenoh: right answers, one-trip paths, honest failures."""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from common.config import load_config
from common.geometry import pose_errors, pose_to_se3
from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
    ErrorReport,
    FkReply,
    FkRequest,
    IkReply,
    IkRequest,
    IkStatus,
    JointState,
    decode_any,
)
from common.model import build_robot_model
from common.session import ik_answers
from tests.integration.conftest import wait_alive
from tests.support import Collector, ServiceProcess, wait_for

pytestmark = pytest.mark.integration
KEYS = Keys()
HOME = [-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]


@pytest.fixture(scope="module")
def ik(hub: str, logdir: Path) -> Iterator[ServiceProcess]:
    """The IK service alone, listening on the module's hub."""
    proc = ServiceProcess("services.ik", ["--listen", hub, "--no-connect"], logdir, name="ik")
    try:
        yield proc
    finally:
        proc.stop()


@pytest.fixture(scope="module")
def errors(bus: zenoh.Session) -> Iterator[Collector]:
    col = Collector(bus, KEYS.errors("ik"))
    try:
        yield col
    finally:
        col.close()


def query(bus: zenoh.Session, key: str, payload: bytes, timeout: float = 5.0) -> zenoh.Reply | None:
    """The first reply to one get, or None when nothing answered."""
    for reply in bus.get(key, payload=payload, timeout=timeout):
        return reply
    return None


def ask(bus: zenoh.Session, request: IkRequest | FkRequest, key: str | None = None) -> IkReply | FkReply:
    key = key or (KEYS.ik_fk if isinstance(request, FkRequest) else KEYS.ik_query)
    reply = query(bus, key, request.encode())
    assert reply is not None, "no reply"
    assert reply.ok is not None, f"reply_err: {reply.err.payload.to_bytes()!r}"  # type: ignore[union-attr]
    msg = decode_any(reply.ok.payload.to_bytes())
    assert isinstance(msg, (IkReply, FkReply))
    return msg


def rejected(bus: zenoh.Session, key: str, payload: bytes) -> ErrorReport:
    """The ErrorReport a rejected query is answered with (reply_err)."""
    reply = query(bus, key, payload)
    assert reply is not None and reply.err is not None, "expected reply_err"
    report = decode_any(reply.err.payload.to_bytes())
    assert isinstance(report, ErrorReport)
    return report


def wait_for_report(errors: Collector, reason: str, *, prefix: bool = False) -> None:
    """Wait until an ErrorReport with this reason (or prefix) has been published on ik/errors."""

    def seen() -> bool:
        for m in errors.snapshot():
            if isinstance(m, ErrorReport) and (m.reason.startswith(reason) if prefix else m.reason == reason):
                return True
        return False

    wait_for(seen, 5, f"ErrorReport {reason!r} on ik/errors")


@pytest.fixture(scope="module")
def ready(ik: ServiceProcess, bus: zenoh.Session, errors: Collector) -> ServiceProcess:
    """Wait (on a condition: an FK query answers) until the service serves."""

    def answers() -> bool:
        reply = query(bus, KEYS.ik_fk, FkRequest(positions=HOME).encode(), timeout=1.0)
        return reply is not None and reply.ok is not None

    wait_alive(ik, answers, 30, "ik/fk to answer")
    return ik


def test_fk_matches_the_shared_model(ready: ServiceProcess, bus: zenoh.Session) -> None:
    """ik/fk reports the tool pose the shared Pinocchio model computes."""
    robot = build_robot_model(load_config())
    reply = ask(bus, FkRequest(positions=HOME))
    assert isinstance(reply, FkReply) and reply.frame == "tool" and reply.within_limits
    expected = robot.frame_pose(robot.new_data(), HOME)
    assert np.allclose(reply.position, expected.translation, atol=1e-12)


def test_reachable_poses_over_zenoh(ready: ServiceProcess, bus: zenoh.Session) -> None:
    """40 random reachable poses, quaternion and rpy forms: all solved, every solution on target."""
    robot = build_robot_model(load_config())
    data = robot.new_data()
    rng = np.random.default_rng(11)
    for i in range(40):
        q = rng.uniform(robot.lower, robot.upper)
        fk = ask(bus, FkRequest(positions=q))
        assert isinstance(fk, FkReply)
        form = {"quaternion": fk.quaternion} if i % 2 else {"rpy": fk.rpy}
        reply = ask(bus, IkRequest(position=fk.position, seed_name="home", **form))  # type: ignore[arg-type]
        assert isinstance(reply, IkReply) and reply.ok, reply.message
        assert reply.positions is not None and reply.seed_used == "named:home"
        target = pose_to_se3(fk.position, quaternion=fk.quaternion)
        dp, dr = pose_errors(robot.frame_pose(data, reply.positions), target)
        assert dp <= 1e-4 and dr <= 1e-3


def test_a_60_pose_path_is_one_round_trip(ready: ServiceProcess, bus: zenoh.Session) -> None:
    """A 60-pose, 1 cm-step line from the plate seed comes back in one reply with small steps."""
    plate = ask(bus, FkRequest(positions=[-2.034, -0.978, 2.114, -1.136, -3.605, 1.571]))
    assert isinstance(plate, FkReply)
    start = np.array(plate.position)
    direction = np.array([0.14, -0.42, 0.2]) / np.linalg.norm([0.14, -0.42, 0.2])
    path = [{"position": list(start + 0.01 * i * direction), "rpy": [0.0, 0.0, 0.0]} for i in range(60)]
    t0 = time.perf_counter()
    reply = ask(bus, IkRequest(path=path, seed_name="plate"))
    elapsed = time.perf_counter() - t0
    assert isinstance(reply, IkReply) and reply.ok, reply.message
    assert len(reply.results) == 60 and all(r.ok for r in reply.results)
    assert 0 < reply.max_joint_step_rad < 0.1
    assert elapsed < 2.0  # one round trip, not 60


def test_unreachable_pose_is_ok_false_with_reason(ready: ServiceProcess, bus: zenoh.Session) -> None:
    """A pose 2 m away gets a normal reply: ok false, no positions, why."""
    reply = ask(bus, IkRequest(position=(2.0, 0.0, 0.3), rpy=(0.0, 0.0, 0.0)))
    assert isinstance(reply, IkReply) and not reply.ok and reply.positions is None
    assert reply.message.startswith("unreachable: the target is 2.0")


def test_nan_pose_gets_reply_err(ready: ServiceProcess, bus: zenoh.Session, errors: Collector) -> None:
    """A NaN position is refused with reply_err naming the field, and reported on ik/errors."""
    raw = msgpack.packb(
        {"type": "IkRequest", "v": 1, "data": {"position": [math.nan, 0.0, 0.3], "rpy": [0.0, 0.0, 0.0]}}
    )
    report = rejected(bus, KEYS.ik_query, raw)
    assert report.reason == "IkRequest.position[0]: expected a finite number, got nan"
    assert report.service == "ik" and report.key == KEYS.ik_query and report.received_bytes == len(raw)
    wait_for_report(errors, report.reason)


def test_malformed_payloads_get_reply_err(ready: ServiceProcess, bus: zenoh.Session, errors: Collector) -> None:
    """Garbage, a wrong message type and an unknown seed name each get reply_err with the reason."""
    assert rejected(bus, KEYS.ik_query, b"\xc1 not msgpack").reason.startswith("payload is not msgpack")
    state = JointState(stamp_ns=0, seq=0, name=JOINT_NAMES, position=HOME, velocity=[0.0] * 6, effort=[0.0] * 6)
    assert rejected(bus, KEYS.ik_query, state.encode()).reason == "expected a IkRequest message, got JointState"
    assert rejected(bus, KEYS.ik_fk, b"").reason.startswith("payload is not")
    unknown = IkRequest(position=(0.4, 0.0, 0.3), rpy=(0.0, 0.0, 0.0), seed_name="lap")
    reason = rejected(bus, KEYS.ik_query, unknown.encode()).reason
    assert reason == "IkRequest.seed_name: expected one of ['home', 'plate', 'mouth'] or '', got 'lap'"
    wait_for_report(errors, reason)


def test_default_seed_then_joint_states(ready: ServiceProcess, bus: zenoh.Session) -> None:
    """Without joint states the default seed is used and said so; then the latest joint state is."""
    request = IkRequest(position=(0.45, 0.1, 0.3), rpy=(0.0, 0.0, 0.0))
    reply = ask(bus, request)
    assert isinstance(reply, IkReply) and reply.seed_used == "default:home (no robot/joint_states yet)"
    mouth = [-3.876, -2.064, 2.533, -0.470, -5.447, 1.571]
    state = JointState(stamp_ns=1, seq=1, name=JOINT_NAMES, position=mouth, velocity=[0.0] * 6, effort=[0.0] * 6)
    bus.put(KEYS.joint_states, state.encode())

    def seeded_by_state() -> IkReply | None:
        r = ask(bus, request)
        return r if isinstance(r, IkReply) and r.seed_used == "joint_states" else None

    reply = wait_alive(ready, seeded_by_state, 10, "seed_used == joint_states")
    assert reply.ok and reply.positions is not None
    assert np.linalg.norm(np.array(reply.positions) - mouth) < 1.0  # the solution near the mouth seed


def test_bad_joint_state_is_reported(ready: ServiceProcess, bus: zenoh.Session, errors: Collector) -> None:
    """An undecodable robot/joint_states sample is reported on ik/errors, and the service goes on."""
    bus.put(KEYS.joint_states, b"junk")
    wait_for_report(errors, "malformed joint state ignored: payload is not msgpack", prefix=True)
    assert isinstance(ask(bus, FkRequest(positions=HOME)), FkReply)


def test_counters_on_ik_status(ready: ServiceProcess, bus: zenoh.Session) -> None:
    """ik/status counts one solved, one unsolved and one refused query exactly, right after they are answered."""
    status = Collector(bus, KEYS.ik_status)
    try:
        base = wait_for(status.last, 5, "a periodic ik/status")
        assert isinstance(base, IkStatus)
        ask(bus, IkRequest(position=(0.45, 0.1, 0.3), rpy=(0.0, 0.0, 0.0), seed_name="home"))
        ask(bus, IkRequest(position=(2.0, 0.0, 0.3), rpy=(0.0, 0.0, 0.0)))
        rejected(bus, KEYS.ik_query, b"\xc1 not msgpack")

        def counted() -> IkStatus | None:
            last = status.last()
            return last if isinstance(last, IkStatus) and last.calls >= base.calls + 3 else None

        last = wait_for(counted, 5, "ik/status counting the three queries")
        assert last.calls == base.calls + 3 and last.successes == base.successes + 1
        assert last.failures == base.failures + 2 and last.rejected == base.rejected + 1
        assert last.last_error.startswith("payload is not msgpack") and last.max_solve_ms > 0
    finally:
        status.close()


def test_the_health_check_asks_a_real_fk_query_and_causes_no_error(
    ready: ServiceProcess, hub: str, bus: zenoh.Session, errors: Collector
) -> None:
    """`feeding health --query ik/fk` (compose's IK check) and the planner's readiness probe send a valid FK
    request: ok, and no error about ik/fk on ik/errors; a queryable it has no probe for is refused with the known
    ones named."""
    import subprocess
    import sys

    def about_fk() -> list[ErrorReport]:
        return [e for e in errors.snapshot() if isinstance(e, ErrorReport) and e.key.endswith(KEYS.ik_fk)]

    before = len(about_fk())
    cmd = [sys.executable, "-m", "services.launcher", "health", "--connect", hub, "--timeout", "10"]
    ok = subprocess.run([*cmd, "--query", "ik/fk"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "ik/fk: ok" in ok.stdout, ok.stdout + ok.stderr
    unknown = subprocess.run([*cmd, "--query", "ik/query"], capture_output=True, text=True, timeout=60)
    assert unknown.returncode == 2 and "known queryables: ['ik/fk']" in unknown.stderr, unknown.stderr
    # The planner's and the demo's readiness probe (common.session.ik_answers): an answer, and no error either.
    assert ik_answers(bus, KEYS.ik_fk, 10.0)
    # errors are published as they happen: an FK round trip after the check orders them before this point
    ask(bus, FkRequest(positions=tuple(HOME)))
    assert len(about_fk()) == before, about_fk()[before:]


def test_service_survives_and_exits_cleanly(ready: ServiceProcess) -> None:
    """After all of the above the service is alive, and SIGINT ends it with exit code 0."""
    assert ready.alive()
    ready.signal(signal.SIGINT)
    ready.proc.wait(10)
    assert ready.proc.returncode == 0, ready.log()[-2000:]
    log = ready.log()
    assert "WARNING" in log and f"rejected input on {KEYS.ik_query}" in log
