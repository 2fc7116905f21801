"""Fuzz the running stack: N seeded malformed cases on every subscribed key and queryable (issue 12, req. 5).

Run:  .venv/bin/python bench/fuzz.py [--per-key 10000] [--seed 12] [--rate 1000] [--speed 1] [--target KEY ...]

Starts the whole stack as processes (sim, recorder, IK, perception, planner, safety) on a loopback
hub, sends each target its cases (tests/fuzz/cases.py) over Zenoh, and prints per target: cases
sent, ErrorReports published per service against those owed, whether every service is alive, the
arm's largest joint displacement and the time taken; then the nominal cycle run afterwards and
what the recording holds. Exits 1 if any assertion of the requirement failed (tests/fuzz/stack.py
Campaign.problems), 0 otherwise.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.fuzz.cases import TARGETS  # noqa: E402
from tests.fuzz.stack import TargetResult, run_campaign  # noqa: E402


def _line(r: TargetResult) -> str:
    owed = ", ".join(f"{s} {r.published[s]}/{n}" for s, n in sorted(r.expected.items()))
    extra = {s: n for s, n in r.published.items() if s not in r.expected}
    if extra:
        owed += f" (unowed: {extra})"
    answers = f" answers {dict(r.answers)}" if r.answers else ""
    alive = "all alive" if all(r.alive.values()) else "DEAD: " + ",".join(n for n, a in r.alive.items() if not a)
    return (
        f"| {r.target} | {r.sent} | {owed}{answers} | {alive} | {r.displacement * 1e3:.3f} mrad | {r.seconds:.1f} s |"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--per-key", type=int, default=10_000, help="cases per target (default: 10000)")
    p.add_argument("--seed", type=int, default=12, help="seed of the case generators (default: 12)")
    p.add_argument("--rate", type=float, default=1000.0, help="cases sent per second (default: 1000)")
    p.add_argument("--speed", default="1", help="the sim's --speed (default: 1, as the demo's test with the monitor)")
    p.add_argument("--target", action="append", choices=[t.name for t in TARGETS], help="only this target (repeatable)")
    p.add_argument("--dir", type=Path, help="where logs and the recording go (default: a temporary directory)")
    args = p.parse_args()
    root = args.dir or Path(tempfile.mkdtemp(prefix="fuzz-"))
    root.mkdir(parents=True, exist_ok=True)
    print(f"fuzz: seed {args.seed}, {args.per_key} cases per target at {args.rate:g}/s, sim --speed {args.speed}")
    print(f"logs and recording in {root}")
    print("| target | sent | ErrorReports published/owed per service | services | arm displacement | time |")
    print("|---|---:|---|---|---:|---:|")
    camp = run_campaign(
        root,
        root / "run.mcap",
        per_key=args.per_key,
        seed=args.seed,
        rate=args.rate,
        speed=args.speed,
        names=args.target,
        progress=lambda r: print(_line(r), flush=True),
    )
    c = camp.cycle
    print(f"sim states during the fuzz: {dict(camp.sim_states)}; monitor verdicts: {dict(camp.safety_states)}")
    print(f"safety after the fuzz: {camp.safety_after}")
    print(f"nominal cycle after: {c.state if c else 'not run'}, {c.reached if c else 0} waypoints reached")
    print(
        f"recording: fuzz payloads missing {camp.missing_in_recording}; {camp.recorded_after} messages after the fuzz"
    )
    print(f"exit codes: {camp.exit_codes}; {camp.seconds:.1f} s wall in all")
    problems = camp.problems()
    for line in problems:
        print(f"FAIL: {line}")
    print("PASS" if not problems else f"{len(problems)} failed assertions")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
