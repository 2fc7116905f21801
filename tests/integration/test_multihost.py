"""The routed topology on one machine: router, sim host and controller host in separate network namespaces."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common.keys import Keys
from common.messages import (
    JOINT_NAMES,
    JointState,
    JointTrajectory,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    SafetyResetReply,
    SafetyStatus,
    SimStatus,
    TrajectoryPoint,
    decode_any,
)
from common.session import fk_probe
from tests import netns
from tests.bus_agent import Agent
from tests.integration.conftest import wait_alive
from tests.support import REPO, ServiceProcess, config_with_stale_after, wait_for

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(bool(netns.available()), reason=netns.available() or "namespaces available"),
]
KEYS = Keys()


def health(topo: netns.Topology, key: str, timeout: float = 2.0) -> bool:
    """`feeding health` run on the controller host, through the router."""
    cmd = [
        *topo.exec_prefix(topo.ctl),
        sys.executable,
        "-m",
        "services.launcher",
        "health",
        "--mode",
        "client",
        "--connect",
        f"tcp/{topo.router_ctl_ip}:7447",
        "--key",
        key,
        "--timeout",
        str(timeout),
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO).returncode == 0


def test_sim_status_crosses_hosts_through_the_router_and_stops_with_the_link(tmp_path: Path) -> None:
    """The controller host sees the sim host's status only through the router; cutting the sim
    host's link stops it, restoring the link brings it back."""
    with netns.topology() as topo:
        router = ServiceProcess(
            "services.launcher",
            ["router", "--listen", "tcp/0.0.0.0:7447"],
            tmp_path,
            name="router",
            prefix=topo.exec_prefix(topo.router),
        )
        # A Zenoh client that finds no router at start exits: start the sim once the router listens.
        wait_alive(router, lambda: "zenoh router listening" in router.log(), 60, "the router listening")
        sim = ServiceProcess(
            "services.sim",
            ["--mode", "client", "--connect", f"tcp/{topo.router_sim_ip}:7447", "--speed", "2"],
            tmp_path,
            name="sim",
            prefix=topo.exec_prefix(topo.sim),
        )
        try:
            wait_alive(sim, lambda: router.alive() and health(topo, "sim/status"), 60, "sim/status on the controller")
            topo.set_sim_link(up=False)
            assert not health(topo, "sim/status", timeout=1.5)
            topo.set_sim_link(up=True)
            wait_for(lambda: health(topo, "sim/status"), 60, "sim/status after the link is back")
        finally:
            sim.stop()
            router.stop()


# -- the feeding cycle across hosts: cut the sim host off mid-motion, hold, restore, reset, resume

HOLD_BUDGET_S = 0.25  # issue #7 (and #5): the sim holds within 250 ms of wall time
SIM_LOCAL_PORT = 7448  # the sim's loopback listener inside the sim host, for the local observer only
ROUTER_CONFIG = "docker/zenoh-router.json5"  # the compose router's config, access control included
# The safety monitor faults on joint_states older than [safety] stale_after_s (0.1 s). On this shared
# 2-core machine, with other suites running, joint_states through the router were seen 102 and 139 ms
# apart before any cut, which aborted the cycle before the test could cut the link. This test is about the
# sim's own watchdog (200 ms, unchanged) and the latched fault after the cut, which lasts far longer, so
# the monitor here allows 0.3 s.
SAFETY_STALE_AFTER_S = 0.3
PRE_CUT_ATTEMPTS = 3


def safety_config(tmp_path: Path) -> Path:
    """config/feeding.toml with the monitor's stale_after_s raised to SAFETY_STALE_AFTER_S."""
    return config_with_stale_after(tmp_path, SAFETY_STALE_AFTER_S)


def planner_reply(agent: Agent, command: str) -> PlannerReply:
    replies = agent.get(KEYS.planner_control, PlannerCommand(command=command).encode(), timeout=2.0)
    assert replies, f"no reply from planner/control to {command}"
    msg = decode_any(replies[0])
    assert isinstance(msg, PlannerReply)
    return msg


def sim_status_since(agent: Agent, t0: float, pred: Callable[[SimStatus], bool]) -> tuple[float, SimStatus] | None:
    return next(((t, m) for t, m in agent.since(t0, KEYS.sim_status) if isinstance(m, SimStatus) and pred(m)), None)


def planner_status_since(agent: Agent, t0: float, pred: Callable[[PlannerStatus], bool]) -> PlannerStatus | None:
    return next((m for _, m in agent.since(t0, KEYS.planner_status) if isinstance(m, PlannerStatus) and pred(m)), None)


def latest_q(agent: Agent) -> np.ndarray:
    msg = agent.last(KEYS.joint_states)
    assert isinstance(msg, JointState), "no joint_states on the controller host"
    return np.array(msg.position)


def js_after(agent: Agent, stamp_ns: int) -> JointState | None:
    """The latest joint state, if its (sim time) stamp is at or after ``stamp_ns``."""
    msg = agent.last(KEYS.joint_states)
    return msg if isinstance(msg, JointState) and msg.stamp_ns >= stamp_ns else None


def send(agent: Agent, ident: str, q: np.ndarray, duration: float, phase: str = "transport") -> None:
    point = TrajectoryPoint(positions=tuple(q), velocities=(0.0,) * 6, time_from_start=duration)
    traj = JointTrajectory(id=ident, source="test", phase=phase, joint_names=JOINT_NAMES, points=(point,))
    agent.put(KEYS.trajectory, traj)


def probe(ctl: Agent, procs: list[ServiceProcess | Agent]) -> SimStatus:
    """Send a no-motion trajectory from the controller host; the sim's status naming it."""
    ident = f"probe-{time.monotonic_ns()}"  # never an id the sim or the monitor has seen
    t0 = time.monotonic()
    send(ctl, ident, latest_q(ctl), 0.05, phase="none")
    _, st = wait_all(procs, lambda: sim_status_since(ctl, t0, lambda s: s.trajectory_id == ident), 10, ident)
    return st  # type: ignore[no-any-return]


def wait_gate_open(ctl: Agent, procs: list[ServiceProcess | Agent], timeout: float = 30.0) -> None:
    """Until the sim accepts a no-motion probe from the controller host: its safety gate is open."""

    def accepted() -> bool:
        st = probe(ctl, procs)
        assert st.state != "rejected" or "safety gate" in st.reason, st.reason
        return st.state != "rejected"

    wait_all(procs, accepted, timeout, "the sim's safety gate accepting a probe")


def wait_all(procs: list[ServiceProcess | Agent], predicate: Callable[[], Any], timeout: float, what: str) -> Any:
    """wait_for that fails at once, with the log, if any of the services died."""

    def check() -> Any:
        for p in procs:
            if isinstance(p, Agent):
                if not p.alive():
                    raise AssertionError(f"agent {p.name} exited with {p.proc.returncode}:\n{p.log()[-3000:]}")
                continue
            if not p.alive():
                raise AssertionError(f"{p.name} exited with {p.proc.returncode}:\n{p.log()[-3000:]}")
        return predicate()

    return wait_for(check, timeout, what)


def steady(agent: Agent, since: float, *, window: float, max_gap: float) -> bool:
    """The safety heartbeat has arrived at most ``max_gap`` s apart, and ok, for the last ``window`` s."""
    beats = [(t, m) for t, m in agent.since(since, KEYS.safety_status) if isinstance(m, SafetyStatus)]
    now = time.monotonic()
    if not beats or now - beats[-1][0] > max_gap:
        return False
    start = beats[0][0]
    for (a, _), (b, m) in zip(beats, beats[1:], strict=False):
        if b - a > max_gap or m.state != "ok":
            start = b
    return now - start >= window


def granted_reset(agent: Agent) -> SafetyResetReply | None:
    got = agent.get(KEYS.safety_reset, timeout=5.0)
    reply = SafetyResetReply.decode(got[0]) if got else None
    return reply if reply is not None and reply.ok else None


def start_cycle_until_mid_motion(
    ctl: Agent, on_sim: Agent, procs: list[ServiceProcess | Agent], restart_safety: Callable[[], None]
) -> SimStatus:
    """Start a cycle and wait until the sim, seen on its own host, is 10 % into the segment to safe_height.

    Up to PRE_CUT_ATTEMPTS: on this shared 2-core machine a scheduling stall before the cut can make the
    sim's watchdog or the monitor hold on their own (the very reaction under test, at the wrong moment);
    then the monitor is reset (and restarted, if the sim's gate asks for it: a watchdog hold while the
    monitor stayed ok), the cycle started again, and the stall printed."""
    stalls: list[str] = []
    for _ in range(PRE_CUT_ATTEMPTS):
        t0 = time.monotonic()

        def settled(t0: float = t0) -> bool:
            return steady(ctl, t0, window=1.0, max_gap=0.1)

        wait_all(procs, settled, 30, "1 s of steady heartbeats")
        t_start = time.monotonic()
        reply = wait_all(procs, lambda: (r := planner_reply(ctl, "start")).ok and r, 10, "the planner starting")
        assert reply.state == "running", reply

        def outcome(t_start: float = t_start) -> tuple[str, Any] | None:
            hit = sim_status_since(
                on_sim,
                t_start,
                lambda s: s.state == "executing" and s.waypoint == "safe_height" and s.progress >= 0.1,
            )
            if hit is not None:
                return "moving", hit[1]
            aborted = planner_status_since(ctl, t_start, lambda s: s.state == "aborted")
            return ("aborted", aborted) if aborted is not None else None

        kind, what = wait_all(procs, outcome, 60, "the sim 10 % into the segment to safe_height")
        if kind == "moving":
            return what  # type: ignore[no-any-return]
        stalls.append(what.reason)
        print(f"before the cut, the cycle stopped on its own (a stall on this machine?): {what.reason}")
        wait_all(procs, lambda: granted_reset(ctl), 20, "a reset after the stall")
        st = probe(ctl, procs)
        if st.state == "rejected" and "restart feeding-safety" in st.reason:
            restart_safety()
        wait_gate_open(ctl, procs)
    raise AssertionError(f"no attempt reached mid-motion; the cycle stopped each time: {stalls}")


def test_feeding_cycle_across_hosts_holds_when_the_sim_host_is_cut_off_and_resumes_after_reset(
    tmp_path: Path,
    record_property,  # type: ignore[no-untyped-def]
) -> None:
    """Router, sim host and controller host (ik, safety, planner) in separate namespaces: the cycle runs
    through the router (with the compose router's access control); cutting the sim host's link mid-motion
    makes the sim hold within 250 ms, saying why; with the link back the arm stays still and the planner
    refuses to start until a safety/reset, after which the cycle runs again."""
    with netns.topology() as topo:
        ctl_hub = f"tcp/{topo.router_ctl_ip}:7447"
        on_ctl = topo.exec_prefix(topo.ctl)
        router = ServiceProcess(
            "services.launcher",
            ["router", "--zenoh-config", ROUTER_CONFIG],
            tmp_path,
            name="router",
            prefix=topo.exec_prefix(topo.router),
        )
        # The sim is a peer (not a client) only so that a local observer can attach to it on the sim host's
        # loopback: a Zenoh client neither listens nor routes. Its only link off the host is the router's.
        sim = ServiceProcess(
            "services.sim",
            ["--mode", "peer", "--connect", f"tcp/{topo.router_sim_ip}:7447"]
            + ["--listen", f"tcp/127.0.0.1:{SIM_LOCAL_PORT}", "--speed", "1", "--require-safety"],
            tmp_path,
            name="sim",
            prefix=topo.exec_prefix(topo.sim),
        )
        client = ["--mode", "client", "--connect", ctl_hub]
        services: list[ServiceProcess | Agent] = [router, sim]
        agents: list[Agent] = []
        try:
            ik = ServiceProcess("services.ik", client, tmp_path, name="ik", prefix=on_ctl)
            safety_args = [*client, "--config", str(safety_config(tmp_path))]
            safety = ServiceProcess("services.safety", safety_args, tmp_path, name="safety", prefix=on_ctl)

            def restart_safety() -> None:
                i = services.index(next(p for p in services if getattr(p, "name", "").startswith("safety")))
                old = services[i]
                assert isinstance(old, ServiceProcess)
                old.stop()
                services[i] = ServiceProcess(
                    "services.safety", safety_args, tmp_path, name=f"safety_{time.monotonic_ns()}", prefix=on_ctl
                )
                t0 = time.monotonic()
                wait_all(services, lambda: steady(ctl, t0, window=0.5, max_gap=0.1), 60, "the restarted monitor ok")

            planner = ServiceProcess("services.planner", client, tmp_path, name="planner", prefix=on_ctl)
            services += [ik, safety, planner]
            on_sim = Agent(
                topo.exec_prefix(topo.sim),
                f"tcp/127.0.0.1:{SIM_LOCAL_PORT}",
                [KEYS.sim_status],
                tmp_path,
                "observer_sim_host",
            )
            agents.append(on_sim)
            services.append(on_sim)
            wait_all(services, on_sim.ready.is_set, 60, "the observer on the sim host")
            ctl = Agent(
                on_ctl,
                ctl_hub,
                [KEYS.sim_status, KEYS.planner_status, KEYS.safety_status, f"{KEYS.joint_states}=25"],
                tmp_path,
                "observer_controller_host",
            )
            agents.append(ctl)
            services.append(ctl)

            # 1. The stack is up across hosts: the sim's state and the safety heartbeat meet on the controller.
            wait_all(services, lambda: ctl.last(KEYS.joint_states), 90, "joint_states on the controller host")
            wait_all(
                services,
                lambda: isinstance(m := ctl.last(KEYS.safety_status), SafetyStatus) and m.state == "ok",
                60,
                "safety ok on the controller host",
            )
            wait_all(
                services,
                lambda: ctl.get(KEYS.planner_control, PlannerCommand(command="status").encode()),
                60,
                "planner/control",
            )
            wait_all(services, lambda: any(ctl.get_all(KEYS.ik_fk, fk_probe(), timeout=1.0)), 60, "the IK service")
            wait_gate_open(ctl, services)

            # 2. A feeding cycle through the router: the planner (controller host) commands the sim (sim host).
            moving = start_cycle_until_mid_motion(ctl, on_sim, services, restart_safety)
            assert moving.trajectory_id.startswith("planner-"), moving.trajectory_id

            # 3. Cut the sim host off mid-motion: the sim holds on its own, within 250 ms, and says why.
            t_cut = time.monotonic()  # before the cut: the figure includes the time `ip` takes
            topo.set_sim_link(up=False)
            t_hold, held = wait_for(
                lambda: sim_status_since(on_sim, t_cut, lambda s: s.state == "holding"), 5, "the sim holding"
            )
            hold_ms = 1000 * (t_hold - t_cut)
            record_property("hold_after_cut_ms", round(hold_ms, 1))
            print(f"sim held {hold_ms:.0f} ms after the link cut: {held.reason}")
            assert "heartbeat lost" in held.reason and held.trajectory_id == "watchdog", held
            assert t_hold - t_cut < HOLD_BUDGET_S, f"held {hold_ms:.0f} ms after the cut ({held.reason})"
            # The controller notices too: joint_states stop, the safety monitor faults, the planner aborts.
            aborted = wait_all(
                services,
                lambda: planner_status_since(ctl, t_cut, lambda s: s.state == "aborted"),
                10,
                "the planner aborting",
            )
            assert aborted.reason.startswith("safety"), aborted.reason

            # 4. The link comes back: no motion until a reset (the sim's gate is latched, the planner refuses).
            t_back = time.monotonic()
            topo.set_sim_link(up=True)
            wait_all(services, lambda: sim_status_since(ctl, t_back, lambda s: True), 30, "sim/status again")
            wait_all(
                services,
                lambda: isinstance(m := ctl.last(KEYS.safety_status), SafetyStatus) and m.state != "ok",
                10,
                "the safety monitor's latched fault",
            )
            refused = planner_reply(ctl, "start")
            assert not refused.ok and "reset" in refused.message, refused
            # Joint states buffered during the cut arrive first; judge stillness by sim time, from 1 s after
            # the hold (the servos stop a fast arm with some overshoot) to 0.5 s after the refused trajectory.
            settled = wait_all(
                services,
                lambda: js_after(ctl, held.stamp_ns + 1_000_000_000),
                10,
                "joint states 1 s (sim time) after the hold",
            )
            q_before = np.array(settled.position)
            t_try = time.monotonic()
            send(ctl, "while-latched", latest_q(ctl) + 0.1, 1.0)
            _, st = wait_all(
                services,
                lambda: sim_status_since(ctl, t_try, lambda s: s.trajectory_id == "while-latched"),
                10,
                "the sim's answer to a trajectory while latched",
            )
            assert st.state == "rejected" and "safety gate" in st.reason, st
            later = wait_all(
                services, lambda: js_after(ctl, st.stamp_ns + 500_000_000), 10, "0.5 s of sim time after the refusal"
            )
            moved = np.abs(np.array(later.position) - q_before).max()
            assert moved < 2e-3, f"the arm moved {moved * 1e3:.1f} mrad before the reset"

            # 5. Reset, then a fresh start (the sequencer has no resume after an abort): the cycle runs again.
            assert wait_all(services, lambda: granted_reset(ctl), 20, "the reset granted").state == "ok"
            wait_gate_open(ctl, services)
            t_resume = time.monotonic()
            restart = wait_all(
                services,
                lambda: (r := planner_reply(ctl, "start")).ok and r,
                10,
                "the planner accepting start after the reset",
            )
            assert restart.state == "running", restart
            resumed = wait_all(
                services,
                lambda: planner_status_since(ctl, t_resume, lambda s: s.state == "running" and s.reached >= 1),
                60,
                "the planner reaching a waypoint after the reset",
            )
            wait_all(
                services,
                lambda: sim_status_since(
                    on_sim, t_resume, lambda s: s.state == "executing" and s.trajectory_id.startswith("planner-")
                ),
                60,
                "the sim executing the planner's trajectory again",
            )
            assert np.abs(latest_q(ctl) - q_before).max() > 0.05, "the arm did not move after the reset"
            print(f"after the reset: {resumed.reached} waypoint(s) reached, now towards {resumed.waypoint}")
        finally:
            for a in reversed(agents):
                a.stop()
            for p in reversed(services):
                if isinstance(p, ServiceProcess):
                    p.stop()
