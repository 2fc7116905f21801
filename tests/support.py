"""Test support: start real service processes, talk Zenoh to them, wait on conditions.

No sleeps as synchronisation: every wait is a condition polled against a deadline.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import zenoh

from common.errors import FeedingError
from common.messages import Message, decode_any

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port on loopback that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def config_with_stale_after(tmp_path: Path, stale_after_s: float) -> Path:
    """config/feeding.toml with the safety monitor's [safety] stale_after_s replaced (a loaded machine's slack)."""
    text = (REPO / "config" / "feeding.toml").read_text()
    new, n = re.subn(r"(?m)^stale_after_s = [0-9.]+", f"stale_after_s = {stale_after_s}", text)
    assert n == 1, "config/feeding.toml has no [safety] stale_after_s line"
    path = tmp_path / "feeding.toml"
    path.write_text(new)
    return path


def wait_for(predicate: Callable[[], Any], timeout: float, what: str, interval: float = 0.005) -> Any:
    """Poll ``predicate`` until it returns something truthy; fail the test after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(interval)


class ServiceProcess:
    """A service started from its console-script module, in its own process group."""

    def __init__(
        self, module: str, args: list[str], log_dir: Path, name: str | None = None, prefix: list[str] | None = None
    ) -> None:
        self.name = name or module.rsplit(".", 1)[-1]
        self.log_path = log_dir / f"{self.name}.log"
        self._cmd = [*(prefix or []), sys.executable, "-m", module, *args]  # prefix: e.g. ip netns exec NS
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self._spawn()

    def _spawn(self) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
        self.proc = subprocess.Popen(
            self._cmd, cwd=REPO, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True, env=env
        )

    def restart(self) -> None:
        """Stop it and start it again with the same command; its log goes on in the same file."""
        self.stop()
        self._log = open(self.log_path, "ab")  # noqa: SIM115 - closed in stop()
        self._spawn()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig: int) -> None:
        if self.alive():
            os.killpg(self.proc.pid, sig)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGINT, then SIGKILL after ``timeout``; returns the exit code."""
        if self.alive():
            self.signal(signal.SIGCONT)
            self.signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")


def open_zenoh(mode: str, *, connect: tuple[str, ...] = (), listen: tuple[str, ...] = ()) -> zenoh.Session:
    """A test's own Zenoh session in ``mode`` (peer | client), multicast scouting off."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return zenoh.open(conf)


def open_test_session(endpoint: str) -> zenoh.Session:
    """A peer session connected to ``endpoint`` with multicast off."""
    return open_zenoh("peer", connect=(endpoint,), listen=("tcp/127.0.0.1:0",))


class Collector:
    """Subscribes to a key and keeps every decoded message (and undecodable payloads)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.messages: list[Message] = []
        self.raw: list[bytes] = []
        self.keys: list[str] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        with self._lock:
            self.raw.append(payload)
            self.keys.append(str(sample.key_expr))
            with contextlib.suppress(FeedingError):  # undecodable ones stay in raw for the test to inspect
                self.messages.append(decode_any(payload))

    def snapshot(self) -> list[Message]:
        with self._lock:
            return list(self.messages)

    def last(self) -> Message | None:
        with self._lock:
            return self.messages[-1] if self.messages else None

    def count(self) -> int:
        with self._lock:
            return len(self.messages)

    def close(self) -> None:
        self._sub.undeclare()


@contextmanager
def services(specs: list[tuple[str, list[str]]], log_dir: Path) -> Iterator[list[ServiceProcess]]:
    """Start several services; stop all of them at exit, printing logs of any that died."""
    procs = [ServiceProcess(module, args, log_dir) for module, args in specs]
    try:
        yield procs
    finally:
        for p in reversed(procs):
            p.stop()


def open_listening_session(endpoint: str) -> zenoh.Session:
    """A peer session listening on ``endpoint`` (multicast off), for services to connect to."""
    return open_zenoh("peer", listen=(endpoint,))


class StepClock:
    """A fake clock for pure cores: each read advances it by ``dt`` seconds, so deadlines count reads."""

    def __init__(self, dt: float = 1e-3) -> None:
        self.t = 0.0
        self.dt = dt

    def __call__(self) -> float:
        self.t += self.dt
        return self.t
