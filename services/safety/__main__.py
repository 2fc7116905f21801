"""feeding-safety: the safety monitor (issue #5): contact estimators, latched holds, heartbeat."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import threading

from common.cli import add_lockstep_flag, raise_priority, run_service, serve, service_parser
from common.config import load_config, with_rigid_spoon
from common.keys import Keys
from common.lockstep import grid_ns
from services.safety.config import (
    ESTIMATORS,
    REACTIONS,
    check_safety_config,
    load_safety_config,
    paper_monitor,
    without_person_guard,
)

logger = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    p = service_parser(
        "feeding-safety",
        "Safety monitor: subscribes robot/joint_states, robot/trajectory, sim/status and perception/person; publishes "
        "safety/status (heartbeat) and hold trajectories; answers safety/reset.",
    )
    p.add_argument(
        "--estimators",
        help=f"comma-separated estimators, trip if any trips ({', '.join(ESTIMATORS)}; default: config)",
    )
    p.add_argument("--reaction", choices=REACTIONS, help="reaction near the face (default: config)")
    p.add_argument(
        "--rigid-spoon",
        action="store_true",
        help="the sim runs the paper's rigid spoon: expect no robot/holder signal (default: the force-limited "
        "holder, whose silence is a fault)",
    )
    p.add_argument(
        "--paper",
        action="store_true",
        help="the paper's monitor exactly (§2.5): paper estimator, hold reaction, static head (no person guard)",
    )
    p.add_argument(
        "--no-person-guard",
        action="store_true",
        help="ignore the perceived head and hand (perception/person): contact estimators only",
    )
    add_lockstep_flag(p)
    return p


def _body(args: argparse.Namespace, stop: threading.Event) -> None:
    from services.safety.node import SafetyNode

    cfg = load_config(args.config)
    if args.rigid_spoon:
        cfg = with_rigid_spoon(cfg)
    scfg = load_safety_config(args.config)
    if args.no_person_guard:
        scfg = without_person_guard(scfg)
    if args.paper:
        scfg = paper_monitor(scfg)
    if args.estimators:
        scfg = dataclasses.replace(scfg, estimators=tuple(e.strip() for e in args.estimators.split(",") if e.strip()))
    if args.reaction:
        scfg = dataclasses.replace(scfg, reaction=args.reaction)
    check_safety_config(scfg)
    # A late monitor faults on stale inputs; in lockstep nothing is late (the sim waits), and a real-time process
    # that never idles would starve the rest.
    period_ns = grid_ns(cfg.sim.lockstep.period_s, cfg.sim.timestep) if args.lockstep else 0
    serve(
        args,
        stop,
        lambda session: SafetyNode(cfg, scfg, session, Keys(args.namespace), lockstep_ns=period_ns),
        before_run=lambda: raise_priority(scfg.nice, realtime=0 if args.lockstep else scfg.realtime_priority),
    )


def main(argv: list[str] | None = None) -> int:
    return run_service("safety", build_parser().parse_args(argv), _body)


if __name__ == "__main__":
    raise SystemExit(main())
