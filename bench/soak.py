"""Soak: feeding cycles back to back on the real stack, safety on, each process's memory watched (issue 12, req. 6).

Run:  .venv/bin/python bench/soak.py [--cycles 100] [--speed 4] [--imperfect] [--warmup 1] [--dir DIR]
                                     [--trace-memory planner,recorder]

Starts the real stack as processes on a loopback hub (tests/fuzz/stack.py: sim, recorder, IK,
perception, planner, safety monitor; default config, joint states at 250 Hz) and runs ``--cycles``
feeding cycles, each started on planner/control the moment the one before ends. A cycle that aborts
is counted; if the monitor is latched, it is reset and the soak goes on. After every cycle it reads
each service's VmRSS and VmHWM (peak) from /proc/PID/status. Prints the cycle count, trips and
faults, the cycle time distribution (wall and sim), each process's RSS after the warm-up and at the
end, its growth, its least-squares slope over the second half of the cycles, the recording's size and
whether it reads to its last message, and PASS/FAIL. Stable: every process's slope over the second half
is under ``--max-slope`` MB per cycle (default 0.1: under 10 MB per 100 cycles).

``--trace-memory NAMES`` (comma-separated services) looks for where a process grows: those services
count their live Python objects by type at the end of the warm-up and after the last cycle
(``$FEEDING_MEMORY_TRACE``, SIGUSR2: common/cli.py), and the bench prints the types that grew most.
Native memory (MuJoCo, Pinocchio, Zenoh, numpy buffers) is not in those counts.

The sim runs at ``--speed`` times real time (default 4: 100 cycles of ~30 s sim time in ~13 min);
every timing the monitor judges on (staleness 100 ms, its heartbeat) is wall time, so a faster sim is a
harder test of the monitor and a 4x figure is not a real-time one.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.cli import MEMORY_TRACE_ENV  # noqa: E402
from common.recording.core import RecordingError  # noqa: E402
from common.recording.files import is_finished, read_messages  # noqa: E402
from tests.fuzz.stack import KEYS, SERVICES, FuzzStack  # noqa: E402
from tests.soak.measure import Memory, memory_growth, memory_table, read_memory, spread, verdict  # noqa: E402
from tests.soak.probe import CycleResult, Probe, grant_reset, interruptible, run_cycle  # noqa: E402


def _trace_name(service: str) -> str:
    return "feeding-recorder" if service == "recorder" else service  # the name each CLI gives run_service


def _mb(kb: float) -> float:
    return kb / 1024.0


def main() -> int:  # noqa: C901 - one linear script: start, cycle, stop, report
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cycles", type=int, default=100, help="feeding cycles (default: 100)")
    p.add_argument("--speed", default="4", help="the sim's --speed (default: 4; see the module doc)")
    p.add_argument("--imperfect", action="store_true", help="the sim's --imperfect (noise, friction, payload)")
    p.add_argument("--warmup", type=int, default=1, help="cycles before the start figures are taken (default: 1)")
    p.add_argument("--max-slope", type=float, default=0.1, help="MB per cycle a stable process stays under")
    p.add_argument("--cycle-timeout", type=float, default=300.0, help="s of wall time one cycle may take")
    p.add_argument("--dir", type=Path, help="logs and recording (default: a temporary directory)")
    p.add_argument("--trace-memory", default="", help="services whose live objects to count, e.g. planner,recorder")
    args = p.parse_args()
    traced = [n for n in args.trace_memory.split(",") if n]
    unknown = sorted(set(traced) - set(SERVICES))
    if unknown:
        p.error(f"--trace-memory: unknown service(s) {', '.join(unknown)}; choose from {', '.join(SERVICES)}")
    interruptible()
    root = args.dir or Path(tempfile.mkdtemp(prefix="soak-"))
    (root / "logs").mkdir(parents=True, exist_ok=True)
    mcap = root / "run.mcap"
    trace_dir = root / "trace"
    if traced:
        trace_dir.mkdir(exist_ok=True)
        os.environ[MEMORY_TRACE_ENV] = str(trace_dir)  # the services inherit it; only those signalled trace
    print(
        f"soak: {args.cycles} feeding cycles back to back, sim --speed {args.speed}, safety on, imperfections "
        f"{'on' if args.imperfect else 'off'}; clock: time.monotonic of this process (wall), the sim's stamps (sim)"
    )
    print(f"machine: {os.cpu_count()} CPUs, load average at start {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"logs and recording in {root}")
    stack = FuzzStack(root / "logs", mcap, speed=args.speed, sim_args=("--imperfect",) if args.imperfect else ())
    results: list[CycleResult] = []
    memory: list[dict[str, Memory]] = []  # after each cycle
    resets: list[str] = []
    t_start = time.monotonic()
    probe: Probe | None = None
    pids: dict[str, int] = {}
    try:
        stack.start()
        assert stack.session is not None
        probe = Probe(stack.session, KEYS, keep_joint_states=False)
        pids.update({name: stack.procs[name].pid for name in SERVICES})
        for i in range(1, args.cycles + 1):
            entries = sum(probe.safety_entries.values())
            r = run_cycle(stack, probe, timeout=args.cycle_timeout)
            results.append(r)
            memory.append({name: read_memory(pid) for name, pid in pids.items()})
            if r.state != "done":
                print(f"cycle {i}: {r.state} after {r.reached}/8 waypoints: {r.reason}", flush=True)
            if sum(probe.safety_entries.values()) > entries:
                # Latched until reset; the planner's abort may arrive here before the verdict behind it.
                stack.wait(lambda: probe is not None and probe.safety_state() not in ("", "ok"), 5, "the verdict")
            if r.state != "done":
                resets.append(grant_reset(stack).reason)  # also reopens a sim gate that lost the monitor
            if traced and i == args.warmup:
                for name in traced:
                    stack.procs[name].signal(signal.SIGUSR2)  # count 0
            if i % 10 == 0 or i == args.cycles:
                n_done = sum(x.state == "done" for x in results)
                rss = ", ".join(f"{n} {_mb(m.rss_kb):.0f}" for n, m in memory[-1].items())
                print(
                    f"[{i}/{args.cycles}] {n_done} done, {time.monotonic() - t_start:.0f} s; RSS MB: {rss}", flush=True
                )
        if traced and len(results) > args.warmup:
            for name in traced:
                stack.procs[name].signal(signal.SIGUSR2)  # count 1
            for name in traced:
                last = trace_dir / f"{_trace_name(name)}-{pids[name]}-1.json"
                stack.wait(last.exists, 120, f"the {name}'s object count")
    finally:
        if probe is not None:
            probe.close()
        codes = stack.stop()
    wall = time.monotonic() - t_start
    print(f"exit codes: {codes}; {wall:.0f} s of wall time in all")
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if not results:
        print("FAIL: no cycle ran; see the logs")
        return 1
    done = [r for r in results if r.state == "done"]
    print("")
    print(
        f"cycles: {len(done)}/{len(results)} done; aborted: {Counter(r.reason for r in results if r.state != 'done')}"
    )
    assert probe is not None
    print(f"monitor: trips and faults entered {dict(probe.safety_entries) or 'none'}; resets {len(resets)}")
    for reason in probe.safety_reasons[:5]:
        print(f"  {reason}")
    print(f"cycle wall time: {spread([r.wall_s for r in done]).describe('s', '.2f')}")
    print(f"cycle sim time:  {spread([r.sim_s for r in done]).describe('s', '.2f')}")

    w = min(args.warmup, len(memory)) - 1  # index of the start figures
    print("")
    table, slopes = memory_table(memory, start=w)
    print("\n".join(table))
    stable = not any(k >= args.max_slope for k in slopes.values())  # NaN (too few cycles): not judged here

    for name in traced:
        first, last = (trace_dir / f"{_trace_name(name)}-{pids[name]}-{n}.json" for n in (0, 1))
        if first.exists() and last.exists():
            print(f"\n{name}: live Python objects grown from cycle {args.warmup} to cycle {len(results)}:")
            for line in memory_growth(first, last):
                print(f"  {line}")

    print("")
    size = mcap.stat().st_size if mcap.exists() else 0
    readable = ""
    count, last_ns, per_topic = 0, 0, Counter[str]()
    try:
        for m in read_messages(mcap):
            count += 1
            per_topic[m.topic] += 1
            last_ns = max(last_ns, m.log_time_ns)
    except RecordingError as exc:
        readable = str(exc)
    end_gap = time.time() - last_ns / 1e9
    print(
        f"recording: {size / 1e6:.1f} MB, finished {is_finished(mcap) if mcap.exists() else False}, {count} messages "
        f"read to the end (CRCs checked){' ERROR ' + readable if readable else ''}; the last logged {end_gap:.0f} s "
        f"before this line; joint states {per_topic[KEYS.joint_states]}"
    )

    checks = [
        (len(done) == len(results) == args.cycles, f"{args.cycles} of {args.cycles} cycles done"),
        (not probe.safety_entries, "no trip, no fault"),
        (stable and len(memory) >= 4, f"every process's RSS slope over the second half < {args.max_slope:g} MB/cycle"),
        (not readable and count > 0, "the recording reads to its last message"),
        (all(c == 0 for c in codes.values()), "every service exited 0"),
    ]
    if len(memory) < 4:
        print("(fewer than 4 cycles: no slope is fitted, stability is not judged)")
    return 0 if verdict(checks) else 1


if __name__ == "__main__":
    sys.exit(main())
