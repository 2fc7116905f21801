"""The routed topology on one machine: router, sim host and controller host in separate network namespaces."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests import netns
from tests.integration.conftest import wait_alive
from tests.support import REPO, ServiceProcess, wait_for

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(bool(netns.available()), reason=netns.available() or "namespaces available"),
]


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
