"""Delivery to a person who moves (issue 13): N seeded trials per head profile over real processes, one table.

    .venv/bin/python bench/delivery.py                  # 50 trials per profile (about 25 s of sim time each)
    .venv/bin/python bench/delivery.py --trials 5 --profile drift --profile nod

The whole stack runs as processes on loopback Zenoh at ``--speed`` (tests/scenarios/delivery.py):
the sim with its imperfections, the perception stand-in with the default camera, the safety
monitor, the recorder, the IK service and the planner following the perceived mouth. Each trial is
one feeding cycle; the head starts its motion (services/sim/head_motion.py, seed = the trial's)
when the planner heads for near_person. ``gone``: the head turns 75 degrees away and stays.
Judged on the sim's ground truth, which the planner and the monitor never read:

- delivered: the true spoon tip within 1.5 cm of the mouth target (the at_mouth point carried
  along with the true mouth) and within 5 degrees of level for at least 0.5 s;
- time to mouth: sim time from near_person's start to the first delivered moment;
- waits: the planner's announced waits (planner/status waiting); give-ups;
- false trips: safety trips without a true contact over 1 N (on the person, or of the arm with itself);
  peak true force on the person; self-contacts: trials in which the arm touched itself (over 1 N), which
  fail the profile (a planner's fault: a real arm would collide too).

Targets (issue 13): >= 95 % delivered on still, drift and nod; every turn_away ends in a wait and a
resume or a safe give-up; no contact above 25 N.

The trials are feeding cycles back to back on one stack, so the bench also reads each process's
memory (VmRSS, VmHWM from /proc) after every trial and prints it as bench/soak.py does (issue 12,
req. 6): after the first trial, at the end, and the least-squares slope over the second half. The
planner and the recorder also count their live Python objects by type after the first trial and
after the last (common/cli.py, SIGUSR2), and the types that grew most are printed.

A SIGTERM or Ctrl-C ends the campaign after the trial in flight, and the table then shows the trials done
(trial k of every profile runs before trial k + 1 of any, so each has about as many).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.body import PAPER_FORCE_LIMIT_N  # noqa: E402
from common.cli import MEMORY_TRACE_ENV  # noqa: E402
from tests.scenarios.delivery import Judged, NotSettled, Stack, config_with, stack, trial  # noqa: E402
from tests.soak.measure import Memory, memory_growth, memory_table, read_memory  # noqa: E402
from tests.support import wait_for  # noqa: E402

COUNTED = {"planner": "planner", "recorder": "feeding-recorder"}  # services whose live objects are counted

PROFILES = ("still", "drift", "nod", "turn_away", "lean_in", "cough", "gone")
TARGET_DELIVERED = {"still": 0.95, "drift": 0.95, "nod": 0.95}


def _row(profile: str, results: list[Judged]) -> tuple[str, bool]:
    n = len(results)
    delivered = sum(r.delivered for r in results)
    ttm = [r.time_to_mouth for r in results if r.delivered and not math.isnan(r.time_to_mouth)]
    waits = sum(r.waits for r in results)
    waited = sum(r.waits > 0 for r in results)
    gave_up = sum(r.gave_up for r in results)
    false_trips = sum(bool(r.trips) and r.peak_person_n < 1.0 and r.peak_self_n < 1.0 for r in results)
    self_hits = sum(r.peak_self_n >= 1.0 for r in results)
    trips = sum(bool(r.trips) for r in results)
    peak = max((r.peak_person_n for r in results), default=0.0)
    ok = peak <= PAPER_FORCE_LIMIT_N and self_hits == 0
    if profile in TARGET_DELIVERED:
        ok = ok and delivered >= math.ceil(TARGET_DELIVERED[profile] * n)
    if profile == "turn_away":
        ok = ok and all(r.waits > 0 and (r.delivered or r.gave_up) for r in results)
    if profile == "gone":
        ok = ok and all(r.gave_up for r in results)
    t = f"{np.median(ttm):.1f} / {max(ttm):.1f}" if ttm else "–"
    line = (
        f"| {profile} | {n} | {delivered} ({100 * delivered / n:.0f} %) | {t} | {waits} ({waited} trials) | "
        f"{gave_up} | {false_trips} ({trips} trips) | {peak:.1f} | {self_hits} | {'pass' if ok else 'FAIL'} |"
    )
    return line, ok


def _plan(trials: int, profiles: list[str]) -> list[tuple[int, str]]:
    """The trials in the order they run: trial k of every profile before trial k + 1 of any, so a campaign stopped
    early has about as many of each."""
    return [(k, profile) for k in range(trials) for profile in profiles]


def _count_path(st: Stack, folder: Path, name: str, n: int) -> Path:
    return folder / f"{COUNTED[name]}-{st.procs[name].pid}-{n}.json"


def _count_objects(st: Stack, folder: Path, n: int) -> None:
    """Ask the counted services for their object count ``n`` and wait for it (a minute at most)."""
    for name in COUNTED:
        st.procs[name].signal(signal.SIGUSR2)
    for name in COUNTED:
        wait_for(_count_path(st, folder, name, n).exists, 60, f"the {name}'s object count")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=50, help="trials per profile (default: 50)")
    p.add_argument("--profile", action="append", choices=PROFILES, help="a profile (repeatable; default: all)")
    p.add_argument("--seed", type=int, default=0, help="first seed; trial k of a profile uses seed + k")
    p.add_argument("--speed", type=float, default=1.0, help="sim real-time factor (default: 1)")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="the stack in lockstep (as fast as the machine allows, no verdict stale under load; --speed ignored)",
    )
    p.add_argument("--give-up", type=float, default=20.0, help="[planner.mouth] give_up_s (default: 20)")
    p.add_argument(
        "--keep",
        type=Path,
        help="write the config, the services' logs and the MCAP here and keep them (default: a temporary folder)",
    )
    args = p.parse_args(argv)
    profiles = args.profile or list(PROFILES)
    started = time.monotonic()
    stopped: list[
        str
    ] = []  # a SIGTERM or SIGINT ends the campaign after the trial in flight; the table shows those done
    interrupted = ""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda signum, _frame: stopped.append(signal.Signals(signum).name))
    with contextlib.ExitStack() as folder:
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
            tmp = str(args.keep)
        else:
            tmp = folder.enter_context(tempfile.TemporaryDirectory(prefix="delivery-"))
        config = config_with(Path(tmp), give_up_s=args.give_up)
        counts = Path(tmp) / "objects"
        counts.mkdir(exist_ok=True)
        os.environ[MEMORY_TRACE_ENV] = str(counts)  # inherited by the services; nothing runs until signalled
        results: dict[str, list[Judged]] = {k: [] for k in profiles}
        restarts = 0
        memory: list[list[dict[str, Memory]]] = [[]]  # per stack started: after each trial, each process
        with contextlib.ExitStack() as scope:
            st = scope.enter_context(stack(config, Path(tmp), speed=args.speed, lockstep=args.lockstep))
            for k, profile in _plan(args.trials, profiles):
                if stopped:
                    interrupted = f"stopped by {stopped[0]} after {sum(map(len, results.values()))} trials"
                    break
                try:
                    j = trial(st, profile, args.seed + k)
                except AssertionError as exc:  # the stack did not come back: counted, said, and restarted
                    if isinstance(exc, NotSettled) and exc.refused:
                        # The monitor refused every reset: a finding, not a flake. A new stack (a new monitor) would
                        # skip the very check that refused; the campaign stops here, with the monitor's reply.
                        results[profile].append(replace(exc.judged, final=f"{exc.judged.final}; then {exc}"))
                        interrupted = (
                            f"stopped: after {profile} seed {args.seed + k} the monitor refused every reset ({exc})"
                        )
                        print(f"  {interrupted}", flush=True)
                        break
                    print(f"  {profile} seed {args.seed + k}: trial failed: {exc}; restarting the stack", flush=True)
                    if isinstance(exc, NotSettled):  # judged before the stack failed to come back
                        j = replace(exc.judged, final=f"{exc.judged.final}; then {exc}")
                    else:
                        j = Judged(0.0, math.nan, 0.0, 0, False, (f"trial failed: {exc}",), 0.0, "failed")
                    scope.close()
                    restarts += 1
                    st = scope.enter_context(
                        stack(config, Path(tmp) / f"restart{restarts}", speed=args.speed, lockstep=args.lockstep)
                    )
                    memory.append([])  # a new stack: its own series, from its first trial on
                else:
                    memory[-1].append({n: read_memory(pr.pid) for n, pr in st.procs.items() if pr.alive()})
                    if len(memory[-1]) == 1:
                        _count_objects(st, counts, 0)
                results[profile].append(j)
                print(
                    f"  {profile} seed {args.seed + k}: {'delivered' if j.delivered else 'not delivered'} "
                    f"({j.delivered_s:.2f} s, at the mouth after {j.time_to_mouth:.1f} s), "
                    f"mouth moved {j.mouth_moved * 100:.1f} cm, waits {j.waits}, "
                    f"peak {j.peak_person_n:.1f} N on the person"
                    f"{f', the arm into itself at {j.peak_self_n:.1f} N' if j.peak_self_n >= 1.0 else ''}, "
                    f"{j.final}{', trips: ' + '; '.join(j.trips) if j.trips else ''}",
                    flush=True,
                )
            growth: dict[str, list[str]] = {}
            if not interrupted and all(
                _count_path(st, counts, name, 0).exists() for name in COUNTED
            ):  # the last stack's first count
                _count_objects(st, counts, 1)
                for name in COUNTED:
                    growth[name] = memory_growth(_count_path(st, counts, name, 0), _count_path(st, counts, name, 1))
    wall = time.monotonic() - started
    print()
    print(
        "| profile | trials | delivered | time to mouth s p50 / max | waits | give-ups | false trips | "
        "peak true N | self-contacts | targets |"
    )
    print("|---|---:|---:|---|---|---:|---|---:|---:|---|")
    all_ok = True
    for profile in profiles:
        if not results[profile]:
            continue
        line, ok = _row(profile, results[profile])
        all_ok &= ok
        print(line)
    print()
    print(
        f"{sum(len(v) for v in results.values())} trials in {wall:.0f} s wall "
        f"{'in lockstep' if args.lockstep else f'at --speed {args.speed:g}'}, "
        f"{restarts} stack restart(s) after a trial the stack did not come back from"
    )
    series = max(memory, key=len)  # the longest-lived stack's
    if len(series) >= 4:
        print(f"\nmemory over {len(series)} cycles back to back on one stack (VmRSS):")
        print("\n".join(memory_table(series)[0]))
    else:
        print("(fewer than 4 trials on one stack: no memory slope)")
    for name, lines in growth.items():
        print(f"{name}: live Python objects grown from the first trial to the last on its stack:")
        for line in lines:
            print(f"  {line}")
    print(f"command: .venv/bin/python bench/delivery.py {' '.join(argv if argv is not None else sys.argv[1:])}")
    if interrupted:
        print(f"{interrupted} (of {args.trials} per profile)")
    print("PASS" if all_ok else "FAIL")
    return 0 if all_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
