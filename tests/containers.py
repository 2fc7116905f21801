"""docker/compose.yaml under podman, from Debian and PyPI packages only: nothing is pulled from a registry.

    base image   mmdebstrap (Debian bookworm: Python 3.11, its venv module) -> podman import, cached by tag
    stack image  podman build -f docker/Dockerfile --build-arg BASE=<the base>, pip given the host's configuration
    the stack    podman-compose -p <project> -f docker/compose.yaml [-f docker/compose.no-sys-resource.yaml] up -d

podman reads docker/containers.conf (CONTAINERS_CONF): runc, and rlimits below this host's, so /etc stays
untouched. :func:`missing` says what is not installed and how to install it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCKER = REPO / "docker"
CONTAINERS_CONF = DOCKER / "containers.conf"
BASE_IMAGE = "localhost/feeding-base:bookworm"
BASE_PACKAGES = ("python3", "python3-venv", "ca-certificates", "passwd")  # Python 3.11 and useradd, nothing else
STACK_IMAGE = "localhost/feeding-stack:latest"  # compose.yaml's `image: feeding-stack:latest`, as podman names it
CAP_SYS_RESOURCE = 24  # linux/capability.h
CI_ENV = "FEEDING_CI"  # set by .ci/run: there a missing engine fails the test instead of skipping it


def podman_compose() -> str | None:
    """podman-compose of this interpreter's environment (the dev extra), else on PATH."""
    beside = Path(sys.executable).parent / "podman-compose"
    return str(beside) if beside.exists() else shutil.which("podman-compose")


def missing() -> str:
    """'' when everything the compose test needs is here, else what is missing and how to get it."""
    tools = {"podman": shutil.which("podman"), "runc": shutil.which("runc"), "mmdebstrap": shutil.which("mmdebstrap")}
    absent = [name for name, path in tools.items() if path is None]
    if absent:
        return f"{', '.join(absent)} not installed (as root: apt-get install -y podman runc mmdebstrap; .ci/run does)"
    if podman_compose() is None:
        return "podman-compose not installed (pip install -e '.[dev]')"
    if os.geteuid() != 0:
        return "the compose test runs rootful podman (mmdebstrap and the image's uid 1000 need root here)"
    return ""


def engine_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment podman and podman-compose run with: the project's containers.conf."""
    return {**os.environ, "CONTAINERS_CONF": str(CONTAINERS_CONF), **(extra or {})}


def podman(*args: str, timeout: float, check: bool = True) -> subprocess.CompletedProcess[str]:
    out = subprocess.run(["podman", *args], env=engine_env(), capture_output=True, text=True, timeout=timeout)
    if check and out.returncode != 0:
        raise AssertionError(f"podman {' '.join(args)} exited {out.returncode}:\n{out.stdout[-3000:]}{out.stderr}")
    return out


def image_exists(tag: str) -> bool:
    return podman("image", "exists", tag, timeout=60, check=False).returncode == 0


def build_base(*, timeout: float) -> float:
    """The Debian base image (what python:3.11-slim would give), unless one of that tag exists; seconds spent."""
    if image_exists(BASE_IMAGE):
        return 0.0
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="feeding-base-") as tmp:
        tar = Path(tmp) / "base.tar"
        cmd = ["mmdebstrap", "--variant=minbase", f"--include={','.join(BASE_PACKAGES)}", "bookworm", str(tar)]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if out.returncode != 0:
            raise AssertionError(f"{' '.join(cmd)} exited {out.returncode}:\n{out.stderr[-3000:]}")
        podman("import", str(tar), BASE_IMAGE, timeout=timeout)
    return time.monotonic() - t0


def pip_mounts() -> list[Path]:
    """The host's pip configuration, for `podman build -v P:P:ro`: every config file pip reads that exists, and
    every local file or folder their settings name (a CA bundle, constraints, find-links, file:// indexes: the
    folder above their simple/).

    Without them pip in the build does not reach the package index here (the CA bundle) or misses the local
    wheels. PIP_* variables are not carried into the build; on this machine they repeat the files' settings."""
    out = subprocess.run(
        [sys.executable, "-m", "pip", "config", "debug"], capture_output=True, text=True, timeout=60, check=True
    )
    paths: list[Path] = []
    in_env_var = False
    for line in out.stdout.splitlines():
        if not line.startswith(" "):
            in_env_var = line.startswith("env_var:")
            continue
        if in_env_var:
            continue
        if m := re.fullmatch(r"\s+(/\S+), exists: True", line):
            paths.append(Path(m.group(1)))
        elif m := re.fullmatch(r"\s+[\w.-]+: (.+)", line):
            for word in m.group(1).split():
                path = Path(word.removeprefix("file://"))
                if word.startswith("file://") and path.name == "simple":
                    path = path.parent  # a local index: its simple/ pages link to ../files/
                if path.is_absolute() and path.exists():
                    paths.append(path)
    return list(dict.fromkeys(paths))


def build_image(*, timeout: float) -> tuple[float, str]:
    """docker/Dockerfile on the Debian base, as compose.yaml's image; seconds spent and the build's log."""
    mounts = [arg for p in pip_mounts() for arg in ("-v", f"{p}:{p}:ro")]
    t0 = time.monotonic()
    out = podman(
        "build",
        "--network",
        "host",
        *mounts,
        "--build-arg",
        f"BASE={BASE_IMAGE}",
        "-f",
        str(DOCKER / "Dockerfile"),
        "-t",
        STACK_IMAGE,
        str(REPO),
        timeout=timeout,
    )
    return time.monotonic() - t0, out.stdout


def can_raise_rlimits() -> bool:
    """Whether this process holds CAP_SYS_RESOURCE: without it no container gets rlimits above the host's."""
    status = Path("/proc/self/status").read_text()
    eff = int(re.search(r"^CapEff:\s*([0-9a-f]+)$", status, re.M).group(1), 16)  # type: ignore[union-attr]
    return bool(eff >> CAP_SYS_RESOURCE & 1)


def compose_files() -> list[Path]:
    """compose.yaml, and the override that drops its raised rlimits where they cannot be had."""
    files = [DOCKER / "compose.yaml"]
    if not can_raise_rlimits():
        files.append(DOCKER / "compose.no-sys-resource.yaml")
    return files


@dataclass
class Compose:
    """One compose project: its own name, so nothing of it is shared with another run."""

    project: str
    env: dict[str, str]  # FEEDING_GENERATED, FEEDING_RUNS, FEEDING_ROUTER_PORT
    files: list[Path] = field(default_factory=compose_files)

    def run(self, *args: str, timeout: float, check: bool = True) -> subprocess.CompletedProcess[str]:
        exe = podman_compose()
        assert exe is not None, missing()
        cmd = [exe, "-p", self.project, *(a for f in self.files for a in ("-f", str(f))), *args]
        out = subprocess.run(cmd, env=engine_env(self.env), capture_output=True, text=True, timeout=timeout)
        if check and out.returncode != 0:
            raise AssertionError(f"{' '.join(cmd)} exited {out.returncode}:\n{out.stdout[-3000:]}{out.stderr[-3000:]}")
        return out

    def containers(self) -> list[dict[str, object]]:
        """This project's containers, running or not (podman ps -a, by compose's project label)."""
        out = podman(
            "ps", "-a", "--format", "json", "--filter", f"label=io.podman.compose.project={self.project}", timeout=60
        )
        return list(json.loads(out.stdout or "[]"))

    def state(self, service: str) -> str:
        """'running', 'exited', ... of the service's container ('' when there is none)."""
        for c in self.containers():
            labels = c.get("Labels") or {}
            if isinstance(labels, dict) and labels.get("io.podman.compose.service") == service:
                return str(c.get("State", ""))
        return ""

    def networks(self) -> list[str]:
        out = podman("network", "ls", "--format", "{{.Name}}", timeout=60)
        return [n for n in out.stdout.split() if n.startswith(f"{self.project}_")]

    def log(self, service: str, tail: int = 40) -> str:
        """The service's container log, its last ``tail`` lines (also of a stopped container)."""
        for c in self.containers():
            labels = c.get("Labels") or {}
            if isinstance(labels, dict) and labels.get("io.podman.compose.service") == service:
                out = podman("logs", "--tail", str(tail), str(c.get("Id")), timeout=60, check=False)
                return out.stdout + out.stderr
        return ""

    def logs(self) -> str:
        """Every container's log, for a failure message."""
        parts = []
        for c in self.containers():
            name = str((c.get("Names") or ["?"])[0])  # type: ignore[index]
            out = podman("logs", "--tail", "40", name, timeout=60, check=False)
            parts.append(f"--- {name} ({c.get('State')})\n{out.stdout}{out.stderr}")
        return "\n".join(parts)
