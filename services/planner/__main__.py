"""feeding-planner: the hybrid-planner sequencer (paper §2.4, §2.6): PTP for transport, LIN for feeding."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import threading
import time

from common.cli import add_lockstep_flag, raise_priority, run_service, service_parser
from common.config import load_config
from common.errors import ServiceError
from common.impact import impact_model, load_speed_limits
from common.keys import Keys
from common.lockstep import grid_ns
from common.model import build_robot_model
from common.scene import mouth_rest
from common.session import open_session, options_from_args
from services.planner.collision import SceneChecker
from services.planner.node import PlannerNode
from services.planner.sequencer import Start
from services.planner.task import STRATEGIES, load_planner_config

logger = logging.getLogger(__name__)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = service_parser(
        "feeding-planner",
        "Hybrid planner sequencer: the paper's 8-waypoint feeding cycle (PTP transport, LIN feeding), "
        "controlled on planner/control (start, pause, resume, abort), state on planner/status.",
    )
    p.add_argument("--strategy", choices=STRATEGIES, help="planning strategy (default: [planner] strategy)")
    p.add_argument("--cycles", type=_positive_int, default=1, help="feeding cycles per start (default: 1)")
    p.add_argument("--auto", action="store_true", help="start at once, when the sim and the IK service are up")
    p.add_argument(
        "--fixed-duration",
        type=float,
        metavar="S",
        help="seconds per segment (the paper's 8-10 s, §3.1) instead of the shortest within the limits",
    )
    p.add_argument("--no-collision-check", action="store_true", help="do not check planned paths against the scene")
    p.add_argument(
        "--require-safety",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="refuse to start before a safety/status 'ok' has been seen; --no-require-safety runs with no safety "
        "service at all (default: [planner] require_safety, true)",
    )
    add_lockstep_flag(p)
    return p


def _serve(args: argparse.Namespace, stop: threading.Event) -> None:
    feeding = load_config(args.config)
    cfg = load_planner_config(args.config, strategy=args.strategy)
    if args.fixed_duration is not None:
        cfg = dataclasses.replace(cfg, fixed_duration=args.fixed_duration)
        cfg.check()
    if args.require_safety is not None:
        cfg = dataclasses.replace(cfg, require_safety=args.require_safety)
    lockstep_ns = grid_ns(feeding.sim.lockstep.period_s, feeding.sim.timestep) if args.lockstep else 0
    robot = build_robot_model(feeding)
    checker = None if args.no_collision_check else SceneChecker(feeding)
    impact = impact_model(feeding, robot, load_speed_limits(args.config))
    session = open_session(options_from_args(args))
    try:
        node = PlannerNode(
            session,
            Keys(args.namespace),
            cfg,
            robot,
            checker=checker,
            impact=impact,
            cycles=args.cycles,
            joint_velocity=feeding.sim.velocity_limits,
            mouth_rest=mouth_rest(feeding),
            head_rest=feeding.scene.head_center,
            lockstep_ns=lockstep_ns,
        )
        # The mouth follower's hand-overs are timed (docs/planner.md); in lockstep nothing is timed on the wall.
        # Raised once the models are built: built at SCHED_FIFO they took a core from the running services.
        raise_priority(0, realtime=0 if args.lockstep else cfg.realtime_priority)
        try:
            if args.lockstep:
                # The sim waits for this planner from its first step: take part once the IK service answers, and
                # start --auto at the first grid time the monitor says ok (the same sim time in every run).
                deadline = time.monotonic() + cfg.startup_timeout
                while not node.ik_answers():
                    if stop.wait(0.1):
                        return
                    if time.monotonic() > deadline:
                        raise ServiceError(
                            f"--lockstep: no IK service after {cfg.startup_timeout:g} s; start feeding-ik "
                            "(same --connect/--namespace)"
                        )
                node.join_lockstep(args.cycles if args.auto else 0)
            elif args.auto:
                deadline = time.monotonic() + cfg.startup_timeout
                while not node.ready():
                    node.publish_status()  # up and waiting: whoever starts the monitor next can see it
                    if stop.wait(0.1):
                        return
                    if time.monotonic() > deadline:
                        raise ServiceError(
                            f"--auto: no joint_states, no IK service or (require_safety) no safety 'ok' after "
                            f"{cfg.startup_timeout:g} s; start feeding-sim, feeding-ik and feeding-safety "
                            "(same --connect/--namespace)"
                        )
                ok, message = node.planner.apply(Start(cycles=args.cycles))
                if not ok:
                    raise ServiceError(f"--auto: start refused: {message}")
            period = 1.0 / cfg.status_rate_hz
            while not stop.wait(period):
                node.publish_status()
        finally:
            node.close()
    finally:
        session.close()


def main(argv: list[str] | None = None) -> int:
    return run_service("planner", build_parser().parse_args(argv), _serve)


if __name__ == "__main__":
    raise SystemExit(main())
