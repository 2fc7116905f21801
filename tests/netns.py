"""Several "hosts" on one machine: Linux network namespaces joined by veth pairs to a router host.

    router ns (10.77.1.1 on the sim link, 10.77.2.1 on the controller link)
      ├── veth ── sim ns        10.77.1.2
      └── veth ── controller ns 10.77.2.2

Only addresses inside these namespaces, which the test makes and removes
itself. Needs root and iproute2; :func:`available` says why not otherwise.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


def available() -> str:
    """'' when namespaces can be made here, else the reason."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 ('ip') is not installed"
    name = f"fdprobe{uuid.uuid4().hex[:6]}"
    try:
        _ip("netns", "add", name)
    except (subprocess.CalledProcessError, OSError) as exc:
        return f"'ip netns add' failed: {getattr(exc, 'stderr', exc)}"
    _ip("netns", "del", name)
    return ""


@dataclass(frozen=True)
class Topology:
    router: str  # namespace names
    sim: str
    ctl: str
    router_sim_ip: str = "10.77.1.1"
    sim_ip: str = "10.77.1.2"
    router_ctl_ip: str = "10.77.2.1"
    ctl_ip: str = "10.77.2.2"

    @property
    def sim_link(self) -> str:
        """The router-side interface of the sim host's link."""
        return f"{self.router[:6]}-s"

    def exec_prefix(self, ns: str) -> list[str]:
        return ["ip", "netns", "exec", ns]

    def set_sim_link(self, up: bool) -> None:
        """Cut (or restore) the sim host's only link, at the router."""
        _ip("-n", self.router, "link", "set", self.sim_link, "up" if up else "down")


@contextmanager
def topology() -> Iterator[Topology]:
    tag = uuid.uuid4().hex[:5]
    topo = Topology(router=f"fdr{tag}", sim=f"fds{tag}", ctl=f"fdc{tag}")
    made: list[str] = []
    try:
        for ns in (topo.router, topo.sim, topo.ctl):
            _ip("netns", "add", ns)
            made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        for peer, r_if, p_ip, r_ip in (
            (topo.sim, topo.sim_link, topo.sim_ip, topo.router_sim_ip),
            (topo.ctl, f"{topo.router[:6]}-c", topo.ctl_ip, topo.router_ctl_ip),
        ):
            p_if = f"{peer[:6]}-r"
            _ip("link", "add", r_if, "netns", topo.router, "type", "veth", "peer", "name", p_if, "netns", peer)
            _ip("-n", topo.router, "addr", "add", f"{r_ip}/24", "dev", r_if)
            _ip("-n", peer, "addr", "add", f"{p_ip}/24", "dev", p_if)
            _ip("-n", topo.router, "link", "set", r_if, "up")
            _ip("-n", peer, "link", "set", p_if, "up")
        yield topo
    finally:
        for ns in reversed(made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
