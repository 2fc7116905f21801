"""Lockstep co-simulation with safety on: how fast a feeding cycle runs, and where the CPU goes.

Run:  .venv/bin/python bench/lockstep.py [--runs 1]

Starts the whole stack as processes on a loopback hub, every consumer in lockstep (the sim with
``--lockstep``, the perception stand-in, the safety monitor, the recorder and the planner with
``--lockstep``; the IK service as it is), the planner with ``--auto`` for one cycle; the default spoon
holder, the sim's imperfections on (``--imperfect``), the camera's noise on (the perception stand-in's
default), the recorder recording. Measured over the cycle, from the planner's first 'running' to its 'done'
on planner/status:

- the real-time factor: sim time over wall time (``time.monotonic`` of this process, at the
  arrival of the statuses);
- each process's CPU time (user + system, /proc/<pid>/stat) over the same span, per second of
  sim time, and their sum: on a machine with N cores no schedule can run faster than
  N / (sum) times real time, whatever the waiting;
- beside them, in the same run: bare ``mj_step`` of the same scene at the same physics step
  (``sim.timestep``), CPU s (``time.process_time`` of this process) per sim s, the physics' floor;
- a grid step hop by hop, from the recording (each message's log time: its Zenoh timestamp, wall
  time): from the grid time's joint state to each consumer's acknowledgement of it (perception, then
  the monitor that waits for it, then the planner that waits for both; the recorder beside them),
  and the whole step, from one grid time's joint state to the next one's (median and 90th
  percentile over the cycle's grid steps).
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

from common.config import load_config  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.messages import JointState, PlannerStatus  # noqa: E402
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
        "sim": ["--listen", hub, "--imperfect", "--lockstep", "--lockstep-wait", "perception,safety,recorder,planner"],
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


def bare_cpu_per_sim_s(seconds: float = 2.0, repeats: int = 3) -> float:
    """CPU s (this process) per sim s of bare ``mj_step`` on the default scene at ``sim.timestep``: the best of
    ``repeats`` runs of ``seconds`` of sim time (a floor: the least this machine took)."""
    import mujoco

    from services.sim.physics import SimWorld

    cfg = load_config()
    n = int(seconds / cfg.sim.timestep)
    best = float("inf")
    for _ in range(repeats):
        w = SimWorld(cfg)
        t0 = time.process_time()
        for _ in range(n):
            mujoco.mj_step(w.model, w.data)
        best = min(best, (time.process_time() - t0) / (n * cfg.sim.timestep))
    return best


def hops(mcap: Path) -> dict[str, list[float]]:
    """Wall ms from each grid time's joint state to each consumer's ack of it, and to the next grid time's state."""
    from common.errors import FeedingError
    from common.lockstep import grid_ns, on_grid
    from common.messages import LockstepAck, decode_any
    from common.recording.files import read_messages

    cfg = load_config()
    cfg_period = grid_ns(cfg.sim.lockstep.period_s, cfg.sim.timestep)
    keys = Keys()
    js: dict[int, int] = {}
    acks: dict[str, dict[int, int]] = {}
    for m in read_messages(mcap):
        if m.message_encoding != "msgpack":
            continue
        try:
            msg = decode_any(m.data)
        except FeedingError:
            continue  # recorded raw only: not a feeding message
        if isinstance(msg, JointState) and m.topic == keys.joint_states and on_grid(msg.stamp_ns, cfg_period):
            js[msg.stamp_ns] = m.log_time_ns
        elif isinstance(msg, LockstepAck) and m.topic == keys.lockstep_ack(msg.consumer):
            acks.setdefault(msg.consumer, {}).setdefault(msg.stamp_ns, m.log_time_ns)
    out: dict[str, list[float]] = {name: [] for name in sorted(acks)}
    out["step"] = []
    for stamp, t in sorted(js.items()):
        for name, by in acks.items():
            if stamp in by:
                out[name].append((by[stamp] - t) * 1e-6)
        if stamp + cfg_period in js:
            out["step"].append((js[stamp + cfg_period] - t) * 1e-6)
    return out


def print_hops(h: dict[str, list[float]]) -> None:
    import numpy as np

    print("  a grid step hop by hop, wall ms from the grid time's joint state (median, 90th percentile):")
    for name, ms in h.items():
        if ms:
            what = "to the next grid time's joint state" if name == "step" else "to its ack"
            print(f"    {name:<11} {np.median(ms):6.2f} {np.percentile(ms, 90):6.2f}  {what} ({len(ms)} grid times)")


def print_shares(cpu: dict[str, float], sim_s: float, bare: float) -> float:
    """Each process's CPU s per sim s and its multiple of bare ``mj_step``; returns the stack's sum."""
    total = sum(cpu.values()) / sim_s
    for name, c in cpu.items():
        share = c / sim_s
        print(f"  {name:<11} {share:6.3f} CPU s per sim s  {share / bare:6.1f}x bare mj_step  {share / total:5.1%}")
    print(f"  {'all':<11} {total:6.3f} CPU s per sim s  {total / bare:6.1f}x bare mj_step")
    print(f"  {'mj_step':<11} {bare:6.3f} CPU s per sim s  (bare, the same scene and step, this run)")
    return total


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--runs", type=int, default=1, help="cycles, each on a fresh stack (default 1)")
    args = p.parse_args()
    cores = os.cpu_count() or 1
    for k in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="lockstep-bench-") as tmp:
            sim_s, wall_s, cpu = run_cycle(Path(tmp))
            h = hops(Path(tmp) / "run.mcap")
        bare = bare_cpu_per_sim_s()
        print(
            f"lockstep cycle {k + 1}: {sim_s:.2f} s of sim time in {wall_s:.2f} s of wall time: {sim_s / wall_s:.2f}x"
        )
        total = print_shares(cpu, sim_s, bare)
        print(f"  on {cores} cores at most {cores / total:.2f}x real time (target: <= 0.20 CPU s per sim s)")
        print_hops(h)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
