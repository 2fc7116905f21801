"""docker/zenoh-router.json5's access control on a real router: the stack's keys pass, other keys do not."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from common.keys import Keys
from tests.integration.conftest import wait_alive
from tests.support import REPO, ServiceProcess, free_port, open_zenoh, wait_for

pytestmark = pytest.mark.integration

ROUTER_CONFIG = REPO / "docker" / "zenoh-router.json5"


def client(endpoint: str) -> zenoh.Session:
    return open_zenoh("client", connect=(endpoint,))


@pytest.fixture(scope="module")
def router(logdir: Path) -> Iterator[str]:
    """`feeding router` with the compose router's config, on a loopback port instead of 0.0.0.0:7447."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = ServiceProcess(
        "services.launcher",
        ["router", "--zenoh-config", str(ROUTER_CONFIG), "--listen", endpoint],
        logdir,
        name="acl_router",
    )
    try:
        wait_alive(proc, lambda: "router listening" in proc.log(), 30, "the router")
        yield endpoint
    finally:
        proc.stop()


def test_stack_keys_pass_and_other_keys_are_dropped(router: str) -> None:
    """Puts on the stack's keys (also namespaced) reach a '**' subscriber through the router; puts on other
    keys never do (each is sent before an allowed sentinel on the same session, so it would have arrived)."""
    keys, ns = Keys(), Keys("bed3")
    allowed = [keys.trajectory, keys.sim_status, keys.recorder_status, keys.errors("viz"), ns.joint_states]
    denied = ["foo/bar", "robotics/x", "simulator/status", "@/router/x"]
    got: list[str] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            got.append(str(sample.key_expr))

    pub, sub = client(router), client(router)
    try:
        tap = sub.declare_subscriber(keys.everything, on_sample)  # what the recorder does
        sentinel = keys.join("sim/status")
        wait_for(lambda: pub.put(sentinel, b"probe") or sentinel in got, 10, "the subscription through the router")
        for key in denied + allowed:
            pub.put(key, b"x")
        pub.put(keys.planner_status, b"last")
        wait_for(lambda: keys.planner_status in got, 10, "the last allowed put")
        with lock:
            seen = set(got)
        assert set(allowed) <= seen, sorted(seen)
        assert not seen & set(denied), sorted(seen & set(denied))
        tap.undeclare()
    finally:
        pub.close()
        sub.close()


def test_queryables_and_liveliness_of_the_stack_work_through_the_router(router: str) -> None:
    """A queryable on ik/fk answers a client's get, and a safety liveliness token is seen, with the ACL on;
    a queryable outside the key space is never reached."""
    keys = Keys()
    server, asker = client(router), client(router)
    try:
        fk = server.declare_queryable(keys.ik_fk, lambda q: q.reply(keys.ik_fk, b"pong"))
        other = server.declare_queryable("foo/fk", lambda q: q.reply("foo/fk", b"pong"))
        token = server.liveliness().declare_token(keys.safety_alive("acltest"))
        answers = wait_for(
            lambda: [r.ok.payload.to_bytes() for r in asker.get(keys.ik_fk, timeout=1.0) if r.ok is not None],
            10,
            "ik/fk through the router",
        )
        assert answers == [b"pong"]
        assert not list(asker.get("foo/fk", timeout=1.0))
        alive = wait_for(
            lambda: [str(r.ok.key_expr) for r in asker.liveliness().get(keys.safety_alive_any, timeout=1.0) if r.ok],
            10,
            "the safety token",
        )
        assert alive == [keys.safety_alive("acltest")]
        token.undeclare()
        fk.undeclare()
        other.undeclare()
    finally:
        server.close()
        asker.close()
