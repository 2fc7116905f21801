"""Load: robot/joint_states at 1 kHz with the recorder and ten extra subscribers (issue 12, requirement 6).

Run:  .venv/bin/python bench/load.py [--rate 1000] [--listeners 10] [--processes 10] [--idle 20]
                                     [--no-cycle] [--imperfect] [--dir DIR]

Starts the real stack as processes on a loopback hub (tests/fuzz/stack.py: sim at real time, recorder,
IK, perception, planner, safety monitor), with the sim publishing at ``--rate`` (its config: the
physics step becomes 1/rate where 2 ms is too coarse, since the sim publishes at most once per step),
then ``--listeners`` extra subscriber sessions on robot/joint_states in ``--processes`` processes
(tests/soak/listeners.py), each decoding every joint state. The window is ``--idle`` s with the arm
still, then one feeding cycle. What was *published* in the window is the sim's own sequence numbers
(JointState.seq, +1 on every put, dropped or not) from the first to the last this bench saw; each
receiver's loss is the numbers of that range it never got. Prints the recorder's loss (read back from
the finished MCAP), each extra subscriber's count and largest gap, the monitor's heartbeat rate and
gaps, the joint states it judged (SafetyStatus.judged) against those published, its verdict lag, each
process's CPU, and a PASS/FAIL line against the targets. Exits 1 on FAIL.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import DEFAULT_CONFIG, load_config  # noqa: E402
from common.messages import JointState  # noqa: E402
from services.recorder.files import read_messages  # noqa: E402
from services.safety.config import load_safety_config  # noqa: E402
from tests.fuzz.stack import KEYS, FuzzStack  # noqa: E402
from tests.soak.measure import coverage, cpu_seconds, gaps_ms, spread, verdict  # noqa: E402
from tests.soak.probe import Probe, interruptible, run_cycle  # noqa: E402
from tests.support import ServiceProcess  # noqa: E402

RATE_FLOOR = 0.98
"""The sim 'publishes at the rate': sequence numbers per wall second >= this fraction of --rate."""

BEAT_FLOOR = 0.95
"""The monitor 'keeps its rate': heartbeats per wall second >= this fraction of [safety] heartbeat_hz."""


def config_at_rate(rate: float, path: Path) -> tuple[Path, float, float]:
    """config/feeding.toml with [sim] publish_rate_hz = ``rate`` and, above 500 Hz, timestep = 1/rate s;
    the ground truth stays at 250 Hz where that divides ``rate``. Returns the path, the step and the truth rate."""
    text = DEFAULT_CONFIG.read_text()
    step = min(0.002, 1.0 / rate)
    truth = 250.0 if (rate / 250.0).is_integer() else rate
    text, n = re.subn(r"(?m)^timestep = 0\.002\b", f"timestep = {step:g}", text)
    text, m = re.subn(r"(?m)^publish_rate_hz = [0-9.]+", f"publish_rate_hz = {rate:g}", text)
    text, k = re.subn(r"(?m)^truth_rate_hz = [0-9.]+", f"truth_rate_hz = {truth:g}", text)
    assert n == m == k == 1, "config/feeding.toml lacks a [sim] timestep = 0.002, publish_rate_hz or truth_rate_hz line"
    path.write_text(text)
    load_config(path)  # checked as the services will check it
    return path, step, truth


@dataclass
class Phase:
    name: str
    t0_ns: int  # monotonic ns, this process
    t1_ns: int
    seq0: int
    seq1: int

    @property
    def seconds(self) -> float:
        return (self.t1_ns - self.t0_ns) / 1e9


def gate_closures(sim_log: Path, before: datetime) -> list[str]:
    """The sim's log lines where its safety gate left ``ok`` before ``before`` (local time, as the log writes it)."""
    out = []
    for line in sim_log.read_text(errors="replace").splitlines():
        if "safety gate ok ->" in line and datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f") < before:
            out.append(line[24:])
    return out


def _mark(probe: Probe) -> tuple[int, int]:
    return time.monotonic_ns(), probe.latest()[0]


def monitor_lines(
    probe: Probe, phase: Phase, heartbeat_hz: float, js_rate: float
) -> tuple[list[str], dict[str, float]]:
    """The monitor's figures over ``phase``: heartbeat rate and gaps (arrival here), states, joint states judged
    per sim second (its own count over its own stamps: no clock of this process in it), verdict lag."""
    t = np.array(probe.beat_t)
    sel = (t >= phase.t0_ns) & (t <= phase.t1_ns)
    beats = t[sel]
    judged = np.array(probe.beat_judged)[sel]
    stamps = np.array(probe.beat_stamp)[sel]
    lag_ms = np.array(probe.beat_lag)[sel] / 1e6
    states = Counter(s for s, k in zip(probe.beat_states, sel, strict=True) if k)
    rate = beats.size / phase.seconds
    gap = spread(gaps_ms(beats))
    sim_span = (stamps[-1] - stamps[0]) / 1e9 if stamps.size > 1 else 0.0
    judged_rate = float(judged[-1] - judged[0]) / sim_span if sim_span > 0 else 0.0
    lag = spread(lag_ms)
    lines = [
        f"  heartbeats {beats.size} in {phase.seconds:.1f} s: {rate:.1f}/s (nominal {heartbeat_hz:g}); "
        f"gaps {gap.describe('ms')}",
        f"  verdicts {dict(states)}",
        f"  joint states judged {judged_rate:.0f} per sim second of {js_rate:g} published "
        f"({100 * judged_rate / js_rate:.0f} %; the node judges the newest of those waiting)",
        f"  verdict lag (latest joint state here minus the heartbeat's, sim time) {lag.describe('ms')}",
    ]
    figures = {
        "rate": rate,
        "max_gap_ms": gap.max,
        "lag_p99_ms": lag.p99,
        "not_ok": sum(states.values()) - states["ok"],
    }
    return lines, figures


def main() -> int:  # noqa: C901 - one linear script: start, measure, stop, report
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rate", type=float, default=1000.0, help="robot/joint_states rate, Hz (default: 1000)")
    p.add_argument("--listeners", type=int, default=10, help="extra subscribers on robot/joint_states (default: 10)")
    p.add_argument("--processes", type=int, default=10, help="processes they are spread over (default: 10, one each)")
    p.add_argument("--idle", type=float, default=20.0, help="s of wall time with the arm still (default: 20)")
    p.add_argument("--no-cycle", action="store_true", help="no feeding cycle after the idle part")
    p.add_argument("--imperfect", action="store_true", help="the sim's --imperfect (noise, friction, payload)")
    p.add_argument("--dir", type=Path, help="logs, config and recording (default: a temporary directory)")
    args = p.parse_args()
    interruptible()
    root = args.dir or Path(tempfile.mkdtemp(prefix="load-"))
    (root / "logs").mkdir(parents=True, exist_ok=True)
    cfg_path, step, truth = config_at_rate(args.rate, root / "feeding.toml")
    cfg = load_config(cfg_path)
    scfg = load_safety_config(cfg_path)
    per = [args.listeners // args.processes + (i < args.listeners % args.processes) for i in range(args.processes)]
    per = [n for n in per if n]
    print(
        f"load: robot/joint_states at {args.rate:g} Hz (sim physics step {step * 1e3:g} ms, real time; sim/truth/* at "
        f"{truth:g} Hz), recorder, "
        f"{args.listeners} extra subscribers in {len(per)} processes, monitor on; imperfections "
        f"{'on' if args.imperfect else 'off'}; clock: time.monotonic of this process"
    )
    print(f"machine: {os.cpu_count()} CPUs, load average at start {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"logs, config and recording in {root}")
    stack = FuzzStack(
        root / "logs",
        root / "run.mcap",
        speed="1",
        config=cfg_path,
        sim_args=("--imperfect",) if args.imperfect else (),
    )
    listeners: list[ServiceProcess] = []
    phases: list[Phase] = []
    cycle = None
    cpu0: dict[str, float] = {}
    cpu1: dict[str, float] = {}
    window_end = datetime.now()
    try:
        stack.start()
        assert stack.session is not None
        probe = Probe(stack.session, KEYS)
        out = root / "listeners"
        for i, n in enumerate(per):
            listeners.append(
                ServiceProcess(
                    "tests.soak.listeners",
                    ["--connect", stack.hub, "--sessions", str(n), "--name", f"p{i}", "--out", str(out)],
                    root / "logs",
                    name=f"listeners-{i}",
                )
            )

        def ready() -> bool:
            return sum(proc.log().count("ready ") for proc in listeners) >= args.listeners

        stack.wait(ready, 60, f"{args.listeners} extra subscribers' first joint states")
        time.sleep(2.0)  # not a synchronisation: the links settle before the window opens
        procs = {**{n: pr.pid for n, pr in stack.procs.items()}, **{pr.name: pr.pid for pr in listeners}}
        cpu0 = {n: cpu_seconds(pid) for n, pid in procs.items()}
        t0, s0 = _mark(probe)
        deadline = time.monotonic() + args.idle
        stack.wait(lambda: time.monotonic() > deadline, args.idle + 10, "the idle part")
        t1, s1 = _mark(probe)
        phases.append(Phase("idle (arm still)", t0, t1, s0, s1))
        if not args.no_cycle:
            cycle = run_cycle(stack, probe, timeout=180)
            t2, s2 = _mark(probe)
            phases.append(Phase("feeding cycle", t1, t2, s1, s2))
        cpu1 = {n: cpu_seconds(pid) for n, pid in procs.items()}
        window_end = datetime.now()
        time.sleep(1.0)  # what is in flight arrives before the receivers stop
    finally:
        for proc in listeners:
            proc.stop()
        codes = stack.stop()
    if not phases:
        print("FAIL: the stack did not come up; see the logs")
        return 1
    first, last = phases[0].seq0, phases[-1].seq1
    whole = Phase("whole window", phases[0].t0_ns, phases[-1].t1_ns, first, last)
    published = last - first + 1
    print(f"exit codes: {codes}")
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("")
    print(
        f"published: sim sequence numbers {first}..{last} = {published} joint states in {whole.seconds:.1f} s of wall "
        f"time, {published / whole.seconds:.1f}/s (nominal {args.rate:g})"
    )
    if cycle is not None:
        print(
            f"feeding cycle: {cycle.state}, {cycle.reached}/8 waypoints, {cycle.sim_s:.1f} s sim, {cycle.wall_s:.1f} s"
            f" wall {cycle.reason}"
        )
    # The recorder, from the finished file: every raw robot/joint_states message.
    rec_seq, rec_t = [], []
    for m in read_messages(root / "run.mcap", topics=[KEYS.joint_states]):
        rec_seq.append(JointState.decode(m.data).seq)
        rec_t.append(m.log_time_ns)  # the recorder's receive time (wall clock)
    rc = coverage(rec_seq, first, last)
    rec_in = [t for s, t in zip(rec_seq, rec_t, strict=True) if first <= s <= last]
    print("")
    print("| receiver | received | missing | duplicates | out of order | largest gap between arrivals |")
    print("|---|---:|---:|---:|---:|---:|")
    print(
        f"| recorder (MCAP, log time) | {rc.received} | {rc.missing} | {rc.duplicates} | {rc.out_of_order} | "
        f"{spread(gaps_ms(sorted(rec_in))).max:.1f} ms |"
    )
    listener_missing = 0
    for f in sorted((root / "listeners").glob("*.npz")):
        data = np.load(f)
        seq, t_ns = data["seq"], data["t_ns"]
        c = coverage(seq, first, last)
        listener_missing += c.missing
        inside = t_ns[(seq >= first) & (seq <= last)]
        print(
            f"| {f.stem} | {c.received} | {c.missing} | {c.duplicates} | {c.out_of_order} | "
            f"{spread(gaps_ms(inside)).max:.1f} ms |"
        )
    bench_seq, bench_t = np.array(probe.js_seq), np.array(probe.js_t)
    bc = coverage(bench_seq, first, last)
    inside = bench_t[(bench_seq >= first) & (bench_seq <= last)]
    print(
        f"| this bench | {bc.received} | {bc.missing} | {bc.duplicates} | {bc.out_of_order} | "
        f"{spread(gaps_ms(inside)).max:.1f} ms |"
    )
    print("")
    print(f"safety monitor (heartbeat nominal {scfg.heartbeat_hz:g} Hz; stale after {scfg.stale_after_s * 1e3:g} ms):")
    worst: dict[str, float] = {"rate": float("inf"), "max_gap_ms": 0.0, "lag_p99_ms": 0.0, "not_ok": 0.0}
    for ph in phases:
        print(f" {ph.name}:")
        lines, fig = monitor_lines(probe, ph, scfg.heartbeat_hz, args.rate)
        for line in lines:
            print(line)
        worst = {
            "rate": min(worst["rate"], fig["rate"]),
            "max_gap_ms": max(worst["max_gap_ms"], fig["max_gap_ms"]),
            "lag_p99_ms": max(worst["lag_p99_ms"], fig["lag_p99_ms"]),
            "not_ok": worst["not_ok"] + fig["not_ok"],
        }
    print(f"trips and faults entered: {dict(probe.safety_entries) or 'none'} {probe.safety_reasons[:3]}")
    closed = gate_closures(stack.procs["sim"].log_path, window_end)
    print(f"the sim's safety gate closed {len(closed)} times in the window (its log) {closed[:3]}")
    span = whole.seconds
    print(
        "CPU over the window (% of one core): " + ", ".join(f"{n} {100 * (cpu1[n] - cpu0[n]) / span:.0f}" for n in cpu1)
    )
    probe.close()

    checks = [
        (published / whole.seconds >= RATE_FLOOR * args.rate, f"sim rate >= {RATE_FLOOR:.0%} of {args.rate:g} Hz"),
        (rc.missing == 0 and rc.duplicates == 0, "recorder lost nothing (0 missing, 0 duplicated)"),
        (worst["rate"] >= BEAT_FLOOR * scfg.heartbeat_hz, f"heartbeat rate >= {BEAT_FLOOR:.0%} of nominal"),
        (
            worst["max_gap_ms"] < cfg.sim.safety_timeout_s * 1e3,
            f"largest heartbeat gap here < the sim's timeout {cfg.sim.safety_timeout_s * 1e3:g} ms (this process's "
            "own delays count in it)",
        ),
        (worst["lag_p99_ms"] < scfg.stale_after_s * 1e3, f"verdict lag p99 < {scfg.stale_after_s * 1e3:g} ms"),
        (worst["not_ok"] == 0 and not probe.safety_entries, "every heartbeat ok (no trip, no fault)"),
        (
            not any("-> lost" in c for c in closed),
            "the sim's gate never lost the monitor (no heartbeat gap over its timeout, as the sim saw them)",
        ),
        (cycle is None or cycle.state == "done", "the feeding cycle completed"),
        (all(c == 0 for c in codes.values()), "every service exited 0"),
    ]
    return 0 if verdict(checks, note=f"(not a target: the extra subscribers missed {listener_missing} in all)") else 1


if __name__ == "__main__":
    sys.exit(main())
