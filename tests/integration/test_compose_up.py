"""`docker compose up` for real: docker/compose.yaml under podman, a feeding cycle in containers, a hold without
the safety container, and nothing left behind.

The engine and every image come from Debian and PyPI packages (tests/containers.py): podman with runc, a Debian
base image made with mmdebstrap, the stack's image built from docker/Dockerfile on it; the router is the stack's
own `feeding router`. The stack runs in secure mode with fresh credentials; the test watches it from the host,
through the router's published port, with the observer credential, and acts with the operator's.

Select it with ``-m compose``; it skips when podman is missing, except under .ci/run (FEEDING_CI=1), where it fails.
"""

from __future__ import annotations

import json
import os
import time
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from common.config import DEFAULT_CONFIG
from common.keys import Keys
from common.messages import JointState, PlannerCommand, PlannerReply, PlannerStatus, SafetyResetReply, SimStatus
from common.recording.files import recording_info
from services.launcher.__main__ import COMPOSE_UID, main
from services.launcher.policy import OBSERVER, OPERATOR
from services.planner.task import load_planner_config
from tests import containers
from tests.support import Collector, free_port, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.compose]
KEYS = Keys()
SERVICES = ("zenoh", "sim", "ik", "perception", "safety", "planner", "recorder")
STILL_RAD = 2e-3  # the arm holds: no joint moves more than this over the window after the hold
STILL_WINDOW_S = 1.0  # of sim time (the sim runs at real time in compose)
ATTEMPTS = 4  # cycles started before one gets where it should (run_cycle)
# In the planner's abort reason when a fail-safe timing rule fired: the monitor's stale inputs or its own stall,
# the sim's watchdog on late heartbeats. On a loaded machine those are the stack's reaction to a scheduling stall.
STALLS = ("stale", "stalled", "heartbeat lost")


def require_engine() -> None:
    why = containers.missing()
    if not why:
        return
    if os.environ.get(containers.CI_ENV):
        pytest.fail(f"{containers.CI_ENV} is set (.ci/run) and the compose test cannot run: {why}")
    pytest.skip(why)


def tool_config(generated: Path, principal: str, port: int) -> zenoh.Config:
    """The operator's or observer's credential, pointed at the router's port as published on this host."""
    conf = zenoh.Config.from_file(str(generated / principal / "zenoh.json5"))
    conf.insert_json5("connect/endpoints", json.dumps([f"tls/localhost:{port}"]))
    return conf


def open_when_up(conf: zenoh.Config, timeout: float) -> zenoh.Session:
    """A session to the router, once it listens (a client finds no router before: zenoh.open raises)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)  # poll: the next attempt is the condition


def planner(operator: zenoh.Session, command: str, cycles: int = 0) -> PlannerReply | None:
    replies = operator.get(
        KEYS.planner_control, payload=PlannerCommand(command=command, cycles=cycles).encode(), timeout=3.0
    )
    for r in replies:
        if r.ok is not None:
            return PlannerReply.decode(r.ok.payload.to_bytes())
    return None


def since(col: Collector, n: int, kind: type) -> list[Any]:
    return [m for m in col.snapshot()[n:] if isinstance(m, kind)]


def run_cycle(
    operator: zenoh.Session,
    cols: dict[str, Collector],
    until: Callable[[int, int], Any],
    timeout: float,
    what: str,
    stalls: list[str],
) -> Any:
    """Start a cycle and wait until ``until(n_planner, n_sim)`` (counts of statuses before the start) holds.

    A cycle that aborts on a timing rule (STALLS) met a scheduling stall on this shared 2-core machine (the
    containers run at normal priority here: no SCHED_FIFO, no nice -5), the fail-safe reaction at the wrong moment:
    its reason goes to ``stalls``, the operator resets the monitor and starts again, up to ATTEMPTS. Any other abort
    (a trip, a rejected trajectory, an IK failure) fails the test."""
    for _ in range(ATTEMPTS):
        n_planner, n_sim = cols["planner"].count(), cols["sim"].count()
        reply = wait_for(lambda: start(operator, stalls), 60, "the planner accepting a start", interval=0.5)
        assert reply.state == "running", reply

        def outcome(n_planner: int = n_planner, n_sim: int = n_sim) -> tuple[str, Any] | None:
            if hit := until(n_planner, n_sim):
                return "hit", hit
            aborted = next((s for s in since(cols["planner"], n_planner, PlannerStatus) if s.state == "aborted"), None)
            return ("aborted", aborted) if aborted is not None else None

        kind, got = wait_for(outcome, timeout, what)
        if kind == "hit":
            return got
        assert any(w in got.reason for w in STALLS), f"the cycle aborted: {got.reason}"
        stalls.append(got.reason)
        print(f"the cycle aborted on a stall (reset, start again): {got.reason}")
        wait_for(lambda: reset_granted(operator), 60, "a granted safety/reset")
    raise AssertionError(f"{ATTEMPTS} attempts, each aborted by a timing rule: {stalls}")


def start(operator: zenoh.Session, stalls: list[str]) -> PlannerReply | None:
    """A start of one cycle, once the planner accepts it. Refused because the monitor reports a trip or a fault
    (a stall since the last start, or in its first seconds: the containers' imports load the machine), the operator
    asks for a reset first, as a person would."""
    reply = planner(operator, "start", 1)
    if reply is not None and not reply.ok and "reset it" in reply.message:
        if reset_granted(operator):
            stalls.append(f"refused start, then reset: {reply.message}")
        return None
    return reply if reply is not None and reply.ok else None


def reset_granted(operator: zenoh.Session) -> bool:
    for r in operator.get(KEYS.safety_reset, timeout=3.0):
        if r.ok is not None and SafetyResetReply.decode(r.ok.payload.to_bytes()).ok:
            return True
    return False


def podman_ps(compose: containers.Compose) -> str:
    """Each container's name and status, health included where podman runs the checks."""
    out = containers.podman(
        "ps",
        "--filter",
        f"label=io.podman.compose.project={compose.project}",
        "--format",
        "{{.Names}} {{.Status}}",
        timeout=60,
    )
    return out.stdout


@contextmanager
def stack_up(compose: containers.Compose, timings: dict[str, float]) -> Iterator[None]:
    """podman-compose up -d; down at exit, whatever happened, and then no container or network of it is left."""
    try:
        t0 = time.monotonic()
        compose.run("up", "-d", "--no-build", timeout=300)
        timings["up_s"] = time.monotonic() - t0
        yield
    except BaseException:
        print(compose.logs())
        raise
    finally:
        t0 = time.monotonic()
        compose.run("down", timeout=300, check=False)
        timings["down_s"] = time.monotonic() - t0
        print("compose test timings (s):", json.dumps({k: round(v, 1) for k, v in timings.items()}))
        left = [c.get("Names") for c in compose.containers()], compose.networks()
        assert left == ([], []), f"left behind by podman-compose down: {left}"


def test_compose_stack_feeds_in_containers_and_holds_when_the_safety_container_stops(
    tmp_path: Path,
    record_property: Callable[[str, object], None],
) -> None:
    """The stack's image builds from Debian and PyPI packages; compose brings up the router and the six services in
    secure mode; a feeding cycle runs to 'done'; the next cycle is under way when the safety container stops, and the
    sim holds (sim/status 'holding', the arm still); down leaves nothing; the recorder's MCAP holds the cycle."""
    require_engine()
    timings: dict[str, float] = {}
    timings["base_s"] = containers.build_base(timeout=600)
    timings["image_s"], _ = containers.build_image(timeout=900)

    generated, runs = tmp_path / "generated", tmp_path / "runs"
    assert main(["secure-config", str(generated), "--compose"]) == 0
    runs.mkdir()
    os.chown(runs, COMPOSE_UID, -1)  # the recorder runs as the image's user
    port = free_port()
    compose = containers.Compose(
        project=f"feeding-test-{uuid.uuid4().hex[:8]}",
        env={"FEEDING_GENERATED": str(generated), "FEEDING_RUNS": str(runs), "FEEDING_ROUTER_PORT": str(port)},
    )
    with stack_up(compose, timings):
        t_up = time.monotonic()
        watch = open_when_up(tool_config(generated, OBSERVER, port), 60)
        operator = zenoh.open(tool_config(generated, OPERATOR, port))
        cols = {
            name: Collector(watch, key)
            for name, key in (
                ("js", KEYS.joint_states),
                ("sim", KEYS.sim_status),
                ("safety", KEYS.safety_status),
                ("planner", KEYS.planner_status),
            )
        }
        try:
            assert {s: compose.state(s) for s in SERVICES} == dict.fromkeys(SERVICES, "running")
            wait_for(
                lambda: (
                    any(getattr(m, "state", "") == "ok" for m in cols["safety"].snapshot())
                    and cols["planner"].count() > 0
                    and cols["js"].count() > 0
                ),
                120,
                "the safety monitor's ok, the planner's status and joint states, seen from the host",
            )
            timings["ready_s"] = time.monotonic() - t_up
            print(podman_ps(compose))

            # A whole cycle, through the router, from the host.
            stalls: list[str] = []
            t0 = time.monotonic()

            def cycle_done(n_planner: int, n_sim: int) -> PlannerStatus | None:
                return next((s for s in since(cols["planner"], n_planner, PlannerStatus) if s.state == "done"), None)

            end = run_cycle(operator, cols, cycle_done, 240, "the feeding cycle done", stalls)
            timings["cycle_s"] = time.monotonic() - t0
            waypoints = len(load_planner_config(DEFAULT_CONFIG).waypoints)
            assert end.reached == waypoints, f"{end.reached} of {waypoints} waypoints reached"

            # The next cycle, under way: stop the safety container, and the sim holds on its own.
            def moving(n_planner: int, n_sim: int) -> SimStatus | None:
                return next(
                    (
                        s
                        for s in since(cols["sim"], n_sim, SimStatus)
                        if s.state == "executing" and s.trajectory_id.startswith("planner") and s.progress >= 0.2
                    ),
                    None,
                )

            mid = run_cycle(operator, cols, moving, 60, "the next cycle's first segment 20 % done", stalls)
            record_property("aborted_attempts", stalls)
            n_sim = cols["sim"].count()
            t_stop = time.monotonic()
            stopper = ThreadPoolExecutor(1)  # podman-compose stop returns once the container exited: watch meanwhile
            stopped = stopper.submit(compose.run, "stop", "safety", timeout=60)

            def holding() -> SimStatus | None:
                return next((s for s in since(cols["sim"], n_sim, SimStatus) if s.state == "holding"), None)

            hold = wait_for(holding, 15, "the sim holding once the safety container stops")
            timings["hold_after_stop_s"] = time.monotonic() - t_stop
            stopped.result(timeout=60)
            stopper.shutdown()
            timings["stop_safety_s"] = time.monotonic() - t_stop
            print(f"the sim held {timings['hold_after_stop_s']:.2f} s after `stop safety` began: {hold.reason}")
            print("safety's last log lines:\n" + compose.log("safety", 6))
            print("sim's last log lines:\n" + compose.log("sim", 6))
            assert compose.state("safety") == "exited"
            record_property("hold_reason", hold.reason)
            record_property("held_mid_segment", f"{mid.waypoint} at {mid.progress:.2f}")

            # Still: over a window of joint states after the hold, nothing moves.
            n_js = cols["js"].count()

            def window() -> list[JointState] | None:
                js = since(cols["js"], n_js, JointState)
                return js if js and (js[-1].stamp_ns - js[0].stamp_ns) / 1e9 >= STILL_WINDOW_S else None

            js = wait_for(window, 10 + STILL_WINDOW_S, f"{STILL_WINDOW_S} s of joint states after the hold")
            q = np.array([m.position for m in js])
            drift = float(np.abs(q - q[0]).max())
            assert drift < STILL_RAD, f"the arm moved {drift:.4f} rad after the hold"
            record_property("drift_after_hold_rad", drift)
            assert compose.state("sim") == "running"
        finally:
            for c in cols.values():
                c.close()
            operator.close()
            watch.close()

    # The recorder finished its file at `down` (SIGINT): the cycle is in it, from inside the containers.
    (mcap,) = runs.glob("*/run.mcap")
    info = recording_info(mcap)
    assert {KEYS.joint_states, KEYS.planner_status, KEYS.safety_status, KEYS.sim_status} <= set(info.raw_topics)
    record_property("recording_messages", info.message_count)
    for name, value in timings.items():
        record_property(name, round(value, 1))
