"""CLI: ``python -m tests.scenarios [NAME ...] [--monitor paper,default,...] [--perfect]``."""

from __future__ import annotations

import argparse

from tests.scenarios.definitions import SCENARIOS
from tests.scenarios.table import MONITORS, markdown, run_all


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.scenarios", description="Run the safety ground-truth scenarios.")
    p.add_argument("names", nargs="*", help=f"scenarios (default: all): {', '.join(SCENARIOS)}")
    p.add_argument("--monitor", default="paper,default", help=f"comma-separated, of {', '.join(MONITORS)}")
    p.add_argument("--perfect", action="store_true", help="turn the sim's imperfections off")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    args = p.parse_args(argv)
    if args.list:
        for s in SCENARIOS.values():
            print(f"{s.name:22s} {s.doc}")
        return 0
    names = args.names or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    mons = [m.strip() for m in args.monitor.split(",") if m.strip()]
    bad = [m for m in mons if m not in MONITORS]
    if unknown or bad:
        p.error(f"unknown scenario(s) {unknown} or monitor(s) {bad}; see --list")
    print(markdown(run_all(mons, names, imperfect=not args.perfect)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
