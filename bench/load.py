"""Load: robot/joint_states at 1 kHz with the recorder and ten extra subscribers (issue 12, requirement 6).

Run:  .venv/bin/python bench/load.py [--rate 1000] [--listeners 10] [--processes 10] [--idle 20]
                                     [--no-cycle] [--imperfect] [--dir DIR]

Starts the real stack as processes on a loopback hub (tests/fuzz/stack.py: sim at real time, recorder,
IK, perception, planner, safety monitor), with the sim publishing at ``--rate`` (its config: the
physics step becomes 1/rate where 2 ms is too coarse, since the sim publishes at most once per step),
then ``--listeners`` extra subscriber sessions on robot/joint_states in ``--processes`` processes
(tests/soak/listeners.py), each decoding every joint state. The window is ``--idle`` s with the arm
still, then one feeding cycle. Rates and gaps are judged on the recorder's clock, read back from the
finished MCAP: the Zenoh timestamp its session gave each sample on arrival (wall clock, taken in Zenoh's
receive path, before any Python). Not this bench's own arrivals: this process runs at normal priority
beside a saturated machine and fell seconds behind, which once made a sim at 1 kHz look like 50/s.
What was *published* in the window is the sim's own sequence numbers (JointState.seq, +1 on every put,
dropped or not) from the first to the last the recorder logged in it; the sim's own witness is the
real-time factor it reports on sim/status (sim seconds per wall second, one joint state per step).
Each receiver's loss is the numbers of that range it never got. Prints the recorder's loss, each extra
subscriber's count and largest gap, the monitor's heartbeat rate and gaps, the joint states it judged
(SafetyStatus.judged) against those published, the verdicts' age at the sim's gate (SimStatus.verdict_age_ms:
sim time at a heartbeat's arrival minus that of the state it judged), each process's CPU, and a PASS/FAIL
line against the targets. Exits 1 on FAIL.
"""

from __future__ import annotations

import argparse
import math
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
from common.messages import JointState, SafetyStatus, SimStatus  # noqa: E402
from common.recording.files import read_messages  # noqa: E402
from services.safety.config import load_safety_config  # noqa: E402
from tests.fuzz.stack import KEYS, FuzzStack  # noqa: E402
from tests.soak.measure import coverage, cpu_seconds, gaps_ms, spread, verdict  # noqa: E402
from tests.soak.probe import Probe, interruptible, run_cycle  # noqa: E402
from tests.support import ServiceProcess  # noqa: E402

RATE_FLOOR = 0.98
"""The sim 'publishes at the rate': sequence numbers per wall second (the recorder's clock) >= this fraction of
--rate, and so is its own real-time factor on sim/status, median over the window."""

BEAT_FLOOR = 0.95
"""The monitor 'keeps its rate': heartbeats per wall second >= this fraction of [safety] heartbeat_hz."""


def config_at_rate(rate: float, path: Path) -> tuple[Path, float, float]:
    """config/feeding.toml with [sim] publish_rate_hz = ``rate``, the control period at least that fast and the
    longest physics step no longer than the default's on which ``rate`` falls on whole steps (1 kHz: 0.25 ms); the
    ground truth stays at 250 Hz where that divides ``rate``. Returns the path, the step and the truth rate."""
    text = DEFAULT_CONFIG.read_text()
    base = load_config(DEFAULT_CONFIG).sim
    # The longest step no longer than the default's on which ``rate`` falls every n steps, in whole ns.
    n = math.ceil(round(1.0 / (rate * base.timestep), 9))
    while not (1e9 / (rate * n)).is_integer():
        n += 1
    step = 1.0 / (rate * n)
    truth = 250.0 if (rate / 250.0).is_integer() else rate
    text, n = re.subn(r"(?m)^timestep = [0-9.]+", f"timestep = {step:g}", text)
    text, m = re.subn(r"(?m)^publish_rate_hz = [0-9.]+", f"publish_rate_hz = {rate:g}", text)
    text, k = re.subn(r"(?m)^truth_rate_hz = [0-9.]+", f"truth_rate_hz = {truth:g}", text)
    control = max(base.control_rate_hz, rate)  # the sim publishes at the end of a control period
    text, c = re.subn(r"(?m)^control_rate_hz = [0-9.]+", f"control_rate_hz = {control:g}", text)
    assert n == m == k == c == 1, "config/feeding.toml lacks a [sim] timestep, publish, truth or control rate line"
    path.write_text(text)
    load_config(path)  # checked as the services will check it
    return path, step, truth


@dataclass
class Phase:
    name: str
    t0_ns: int  # wall clock (time.time_ns), as the recorder's log times
    t1_ns: int

    @property
    def seconds(self) -> float:
        return (self.t1_ns - self.t0_ns) / 1e9


@dataclass
class Recorded:
    """What the recorder logged, with its log times (ns, wall clock): the bench's observer."""

    js_seq: np.ndarray
    js_t: np.ndarray
    js_stamp: np.ndarray
    beat_t: np.ndarray
    beats: list[SafetyStatus]
    rtf_t: np.ndarray
    rtf: np.ndarray
    age_ms: np.ndarray  # SimStatus.verdict_age_ms where given, at the same log times (nan: none arrived)


def read_recording(path: Path) -> Recorded:
    js: list[tuple[int, int, int]] = []
    beats: list[tuple[int, SafetyStatus]] = []
    rtf: list[tuple[int, float, float]] = []
    for m in read_messages(path, topics=[KEYS.joint_states, KEYS.safety_status, KEYS.sim_status]):
        if m.topic == KEYS.joint_states:
            state = JointState.decode(m.data)
            js.append((state.seq, m.log_time_ns, state.stamp_ns))
        elif m.topic == KEYS.safety_status:
            beats.append((m.log_time_ns, SafetyStatus.decode(m.data)))
        else:
            st = SimStatus.decode(m.data)
            age = float("nan") if st.verdict_age_ms is None else st.verdict_age_ms
            rtf.append((m.log_time_ns, st.real_time_factor, age))
    table = np.array(js, dtype=np.int64).reshape(-1, 3)
    return Recorded(
        table[:, 0],
        table[:, 1],
        table[:, 2],
        np.array([t for t, _ in beats], dtype=np.int64),
        [b for _, b in beats],
        np.array([t for t, _, _ in rtf], dtype=np.int64),
        np.array([r for _, r, _ in rtf], dtype=np.float64),
        np.array([a for _, _, a in rtf], dtype=np.float64),
    )


def gate_closures(sim_log: Path, before: datetime) -> list[str]:
    """The sim's log lines where its safety gate left ``ok`` before ``before`` (local time, as the log writes it)."""
    out = []
    for line in sim_log.read_text(errors="replace").splitlines():
        if "safety gate ok ->" in line and datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f") < before:
            out.append(line[24:])
    return out


def monitor_lines(
    rec: Recorded, phase: Phase, heartbeat_hz: float, js_rate: float
) -> tuple[list[str], dict[str, float]]:
    """The monitor's figures over ``phase``: heartbeat rate and gaps (the recorder's clock), states, joint states
    judged per sim second (its own count over its own stamps), verdict age at the gate (sim time)."""
    sel = (rec.beat_t >= phase.t0_ns) & (rec.beat_t <= phase.t1_ns)
    beats = rec.beat_t[sel]
    chosen = [b for b, k in zip(rec.beats, sel, strict=True) if k]
    judged = np.array([b.judged for b in chosen], dtype=np.int64)
    stamps = np.array([b.stamp_ns for b in chosen], dtype=np.int64)
    # the verdict's age where it counts, at the sim's gate (sim/status, the oldest since the previous status)
    at_gate = (rec.rtf_t >= phase.t0_ns) & (rec.rtf_t <= phase.t1_ns) & ~np.isnan(rec.age_ms)
    lag_ms = rec.age_ms[at_gate]
    states = Counter(b.state for b in chosen)
    rate = beats.size / phase.seconds
    gap = spread(gaps_ms(beats))
    own = spread(gaps_ms(stamps))  # the monitor's own cadence: sim time between the states it judged
    sim_span = (stamps[-1] - stamps[0]) / 1e9 if stamps.size > 1 else 0.0
    judged_rate = float(judged[-1] - judged[0]) / sim_span if sim_span > 0 else 0.0
    lag = spread(lag_ms)
    lines = [
        f"  heartbeats {beats.size} in {phase.seconds:.1f} s: {rate:.1f}/s (nominal {heartbeat_hz:g}); "
        f"gaps at the recorder {gap.describe('ms')}",
        f"  gaps between the states judged (the heartbeats' stamps, sim time) {own.describe('ms')}",
        f"  verdicts {dict(states)}",
        f"  joint states judged {judged_rate:.0f} per sim second of {js_rate:g} published "
        f"({100 * judged_rate / js_rate:.0f} %; the node judges the newest of those waiting)",
        f"  verdict age at the sim's gate (sim time at arrival minus the judged state's; the oldest per sim/status) "
        f"{lag.describe('ms')}",
    ]
    figures = {
        "rate": rate,
        "max_gap_ms": own.max,
        "lag_p99_ms": lag.p99,
        "not_ok": sum(states.values()) - states["ok"],
    }
    return lines, figures


def _mark() -> int:
    return time.time_ns()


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
        f"{'on' if args.imperfect else 'off'}; clock: the recorder's (Zenoh timestamps on arrival, from the MCAP)"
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
        t0 = _mark()
        deadline = time.monotonic() + args.idle
        stack.wait(lambda: time.monotonic() > deadline, args.idle + 10, "the idle part")
        t1 = _mark()
        phases.append(Phase("idle (arm still)", t0, t1))
        if not args.no_cycle:
            cycle = run_cycle(stack, probe, timeout=180)
            t2 = _mark()
            phases.append(Phase("feeding cycle", t1, t2))
        cpu1 = {n: cpu_seconds(pid) for n, pid in procs.items()}
        window_end = datetime.now()
        time.sleep(1.0)  # what is in flight arrives before the receivers stop
    finally:
        for proc in listeners:
            proc.stop(timeout=30.0)  # each writes its arrivals on the way out, on a loaded machine
        codes = stack.stop()
    if not phases:
        print("FAIL: the stack did not come up; see the logs")
        return 1
    whole = Phase("whole window", phases[0].t0_ns, phases[-1].t1_ns)
    rec = read_recording(root / "run.mcap")
    inside = (rec.js_t >= whole.t0_ns) & (rec.js_t <= whole.t1_ns)
    if np.count_nonzero(inside) < 2:
        print("FAIL: the recorder logged no joint states in the window; see the logs")
        return 1
    first, last = int(rec.js_seq[inside].min()), int(rec.js_seq[inside].max())
    span_s = float(rec.js_t[inside].max() - rec.js_t[inside].min()) / 1e9
    published = last - first + 1
    js_rate = (published - 1) / span_s
    in_rtf = (rec.rtf_t >= whole.t0_ns) & (rec.rtf_t <= whole.t1_ns) & (rec.rtf > 0)
    rtf = spread(rec.rtf[in_rtf])
    print(f"exit codes: {codes}")
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("")
    print(
        f"published: sim sequence numbers {first}..{last} = {published} joint states in {span_s:.1f} s of the "
        f"recorder's clock, {js_rate:.1f}/s (nominal {args.rate:g})"
    )
    print(
        f"the sim's own real-time factor (sim/status, each over a wall second; x {args.rate:g} joint states/s): "
        f"{rtf.describe('')}"
    )
    if cycle is not None:
        print(
            f"feeding cycle: {cycle.state}, {cycle.reached}/8 waypoints, {cycle.sim_s:.1f} s sim, {cycle.wall_s:.1f} s"
            f" wall {cycle.reason}"
        )
    # The recorder, from the finished file: every raw robot/joint_states message.
    rc = coverage(rec.js_seq, first, last)
    rec_in = rec.js_t[(rec.js_seq >= first) & (rec.js_seq <= last)]
    print("")
    print("| receiver | received | missing | duplicates | out of order | largest gap between arrivals |")
    print("|---|---:|---:|---:|---:|---:|")
    print(
        f"| recorder (MCAP, log time) | {rc.received} | {rc.missing} | {rc.duplicates} | {rc.out_of_order} | "
        f"{spread(gaps_ms(np.sort(rec_in))).max:.1f} ms |"
    )
    listener_missing = 0
    for f in sorted(f for f in (root / "listeners").glob("*.npz") if not f.name.endswith(".part.npz")):
        try:
            data = np.load(f)
            seq, t_ns = data["seq"], data["t_ns"]
        except (OSError, ValueError) as exc:  # a listener killed while writing (it writes a temporary, then renames)
            print(f"| {f.stem} | unreadable: {exc} | | | | |")
            continue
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
        f"| this bench (normal priority; not a target) | {bc.received} | {bc.missing} | {bc.duplicates} | "
        f"{bc.out_of_order} | {spread(gaps_ms(inside)).max:.1f} ms |"
    )
    print("")
    print(f"safety monitor (heartbeat nominal {scfg.heartbeat_hz:g} Hz; stale after {scfg.stale_after_s * 1e3:g} ms):")
    worst: dict[str, float] = {"rate": float("inf"), "max_gap_ms": 0.0, "lag_p99_ms": 0.0, "not_ok": 0.0}
    for ph in phases:
        print(f" {ph.name}:")
        lines, fig = monitor_lines(rec, ph, scfg.heartbeat_hz, args.rate)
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
        (
            js_rate >= RATE_FLOOR * args.rate and rtf.median >= RATE_FLOOR,
            f"sim rate >= {RATE_FLOOR:.0%} of {args.rate:g} Hz (recorder's clock) and its real-time factor too",
        ),
        (rc.missing == 0 and rc.duplicates == 0, "recorder lost nothing (0 missing, 0 duplicated)"),
        (worst["rate"] >= BEAT_FLOOR * scfg.heartbeat_hz, f"heartbeat rate >= {BEAT_FLOOR:.0%} of nominal"),
        (
            worst["max_gap_ms"] < cfg.sim.safety_timeout_s * 1e3,
            f"largest gap between the states the monitor judged (sim time) < the sim's timeout "
            f"{cfg.sim.safety_timeout_s * 1e3:g} ms",
        ),
        (
            worst["lag_p99_ms"] < scfg.stale_after_s * 1e3,
            f"verdict age at the gate p99 < {scfg.stale_after_s * 1e3:g} ms",
        ),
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
