"""Lockstep co-simulation with safety on: how fast a feeding cycle runs, and where the CPU goes.

Run:  .venv/bin/python bench/lockstep.py [--runs 1]

Starts the whole stack as processes on a loopback hub, every consumer in lockstep (the sim with
``--lockstep``, the perception stand-in, the safety monitor, the recorder and the planner with
``--lockstep``; the IK service as it is), the planner with ``--auto`` for one cycle, imperfections
off. Measured over the cycle, from the planner's first 'running' to its 'done' on planner/status:

- the real-time factor: sim time over wall time (``time.monotonic`` of this process, at the
  arrival of the statuses);
- each process's CPU time (user + system, /proc/<pid>/stat) over the same span, per second of
  sim time, and their sum: on a machine with N cores no schedule can run faster than
  N / (sum) times real time, whatever the waiting.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.keys import Keys  # noqa: E402
from common.messages import PlannerStatus  # noqa: E402
from tests.support import free_port, open_test_session  # noqa: E402

SERVICES = ("sim", "perception", "safety", "recorder", "ik", "planner")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_cycle(out: Path) -> tuple[float, float, dict[str, float]]:
    """One lockstep cycle: (sim s, wall s, CPU s per service) between the planner's start and its done."""
    hub = f"tcp/127.0.0.1:{free_port()}"
    connect = ["--connect", hub]
    args = {
        "sim": ["--listen", hub, "--lockstep", "--lockstep-wait", "perception,safety,recorder,planner"],
        "perception": [*connect, "--lockstep"],
        "safety": [*connect, "--lockstep"],
        "recorder": [*connect, "--lockstep", "--output", str(out / "run.mcap")],
        "ik": connect,
        "planner": [*connect, "--lockstep", "--auto", "--cycles", "1"],
    }
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-m", f"services.{name}", *args[name]],
            cwd=ROOT,
            stdout=open(out / f"{name}.log", "wb"),  # noqa: SIM115 - the child holds it
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        for name in SERVICES
    }
    bus = open_test_session(hub)
    seen: list[tuple[float, PlannerStatus]] = []
    sub = bus.declare_subscriber(
        Keys().planner_status, lambda s: seen.append((time.monotonic(), PlannerStatus.decode(s.payload.to_bytes())))
    )
    try:
        deadline = time.monotonic() + 600
        start = cpu0 = None
        while time.monotonic() < deadline:
            for name, p in procs.items():
                if p.poll() is not None:
                    raise SystemExit(f"{name} exited ({p.returncode}); see {out}/{name}.log")
            if start is None and any(st.state == "running" for _, st in seen):
                start = next((w, st) for w, st in seen if st.state == "running")
                cpu0 = {n: _cpu_s(p.pid) for n, p in procs.items()}
            done = next(((w, st) for w, st in seen if st.state in ("done", "aborted", "fault")), None)
            if done is not None:
                break
            time.sleep(0.05)
        else:
            raise SystemExit("no cycle end within 600 s")
        assert start is not None and cpu0 is not None
        if done[1].state != "done":
            raise SystemExit(f"the cycle aborted: {done[1].reason}")
        cpu = {n: _cpu_s(p.pid) - cpu0[n] for n, p in procs.items()}
        return (done[1].stamp_ns - start[1].stamp_ns) * 1e-9, done[0] - start[0], cpu
    finally:
        sub.undeclare()
        bus.close()
        for p in procs.values():
            os.killpg(p.pid, signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--runs", type=int, default=1, help="cycles, each on a fresh stack (default 1)")
    args = p.parse_args()
    cores = os.cpu_count() or 1
    for k in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="lockstep-bench-") as tmp:
            sim_s, wall_s, cpu = run_cycle(Path(tmp))
        total = sum(cpu.values()) / sim_s
        print(
            f"lockstep cycle {k + 1}: {sim_s:.2f} s of sim time in {wall_s:.2f} s of wall time: {sim_s / wall_s:.2f}x"
        )
        for name, c in cpu.items():
            print(f"  {name:<11} {c / sim_s:6.3f} CPU s per sim s")
        print(f"  {'all':<11} {total:6.3f} CPU s per sim s: on {cores} cores at most {cores / total:.2f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
