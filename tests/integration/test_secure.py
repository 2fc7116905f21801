"""Secure mode over a real router: credentials gate the connection, the access-control policy gates every act.

The router runs ``feeding router --zenoh-config`` on a deployment from ``services.launcher.secure`` (TLS with
client certificates, a password per principal, the policy of ``services.launcher.policy``); the sim and the
safety service run as its clients with their own credentials. Each negative check is followed by an act that
is allowed and ordered after it (a later put on the same session, or a motion the sim executes only while its
gate stays open), so "it never arrived" is read off the bus, not off a timeout. With the router's access
control disabled the negative tests fail (checked by hand, docs/deployment.md). ``feeding demo`` runs such a
deployment by default: tests/integration/test_demo.py acts beside it with these helpers.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
    JointState,
    JointTrajectory,
    SafetyResetReply,
    SafetyStatus,
    SimStatus,
    TrajectoryPoint,
)
from services.launcher.policy import APP, OBSERVER, OPERATOR
from services.launcher.secure import Deployment, SecureSpec, generate
from tests.integration.conftest import wait_alive
from tests.support import REPO, Collector, ServiceProcess, config_with_stale_after, free_port, wait_for

pytestmark = pytest.mark.integration
KEYS = Keys()
# The monitor faults on joint states older than 0.1 s; on this shared 2-core machine the router's path was
# seen past that under load (test_multihost.py). These tests are about who may act, so the monitor allows 0.3 s.
STALE_AFTER_S = 0.3
STRANGERS = ("observer", "perception", APP, "stolen-password")  # authenticated, without the right to act or reset


def client_json(dep: Deployment, name: str) -> dict:
    """A principal's client config as a dict (the file is JSON behind a one-line comment)."""
    return json.loads(dep.client_config(name).read_text().split("\n", 1)[1])


def config_of(dep: Deployment, name: str) -> zenoh.Config:
    """A client config by principal, or 'stolen-password': the planner's user and password with the observer's
    certificate (a password alone does not make its holder the planner)."""
    if name != "stolen-password":
        return zenoh.Config.from_file(str(dep.client_config(name)))
    conf = zenoh.Config.from_file(str(dep.client_config(OBSERVER)))
    conf.insert_json5("transport/auth/usrpwd", json.dumps(client_json(dep, "planner")["transport"]["auth"]["usrpwd"]))
    return conf


def start_router(dep: Deployment, logdir: Path, name: str) -> ServiceProcess:
    proc = ServiceProcess("services.launcher", ["router", "--zenoh-config", str(dep.router_config)], logdir, name=name)
    wait_alive(proc, lambda: "router listening" in proc.log(), 30, "the secure router")
    return proc


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Deployment:
    return generate(tmp_path_factory.mktemp("secure") / "dep", SecureSpec(port=free_port()))


@pytest.fixture(scope="module")
def router(deployment: Deployment, logdir: Path) -> Iterator[ServiceProcess]:
    proc = start_router(deployment, logdir, "secure_router")
    try:
        yield proc
    finally:
        proc.stop()


@pytest.fixture(scope="module")
def sessions(deployment: Deployment, router: ServiceProcess) -> Iterator[dict[str, zenoh.Session]]:
    """One session per credential the tests act with (the observer watches; the others act)."""
    opened: dict[str, zenoh.Session] = {}
    try:
        for name in ("watch", "planner", OPERATOR, *STRANGERS):
            opened[name] = zenoh.open(config_of(deployment, OBSERVER if name == "watch" else name))
        yield opened
    finally:
        for s in opened.values():
            s.close()


@pytest.fixture(scope="module")
def stack(
    deployment: Deployment, router: ServiceProcess, sessions: dict[str, zenoh.Session], logdir: Path, tmp_path_factory
) -> Iterator[dict[str, Collector]]:
    """The sim (real time, gate armed) and the safety service, each a client with its own credential; the
    observer's collectors; returns once the sim executes a motion the planner's credential sends."""
    config = config_with_stale_after(tmp_path_factory.mktemp("safety_config"), STALE_AFTER_S)
    sim = ServiceProcess(
        "services.sim", ["--zenoh-config", str(deployment.client_config("sim")), "--speed", "1"], logdir, name="sim"
    )
    safety = ServiceProcess(
        "services.safety",
        ["--zenoh-config", str(deployment.client_config("safety")), "--config", str(config)],
        logdir,
        name="safety",
    )
    watch = sessions["watch"]
    cols = {
        "js": Collector(watch, KEYS.joint_states),
        "status": Collector(watch, KEYS.sim_status),
        "safety": Collector(watch, KEYS.safety_status),
    }
    try:
        wait_alive(sim, lambda: cols["js"].count() > 5, 60, "the sim's joint states at the observer")
        wait_alive(safety, lambda: any(getattr(m, "state", "") == "ok" for m in cols["safety"].snapshot()), 60, "ok")
        cols["procs"] = [sim, safety]  # type: ignore[assignment]
        move_allowed(cols, sessions["planner"], "warm-up")
        yield cols
    finally:
        for c in cols.values():
            if isinstance(c, Collector):
                c.close()
        safety.stop()
        sim.stop()


def latest_q(cols: dict[str, Collector]) -> np.ndarray:
    msg = cols["js"].last()
    assert isinstance(msg, JointState)
    return np.array(msg.position)


def trajectory(ident: str, q: np.ndarray, duration: float) -> JointTrajectory:
    return JointTrajectory(
        id=ident,
        source="test",
        phase="transport",
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(q), velocities=(0.0,) * 6, time_from_start=duration),),
    )


def statuses_since(cols: dict[str, Collector], n: int) -> list[SimStatus]:
    return [m for m in cols["status"].snapshot()[n:] if isinstance(m, SimStatus)]


def check_alive(cols: dict[str, Collector]) -> None:
    for proc in cols["procs"]:  # type: ignore[attr-defined]
        assert proc.alive(), f"{proc.name} exited:\n{proc.log()[-3000:]}"


def assert_one_more_reset(cols: dict[str, Collector], before: SafetyStatus) -> None:
    """The monitor's heartbeat comes to count exactly one granted reset more than ``before``."""
    n = cols["safety"].count()

    def counted() -> SafetyStatus | None:
        beats = [m for m in cols["safety"].snapshot()[n:] if isinstance(m, SafetyStatus)]
        return next((m for m in beats if m.resets != before.resets), None)

    after = wait_for(counted, 5, "a heartbeat counting the reset")
    assert after.resets == before.resets + 1


def move_allowed(cols: dict[str, Collector], planner: zenoh.Session, ident: str) -> None:
    """The planner's credential turns the base joint by 0.1 rad (back and forth); the sim executes it to the end.

    It is the sentinel of the negative tests: the sim runs it only while its gate is open (no forged heartbeat,
    no second monitor arrived), and a forged trajectory sent before it would have been executed first."""
    n = cols["status"].count()
    q = latest_q(cols)
    q[0] += 0.1 if q[0] < 0.0 else -0.1
    planner.put(KEYS.trajectory, trajectory(ident, q, 0.6).encode())

    def done() -> bool:
        check_alive(cols)
        mine = [s for s in statuses_since(cols, n) if s.trajectory_id == ident]
        assert not any(s.state in ("rejected", "holding") for s in mine), [s.reason for s in mine]
        return any(s.state == "idle" for s in mine)

    wait_for(done, 20, f"the sim executing {ident} to its end")


@pytest.mark.parametrize(
    "case", ["no password", "wrong password", "no certificate", "another deployment's certificate"]
)
def test_a_client_without_its_credentials_cannot_connect(
    deployment: Deployment, router: ServiceProcess, tmp_path: Path, case: str
) -> None:
    """zenoh.open fails without a password, with a wrong one, without a client certificate, or with a certificate
    another CA signed; the same config with the right credentials opens."""
    conf = config_of(deployment, OBSERVER)
    if case == "no password":
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": None, "password": None}))
    elif case == "wrong password":
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps("not-the-password"))
    elif case == "no certificate":
        conf.insert_json5("transport/link/tls/connect_certificate", "null")
        conf.insert_json5("transport/link/tls/connect_private_key", "null")
    else:
        other = generate(tmp_path / "other", SecureSpec(port=deployment.spec.port)).client_config(OBSERVER).parent
        conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(other / "cert.pem")))
        conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(other / "key.pem")))
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(conf)
    zenoh.open(config_of(deployment, OBSERVER)).close()


@pytest.mark.parametrize("case", ["no password", "wrong password"])
def test_without_tls_a_password_is_still_required(logdir: Path, tmp_path: Path, case: str) -> None:
    """A user/password deployment over plain tcp (--no-tls) refuses a client without or with a wrong password."""
    dep = generate(tmp_path / "plain", SecureSpec(port=free_port(), tls=False))
    proc = start_router(dep, logdir, f"plain_router_{case.replace(' ', '_')}")
    try:
        conf = config_of(dep, OBSERVER)
        if case == "no password":
            conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": None, "password": None}))
        else:
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps("not-the-password"))
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(conf)
        zenoh.open(config_of(dep, OBSERVER)).close()
    finally:
        proc.stop()


def test_puts_without_the_right_reach_no_subscriber(sessions: dict[str, zenoh.Session]) -> None:
    """The perception credential's puts on the arm's, the sim's, the safety service's and others' keys reach no
    '**' subscriber; its put on its own key, sent after them on the same session, does."""
    forbidden = [
        KEYS.trajectory,
        KEYS.safety_trajectory,
        KEYS.safety_status,
        KEYS.joint_states,
        KEYS.sim_status,
        KEYS.scene_command,
        KEYS.truth_head,
        KEYS.planner_status,
        KEYS.ik_status,
        KEYS.recorder_status,
        KEYS.errors("sim"),
    ]
    got: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes()))

    tap = sessions["watch"].declare_subscriber(KEYS.everything, on_sample)
    stranger = sessions["perception"]
    sentinel = KEYS.errors("perception")
    try:
        wait_for(lambda: stranger.put(sentinel, b"probe") or (sentinel, b"probe") in got, 10, "the tap declared")
        for key in forbidden:
            stranger.put(key, b"forged")
        stranger.put(sentinel, b"last")
        wait_for(lambda: (sentinel, b"last") in got, 10, "the stranger's last, allowed put")
    finally:
        tap.undeclare()
    with lock:
        forged = sorted({key for key, payload in got if payload == b"forged"})
    assert forged == []


@pytest.mark.parametrize("who", STRANGERS)
def test_a_client_without_the_right_cannot_move_the_arm(
    stack: dict[str, Collector], sessions: dict[str, zenoh.Session], who: str
) -> None:
    """A trajectory put on robot/trajectory (and on safety/trajectory) by an authenticated client without the right
    never reaches the sim: the planner's motion sent after it runs, and the arm moves only as the planner said."""
    n = stack["status"].count()
    q0 = latest_q(stack)
    forged = trajectory(f"forged-{who}", q0 + 0.3, 1.0)
    sessions[who].put(KEYS.trajectory, forged.encode())
    sessions[who].put(KEYS.safety_trajectory, forged.encode())
    move_allowed(stack, sessions["planner"], f"after-forged-{who}")
    assert not [s for s in statuses_since(stack, n) if s.trajectory_id.startswith("forged")]
    arm = np.abs(latest_q(stack)[1:] - q0[1:]).max()  # the planner's sentinel turns joint 0 only
    assert arm < 2e-3, f"joints 1-5 moved {arm:.4f} rad"


@pytest.mark.parametrize("who", STRANGERS)
def test_a_client_without_the_right_cannot_forge_a_heartbeat(
    stack: dict[str, Collector], sessions: dict[str, zenoh.Session], who: str
) -> None:
    """A forged ok heartbeat on safety/status and a forged safety/alive token never reach the sim: it does not
    hold (a stranger's heartbeat or a second monitor would), and the planner's next motion runs to its end."""
    real = stack["safety"].last()
    assert isinstance(real, SafetyStatus) and real.instance
    forged = dataclasses.replace(real, instance="4242-forged00", resets=real.resets + 100, seq=0)
    n = stack["status"].count()
    token = sessions[who].liveliness().declare_token(KEYS.safety_alive("4242-forged00"))
    try:
        for _ in range(3):
            sessions[who].put(KEYS.safety_status, forged.encode())
        move_allowed(stack, sessions["planner"], f"after-heartbeat-{who}")
        alive = [str(r.ok.key_expr) for r in sessions["watch"].liveliness().get(KEYS.safety_alive_any) if r.ok]
    finally:
        token.undeclare()
    assert not [s.reason for s in statuses_since(stack, n) if s.state == "holding"]
    assert alive == [KEYS.safety_alive(real.instance)]
    seen = {m.instance for m in stack["safety"].snapshot() if isinstance(m, SafetyStatus)}
    assert seen == {real.instance}, seen


def test_only_the_operator_can_reset(
    deployment: Deployment, stack: dict[str, Collector], sessions: dict[str, zenoh.Session]
) -> None:
    """A get on safety/reset by any other credential gets no grant and counts no reset, and a queryable a stranger
    declares there answers nobody; the operator's get is granted by the monitor and counts exactly one."""
    n = stack["safety"].count()
    wait_for(lambda: stack["safety"].count() > n, 5, "a heartbeat")
    before = stack["safety"].last()
    assert isinstance(before, SafetyStatus)
    # On a session of its own: a session answers its own gets locally, without the router.
    impostor_session = zenoh.open(config_of(deployment, "perception"))
    impostor = impostor_session.declare_queryable(
        KEYS.safety_reset,
        lambda q: q.reply(KEYS.safety_reset, SafetyResetReply(ok=True, state="ok", reason="forged").encode()),
    )
    try:
        for who in ("planner", *STRANGERS):
            replies = list(sessions[who].get(KEYS.safety_reset, timeout=2.0))
            assert not [r for r in replies if r.ok is not None], who
        replies = list(sessions[OPERATOR].get(KEYS.safety_reset, timeout=5.0))
    finally:
        impostor.undeclare()
        impostor_session.close()
    grants = [SafetyResetReply.decode(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
    assert len(grants) == 1 and grants[0].ok and grants[0].reason != "forged", grants
    assert_one_more_reset(stack, before)


def test_the_planner_and_the_safety_service_never_receive_ground_truth(
    deployment: Deployment, stack: dict[str, Collector], sessions: dict[str, zenoh.Session]
) -> None:
    """A session with the safety service's credential subscribed to sim/** gets the sim's status but none of its
    ground truth (sim/truth/**, published more often than the status), which the observer does get."""
    keys: list[str] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            keys.append(str(sample.key_expr))

    truth = Collector(sessions["watch"], KEYS.truth_head)
    session = zenoh.open(config_of(deployment, "safety"))
    sub = session.declare_subscriber(KEYS.space("sim"), on_sample)
    try:
        wait_for(lambda: keys.count(KEYS.sim_status) >= 10, 10, "ten sim statuses at the safety credential")
        wait_for(lambda: truth.count() >= 10, 10, "ground truth at the observer")
    finally:
        sub.undeclare()
        session.close()
        truth.close()
    with lock:
        assert not [k for k in keys if k.startswith(KEYS.truth_prefix)]


def run_health(config: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.launcher", "health", "--zenoh-config", str(config), *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )


def test_a_containers_health_check_works_with_its_own_credential(
    deployment: Deployment, stack: dict[str, Collector], tmp_path: Path
) -> None:
    """`feeding health --zenoh-config` with the sim's own credential sees sim/status (compose's check); with a wrong
    password it exits 2 saying to check the credentials."""
    ok = run_health(deployment.client_config("sim"), "--key", KEYS.sim_status)
    assert ok.returncode == 0 and "sim/status: ok" in ok.stdout, ok.stdout + ok.stderr
    conf = client_json(deployment, "sim")
    conf["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"
    bad = tmp_path / "bad.json5"
    bad.write_text(json.dumps(conf))
    bad.chmod(0o600)
    refused = run_health(bad, "--key", KEYS.sim_status)
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert "do the credentials and certificates in" in refused.stderr, refused.stderr


def test_the_feeding_app_stops_the_arm_and_resets_only_with_the_operators_password(
    deployment: Deployment, stack: dict[str, Collector], sessions: dict[str, zenoh.Session], logdir: Path
) -> None:
    """The feeding app on its own credential: its stop (robot/stop) holds the sim; a reset from the page is refused
    without the operator's password and with a wrong one (the router refuses the session), and granted by the
    monitor with the right one, which counts exactly one reset."""
    from websockets.sync.client import connect

    app = ServiceProcess(
        "services.app",
        [
            "--zenoh-config",
            str(deployment.client_config(APP)),
            "--operator-link",
            str(deployment.operator_link),
            "--port",
            "0",
            "--no-scene",
        ],
        logdir,
        name="secure_app",
    )
    try:
        wait_alive(app, lambda: "feeding app: open http://" in app.log(), 60, "the app's page")
        url = app.log().split("feeding app: open ", 1)[1].split()[0].replace("http://", "ws://") + "ws"
        with connect(url, open_timeout=10) as ws:
            hello = json.loads(ws.recv(timeout=10))
            assert hello["type"] == "hello" and hello["reset_needs_password"] is True

            def reply_to(ident: int) -> dict:
                def got() -> dict | None:
                    msg = json.loads(ws.recv(timeout=10))
                    return msg if msg["type"] == "reply" and msg["id"] == ident else None

                return wait_for(got, 20, f"the app's reply to command {ident}")

            n = stack["status"].count()
            ws.send(json.dumps({"type": "command", "id": 1, "do": "stop"}))
            wait_for(
                lambda: any(s.state == "holding" and s.trajectory_id == "stop:app" for s in statuses_since(stack, n)),
                10,
                "the sim holding on the app's stop",
            )
            assert reply_to(1)["ok"] is True
            before = stack["safety"].last()
            assert isinstance(before, SafetyStatus)
            ws.send(json.dumps({"type": "command", "id": 2, "do": "reset", "confirmed": True}))
            assert "needs the operator's password" in reply_to(2)["message"]
            ws.send(json.dumps({"type": "command", "id": 3, "do": "reset", "confirmed": True, "password": "guess"}))
            refused = reply_to(3)
            assert not refused["ok"] and "credential was refused" in refused["message"], refused
            password = client_json(deployment, OPERATOR)["transport"]["auth"]["usrpwd"]["password"]
            ws.send(json.dumps({"type": "command", "id": 4, "do": "reset", "confirmed": True, "password": password}))
            granted = reply_to(4)
            assert granted["ok"] is True, granted
        assert_one_more_reset(stack, before)
        assert "guess" not in app.log() and password not in app.log()
    finally:
        app.stop()
    move_allowed(stack, sessions["planner"], "after-the-app")  # the app's hold ends with the next motion


def test_a_router_without_its_config_says_to_generate_the_deployment(tmp_path: Path) -> None:
    """`feeding router --zenoh-config` on a missing file (compose's router before `feeding secure-config`) exits 2
    and names the command that writes it."""
    missing = tmp_path / "generated" / "router" / "router.json5"
    done = subprocess.run(
        [sys.executable, "-m", "services.launcher", "router", "--zenoh-config", str(missing)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert f"no router config at {missing}" in done.stderr, done.stderr
    assert "feeding secure-config docker/generated --compose" in done.stderr, done.stderr
