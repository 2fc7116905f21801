"""The person-safety campaign (issue "Safe by default", 2 and 6): seeded randomised trials per profile, in process.

Run:  .venv/bin/python bench/person.py [--trials N] [--profile NAME ...] [--seed 0] [--rigid-spoon]
                                       [--jobs 2 | --scheduler tcp://HOST:8786 [--workers N]] [--json PATH]

Default: 100 trials per profile (1000 for the ten), the force-limited spoon holder (config/feeding.toml
[tool.compliance]); ``--rigid-spoon``: the paper's rigid spoon. Profiles (tests/scenarios/campaign.py),
person-caused: lean_in, cough, head_turn, hand_into_robot; robot-caused: hand_seen, hand_unseen,
hand_plate, arm_on_table, mouth_misplaced; and nominal. Each trial runs the planned feeding cycle's
segments with the default monitor in the loop (tests/scenarios/runner.py): the sim's world and
executor, its imperfections on (each trial its own noise seed, also the camera's), the monitor fed
only the perception stand-in's frames. Judged on the sim's truth against the targets by who moves
(tests/scenarios/targets.py), per profile and body region: trials, true contacts (> 0.5 N on the
region), how many of them the sim held (detected), p50 / p99 / max true force against the region's
target, the robot's own speed towards the region at the first contact against its PFL speed for 25 N
(judged where the person moves into the robot outside the head), latency from the first true contact
to the physics step at which the sim holds (sim time; negative: held before the contact), false trips
per hour of nominal feeding. Then the per-profile table (prevented, worst region against ISO, head
speeds) and the CPU seconds one trial of each profile took. The same seed gives the same tables, wherever
the trials run: on Dask distributed (bench/cluster.py), a local cluster of ``--jobs`` worker processes by
default, ``--scheduler`` for a cluster over several machines, ``--jobs 0`` serially in this process.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cluster import engine_name, run_all  # noqa: E402
from tests.scenarios.campaign import PROFILES, TrialResult, generate, run_trial  # noqa: E402
from tests.scenarios.campaign_table import (  # noqa: E402
    cpu_per_trial,
    markdown,
    summary,
    target_markdown,
    target_rows,
)

MIN_PER_PROFILE = 100  # the issue's: >= 100 trials per profile


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--trials",
        type=int,
        help=f"trials in all, split evenly over the profiles (default {MIN_PER_PROFILE} per profile)",
    )
    p.add_argument("--profile", action="append", choices=PROFILES, help="a profile to run (repeatable; default all)")
    p.add_argument("--seed", type=int, default=0, help="the generator's seed (numpy default_rng)")
    p.add_argument("--rigid-spoon", action="store_true", help="the paper's rigid spoon (default: the holder)")
    p.add_argument("--jobs", type=int, default=2, help="a local Dask cluster of N worker processes; 0: serially")
    p.add_argument("--scheduler", help="run on this Dask cluster (tcp://HOST:PORT) instead of a local one")
    p.add_argument("--workers", type=int, default=0, help="with --scheduler: wait for this many workers first")
    p.add_argument("--json", type=Path, help="write every trial's parameters and figures here")
    p.add_argument("--allow-few", action="store_true", help=f"allow fewer than {MIN_PER_PROFILE} trials per profile")
    args = p.parse_args(argv)
    if args.jobs < 0 or args.workers < 0:
        p.error("--jobs and --workers take 0 or more")
    if args.workers and args.scheduler is None:
        p.error("--workers waits for a --scheduler's workers; a local cluster has --jobs of them")
    profiles = tuple(args.profile or PROFILES)
    if args.trials is None:
        args.trials = MIN_PER_PROFILE * len(profiles)
    if args.trials < MIN_PER_PROFILE * len(profiles) and not args.allow_few:
        p.error(f"--trials {args.trials} gives fewer than {MIN_PER_PROFILE} per profile; raise it or --allow-few")
    trials = generate(args.trials, profiles=profiles, seed=args.seed)
    t0 = time.perf_counter()
    calls = [((t,), {"rigid": args.rigid_spoon}) for t in trials]

    def progress(k: int) -> None:
        if k % 10 == 0 or k == len(calls):
            print(f"  {k}/{len(calls)} trials, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)

    done = run_all(run_trial, calls, jobs=args.jobs, scheduler=args.scheduler, workers=args.workers, progress=progress)
    done.sort(key=lambda rw: (PROFILES.index(rw[0].profile), rw[0].index))
    results: list[TrialResult] = [r for r, _ in done]
    where = Counter(w for _, w in done)
    engine = engine_name(args.jobs, args.scheduler)
    wall = time.perf_counter() - t0
    holder = "rigid" if args.rigid_spoon else "force-limited"
    print(f"person-safety campaign: {len(results)} trials, seed {args.seed}, {holder} spoon holder, imperfections on")
    print(target_markdown(results))
    print()
    print(markdown(results))
    cpu = cpu_per_trial(results)
    print("\nCPU s per trial, mean / max: " + "; ".join(f"{k} {a:.1f} / {b:.1f}" for k, (a, b) in cpu.items()))
    sim = sum(r.sim_time for r in results)
    print(f"\n{sim:.0f} s of sim time in {wall:.0f} s wall, {engine}")
    print("trials per worker: " + ", ".join(f"{w} {n}" for w, n in sorted(where.items())))
    print(
        "command: " + shlex.join([".venv/bin/python", "bench/person.py", *(argv if argv is not None else sys.argv[1:])])
    )
    if args.json:
        out = {
            "seed": args.seed,
            "holder": holder,
            "trials_run": len(results),
            "targets": [{**dataclasses.asdict(r), "met": r.met} for r in target_rows(results)],
            "targets_markdown": target_markdown(results),
            "summary": {k: dataclasses.asdict(v) for k, v in summary(results).items()},
            "summary_markdown": markdown(results),
            "cpu_s_per_trial": {k: {"mean": a, "max": b} for k, (a, b) in cpu.items()},
            "wall_s": wall,
            "jobs": args.jobs,
            "engine": engine,
            "trials": [{**dataclasses.asdict(r), "worker": w} for r, w in done],
        }
        args.json.write_text(json.dumps(_clean(out), indent=1, default=str))
    return 0


def _clean(x: object) -> object:
    """NaN (no contact, no hold) as null, so the file is strict JSON."""
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


if __name__ == "__main__":
    raise SystemExit(main())
