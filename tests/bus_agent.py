"""A test's hands and eyes on a Zenoh network it cannot join itself (another network namespace).

The agent is a small process started inside the namespace (``ip netns exec NS python -m tests.bus_agent``):
a client session that forwards every sample of its subscriptions to stdout and carries out puts and
gets read from stdin, one JSON object per line. Payloads travel as hex, undecoded; the test decodes
them with :mod:`common.messages`. Arrival times are ``time.monotonic()`` in the agent, which is the
same clock as the test's (network namespaces do not change clocks).

    stdout: {"ready": true}                                      subscriptions declared
            {"t": 12.5, "key": "sim/status", "hex": "..."}       a sample
            {"id": 3, "ok": ["..."], "err": ["..."]}             the replies to get 3
    stdin:  {"op": "put", "key": "...", "hex": "..."}
            {"op": "get", "id": 3, "key": "...", "hex": "...", "timeout": 2.0}

:class:`Agent` is the test side: it starts the process and collects what it reports.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from common.errors import FeedingError
from common.messages import Message, decode_any

# -- the agent process


def _agent(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.bus_agent")
    p.add_argument("--connect", required=True, help="endpoint of the router or peer to join, as a client")
    p.add_argument("--wait", type=float, default=60.0, help="s to keep retrying the connection (default: 60)")
    p.add_argument("--sub", action="append", default=[], metavar="KEY[=N]", help="forward every Nth sample (N=1)")
    args = p.parse_args(argv)

    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    deadline = time.monotonic() + args.wait
    while True:  # the service it joins may still be starting: retry the connection until --wait runs out
        try:
            session = zenoh.open(conf)
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    out_lock = threading.Lock()

    def emit(obj: dict[str, Any]) -> None:
        line = json.dumps(obj)
        with out_lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    def forwarder(every: int) -> Any:
        count = [0]

        def on_sample(sample: zenoh.Sample) -> None:
            t = time.monotonic()
            count[0] += 1
            if (count[0] - 1) % every == 0:
                emit({"t": t, "key": str(sample.key_expr), "hex": sample.payload.to_bytes().hex()})

        return on_sample

    subs = []
    for spec in args.sub:
        key, _, n = spec.partition("=")
        subs.append(session.declare_subscriber(key, forwarder(int(n or 1))))

    def get(req: dict[str, Any]) -> None:
        ok: list[str] = []
        err: list[str] = []
        payload = bytes.fromhex(req.get("hex", ""))
        for reply in session.get(req["key"], payload=payload, timeout=float(req.get("timeout", 2.0))):
            if reply.ok is not None:
                ok.append(reply.ok.payload.to_bytes().hex())
            elif reply.err is not None:
                err.append(reply.err.payload.to_bytes().hex())
        emit({"id": req["id"], "ok": ok, "err": err})

    signal.signal(signal.SIGINT, lambda *_: sys.stdin.close())
    emit({"ready": True})
    try:
        for line in sys.stdin:
            req = json.loads(line)
            if req["op"] == "put":
                session.put(req["key"], bytes.fromhex(req["hex"]))
            elif req["op"] == "get":
                threading.Thread(target=get, args=(req,), daemon=True).start()
    except (ValueError, OSError):
        pass  # stdin closed by SIGINT or the test
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    return 0


# -- the test side


class Agent:
    """An agent process in ``prefix`` (e.g. ``ip netns exec NS``), with everything it reported."""

    def __init__(self, prefix: list[str], connect: str, subs: list[str], log_dir: Path, name: str) -> None:
        self.name = name
        self._stderr_path = log_dir / f"{name}.log"
        self._stderr = open(self._stderr_path, "wb")  # noqa: SIM115 - closed in stop()
        cmd = [*prefix, sys.executable, "-m", "tests.bus_agent", "--connect", connect]
        for s in subs:
            cmd += ["--sub", s]
        self.proc = subprocess.Popen(
            cmd,
            cwd=Path(__file__).resolve().parents[1],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            start_new_session=True,
        )
        self._lock = threading.Lock()
        # Per key: arrival times (ascending) and decoded messages, so since() is a bisection, not a scan.
        self._times: dict[str, list[float]] = {}
        self._messages: dict[str, list[Message]] = {}
        self.replies: dict[int, tuple[list[bytes], list[bytes]]] = {}
        self.ready = threading.Event()
        self._next_id = 0
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        out = self.proc.stdout
        assert out is not None
        for line in out:
            obj = json.loads(line)
            if "ready" in obj:
                self.ready.set()
            elif "id" in obj:
                with self._lock:
                    self.replies[obj["id"]] = (
                        [bytes.fromhex(h) for h in obj["ok"]],
                        [bytes.fromhex(h) for h in obj["err"]],
                    )
            else:
                try:
                    msg = decode_any(bytes.fromhex(obj["hex"]))
                except FeedingError:
                    continue  # not a feeding message: nothing a test here asks about
                with self._lock:
                    self._times.setdefault(obj["key"], []).append(obj["t"])
                    self._messages.setdefault(obj["key"], []).append(msg)

    def _send(self, obj: dict[str, Any]) -> None:
        stdin = self.proc.stdin
        assert stdin is not None, "agent has no stdin"
        stdin.write(json.dumps(obj) + "\n")
        stdin.flush()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def put(self, key: str, msg: Message) -> None:
        self._send({"op": "put", "key": key, "hex": msg.encode().hex()})

    def get(self, key: str, payload: bytes = b"", timeout: float = 2.0) -> list[bytes]:
        """The ok replies of a get (blocks until the agent reports them, at most ``timeout`` + 5 s)."""
        return self.get_all(key, payload, timeout)[0]

    def get_all(self, key: str, payload: bytes = b"", timeout: float = 2.0) -> tuple[list[bytes], list[bytes]]:
        """The ok and the error replies of a get."""
        with self._lock:
            self._next_id += 1
            ident = self._next_id
        self._send({"op": "get", "id": ident, "key": key, "hex": payload.hex(), "timeout": timeout})
        deadline = time.monotonic() + timeout + 5.0
        while time.monotonic() < deadline:
            with self._lock:
                if ident in self.replies:
                    return self.replies.pop(ident)
            if not self.alive():
                break
            time.sleep(0.005)
        raise AssertionError(f"agent {self.name}: no answer to get {key} (alive: {self.alive()})")

    def since(self, t0: float, key: str) -> list[tuple[float, Message]]:
        """(arrival time, message) of every decoded sample on ``key`` that arrived at or after ``t0``."""
        with self._lock:
            times, msgs = self._times.get(key, []), self._messages.get(key, [])
            i = bisect.bisect_left(times, t0)
            return list(zip(times[i:], msgs[i:], strict=True))

    def last(self, key: str) -> Message | None:
        with self._lock:
            msgs = self._messages.get(key)
            return msgs[-1] if msgs else None

    def log(self) -> str:
        self._stderr.flush()
        return self._stderr_path.read_text(errors="replace")

    def stop(self) -> None:
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self._reader.join(5)
        self._stderr.close()


if __name__ == "__main__":
    raise SystemExit(_agent(sys.argv[1:]))
