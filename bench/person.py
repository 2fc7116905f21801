"""The person-safety campaign (issue 11): seeded randomised trials per profile, in process, imperfections on.

Run:  .venv/bin/python bench/person.py [--trials 240] [--profile NAME ...] [--seed 0] [--rigid-spoon]
                                       [--jobs 2] [--json PATH]

Profiles (tests/scenarios/campaign.py): lean_in, cough, hand_seen, hand_unseen, hand_plate,
head_turn, mouth_misplaced, nominal. Each trial runs the planned feeding cycle's segments with
the default monitor in the loop (tests/scenarios/runner.py): the sim's world and executor, its
imperfections on (each trial its own noise seed), the sim's exact head and hand fed to the
monitor (until the perception track lands). Per profile: trials; those with a true contact
(> 0.5 N on the person) and how many of them the monitor held (detected); threats held before
any contact (prevented); latency from the first true contact to the physics step at which the sim
holds (sim time; negative: held before the contact); peak true force per touched body region
(p50 / p99 / max over the trials that touched it); the worst region against its ISO/TS 15066 limit;
trials over 25 N; false trips (nominal: per hour of nominal feeding); the actual peak head speed
towards the spoon (head profiles).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import shlex
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.scenarios.campaign import PROFILES, Trial, TrialResult, generate, run_trial  # noqa: E402
from tests.scenarios.campaign_table import markdown, summary  # noqa: E402

MIN_PER_PROFILE = 30


def _run(args: tuple[Trial, bool]) -> TrialResult:
    trial, rigid = args
    return run_trial(trial, rigid=rigid)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=240, help="trials in all, split evenly over the profiles")
    p.add_argument("--profile", action="append", choices=PROFILES, help="a profile to run (repeatable; default all)")
    p.add_argument("--seed", type=int, default=0, help="the generator's seed (numpy default_rng)")
    p.add_argument("--rigid-spoon", action="store_true", help="the paper's rigid spoon (default: the holder)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes")
    p.add_argument("--json", type=Path, help="write every trial's parameters and figures here")
    p.add_argument("--allow-few", action="store_true", help=f"allow fewer than {MIN_PER_PROFILE} trials per profile")
    args = p.parse_args(argv)
    profiles = tuple(args.profile or PROFILES)
    if args.trials < MIN_PER_PROFILE * len(profiles) and not args.allow_few:
        p.error(f"--trials {args.trials} gives fewer than {MIN_PER_PROFILE} per profile; raise it or --allow-few")
    trials = generate(args.trials, profiles=profiles, seed=args.seed)
    t0 = time.perf_counter()
    work = [(t, args.rigid_spoon) for t in trials]
    results: list[TrialResult] = []
    with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
        for k, r in enumerate(pool.imap_unordered(_run, work, chunksize=1), 1):
            results.append(r)
            if k % 10 == 0 or k == len(work):
                print(f"  {k}/{len(work)} trials, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    results.sort(key=lambda r: (PROFILES.index(r.profile), r.index))
    wall = time.perf_counter() - t0
    holder = "rigid" if args.rigid_spoon else "force-limited"
    print(f"person-safety campaign: {len(results)} trials, seed {args.seed}, {holder} spoon holder, imperfections on")
    print(markdown(results))
    sim = sum(r.sim_time for r in results)
    print(f"\n{sim:.0f} s of sim time in {wall:.0f} s wall on {args.jobs} jobs")
    print(
        "command: " + shlex.join([".venv/bin/python", "bench/person.py", *(argv if argv is not None else sys.argv[1:])])
    )
    if args.json:
        out = {
            "seed": args.seed,
            "holder": holder,
            "summary": {k: dataclasses.asdict(v) for k, v in summary(results).items()},
            "trials": [dataclasses.asdict(r) for r in results],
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
