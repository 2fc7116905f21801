"""``feeding replicate``: the paper's configuration and ours, one full demo run each, side by side.

Run 1 ("paper"): the planner with fixed 8 s segments (paper §3.1: 8-10 s) and
the safety monitor with the paper's estimator only (§2.5, ``--paper``). Run 2
("ours"): the default configuration. Each is a ``feeding demo`` run (same
machinery, services.launcher.demo) recorded to its own MCAP with its own
report; the side-by-side table (services/report/compare.py) goes to
``replication.md`` and ``replication.json`` in the run directory.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from common.errors import FeedingError

PAPER_SEGMENT_S = 8.0  # s per segment in the paper's configuration (§3.1: 8-10 s)


@dataclass(frozen=True, slots=True)
class RunSpec:
    label: str  # directory name and table column key
    heading: str  # table column heading
    fixed_duration: float | None  # s per planner segment; None: the planner's shortest within its limits
    paper_safety: bool  # the paper's safety monitor exactly (feeding-safety --paper) and its rigid spoon


RUNS = (
    RunSpec("paper", f"our run, paper config ({PAPER_SEGMENT_S:g} s segments, paper estimator)", PAPER_SEGMENT_S, True),
    RunSpec("ours", "our run, default config", None, False),
)


@dataclass
class RunResult:
    spec: RunSpec
    mcap: Path
    wall_s: float  # wall-clock seconds of the whole run (start-up to shutdown)
    error: str  # why the cycle did not finish ('' if it did)
    metrics: dict[str, dict]  # metrics.json entries by key


def _one(args: argparse.Namespace, stop: threading.Event, spec: RunSpec, root: Path) -> RunResult:
    from services.launcher.demo import Demo
    from services.report import write_report

    ns = argparse.Namespace(
        **vars(args), fixed_duration=spec.fixed_duration, paper_safety=spec.paper_safety, rigid_spoon=spec.paper_safety
    )
    ns.no_safety = False
    demo = Demo(ns, stop, run_dir=root / spec.label, report=False)
    demo.say(f"\n=== {spec.label}: {spec.heading}")
    t0 = time.monotonic()
    error = ""
    try:
        demo.run()
    except FeedingError as exc:  # an aborted cycle (a trip, say) still has a recording worth a report
        error = str(exc).splitlines()[0]
        demo.say(f"{spec.label}: the cycle did not finish: {error}")
        demo.stop_services()
    except KeyboardInterrupt:
        demo.stop_services()
        raise
    wall = time.monotonic() - t0
    metrics: dict[str, dict] = {}
    try:
        out, rep = write_report(demo.mcap, config=args.config, render_trips=True)
        metrics = {m["key"]: m for m in rep.to_json()["metrics"]}
        demo.say(f"{spec.label}: report in {out} ({wall:.0f} s of wall time)")
    except (FeedingError, OSError, ValueError) as exc:
        error = error or f"report failed: {exc}"
    return RunResult(spec, demo.mcap, wall, error, metrics)


def replication_markdown(results: list[RunResult], table: str, *, command: str, started: str) -> str:
    lines = [
        "# Replication: the paper's Table 2 beside our runs",
        "",
        f"Command: `{command}`, started {started}.",
        "",
        table.rstrip(),
        "",
        "Runs:",
    ]
    for r in results:
        status = "cycle finished" if not r.error else f"cycle NOT finished: {r.error}"
        lines.append(f"- {r.spec.label} ({r.spec.heading}): {r.mcap}, {r.wall_s:.0f} s wall, {status}")
    return "\n".join(lines) + "\n"


def run_replicate(args: argparse.Namespace, stop: threading.Event) -> int:
    from services.report.compare import side_by_side, table_json, table_markdown

    started = datetime.now(UTC)
    root = Path(args.runs) / (started.strftime("%Y%m%dT%H%M%SZ") + "-replicate")
    root.mkdir(parents=True, exist_ok=True)
    print(f"feeding replicate: run directory {root}", flush=True)
    results: list[RunResult] = []
    try:
        for spec in RUNS:
            results.append(_one(args, stop, spec, root))
    except KeyboardInterrupt:
        print("interrupted: every service stopped; no table written", file=sys.stderr, flush=True)
        return 130
    rows = side_by_side({r.spec.label: r.metrics for r in results})
    table = table_markdown(
        rows, {r.spec.label: r.spec.heading for r in results}, outcome={r.spec.label: r.error for r in results}
    )
    command = "feeding " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["replicate"] else "feeding replicate"
    md = replication_markdown(results, table, command=command, started=started.strftime("%Y-%m-%d %H:%M UTC"))
    (root / "replication.md").write_text(md)
    doc = {
        "command": command,
        "started": started.isoformat(),
        "runs": [{"label": r.spec.label, "mcap": str(r.mcap), "wall_s": r.wall_s, "error": r.error} for r in results],
        "rows": table_json(rows),
    }
    (root / "replication.json").write_text(json.dumps(doc, indent=2) + "\n")
    print("\n" + md, flush=True)
    print(f"wrote {root / 'replication.md'}, {root / 'replication.json'}", flush=True)
    return 0 if all(not r.error for r in results) else 1
