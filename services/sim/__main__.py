"""feeding-sim: the MuJoCo simulation of the UR5e feeding scene as a Zenoh service."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import threading

from common.cli import raise_priority, run_service, serve, service_parser
from common.config import load_config, with_rigid_spoon
from common.errors import ConfigError
from common.keys import Keys
from common.lockstep import CONSUMERS
from common.messages import HEAD_MOTIONS
from common.session import DEFAULT_HUB

logger = logging.getLogger(__name__)


def parse_speed(text: str) -> float:
    """'max' -> 0 (as fast as possible), else a positive real-time factor."""
    if text == "max":
        return 0.0
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed takes a number or 'max', not {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError("--speed must be > 0 (or 'max')")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = service_parser(
        "feeding-sim",
        "MuJoCo sim of the UR5e feeding scene: publishes robot/joint_states, sim/status and its ground truth "
        "(sim/truth/contacts, sim/truth/head), executes robot/trajectory.",
        default_listen=(DEFAULT_HUB,),
        default_connect=(),
    )
    p.add_argument("--speed", type=parse_speed, default=1.0, help="real-time factor, or 'max' (default: 1)")
    p.add_argument("--viewer", action="store_true", help="open MuJoCo's passive viewer (needs a display)")
    p.add_argument(
        "--require-safety",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="refuse motion until the one trusted feeding-safety says ok; --no-require-safety: a bare sim that "
        "moves with no monitor until one appears (default: [sim] require_safety, true)",
    )
    p.add_argument(
        "--imperfect",
        action="store_true",
        help="turn on [sim.imperfections]: sensor noise, joint friction, a 10 %% payload mismatch",
    )
    p.add_argument(
        "--rigid-spoon",
        action="store_true",
        help="the paper's rigid spoon instead of the default force-limited holder ([tool.compliance]): it gives up "
        "the holder's limit on the force a moving person meets (docs/scene.md); start feeding-safety with it too",
    )
    p.add_argument(
        "--head-motion",
        choices=HEAD_MOTIONS,
        default=None,
        help="play a scripted head motion from the start (default: [sim] head_motion); docs/scene.md",
    )
    p.add_argument(
        "--head-seed", type=int, default=None, help="seed of the head motion (default: [sim] head_motion_seed)"
    )
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many sim seconds (default: run)")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="advance only as fast as the registered consumers (safety, perception, planner, recorder started with "
        "--lockstep) judge the states: deterministic, as fast as the machine allows; --speed is ignored "
        "([sim.lockstep], docs/reliability.md)",
    )
    p.add_argument(
        "--lockstep-wait",
        type=_consumers,
        default=(),
        metavar="NAMES",
        help="with --lockstep: comma-separated consumers to wait for before the first step (e.g. safety,planner)",
    )
    return p


def _consumers(text: str) -> tuple[str, ...]:
    names = tuple(n for n in text.split(",") if n)
    unknown = [n for n in names if n not in CONSUMERS]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown lockstep consumers {unknown}; known: {', '.join(CONSUMERS)}")
    return names


def _body(args: argparse.Namespace, stop: threading.Event) -> None:
    from services.sim.node import SimNode, SimOptions

    cfg = load_config(args.config)
    if args.imperfect:
        imp = dataclasses.replace(cfg.sim.imperfections, enabled=True)
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, imperfections=imp))
    if args.rigid_spoon:
        cfg = with_rigid_spoon(cfg)
    if args.head_motion is not None or args.head_seed is not None:
        motion = cfg.sim.head_motion if args.head_motion is None else args.head_motion
        seed = cfg.sim.head_motion_seed if args.head_seed is None else args.head_seed
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, head_motion=motion, head_motion_seed=seed))
    # It stands in for the arm's real-time controller: late states read as stale. Real-time only when paced
    # at real time or slower: unpaced (--speed 0) its loop never sleeps, and faster than real time it needs
    # speed x ~15 % of a core (bench/sim.py), so at 4-8x a FIFO sim would take a core from everything else.
    if args.lockstep_wait and not args.lockstep:
        raise ConfigError("--lockstep-wait needs --lockstep")
    paced = 0 < args.speed <= 1 and not args.lockstep
    required = cfg.sim.require_safety if args.require_safety is None else args.require_safety
    opts = SimOptions(
        speed=0.0 if args.lockstep else args.speed,
        viewer=args.viewer,
        duration=args.duration,
        require_safety=required,
        lockstep=args.lockstep,
        lockstep_wait=args.lockstep_wait,
    )
    serve(
        args,
        stop,
        lambda session: SimNode(cfg, session, Keys(args.namespace), opts),
        before_run=lambda: raise_priority(cfg.sim.nice, realtime=cfg.sim.realtime_priority if paced else 0),
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_service("sim", args, _body)


if __name__ == "__main__":
    raise SystemExit(main())
