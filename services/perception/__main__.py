"""feeding-perception: the perception stand-in (issue 11): sim truth in, camera-like person frames out."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import threading

from common.cli import add_lockstep_flag, raise_priority, run_service, serve, service_parser
from common.config import load_config
from common.keys import Keys
from common.lockstep import grid_ns
from services.perception.config import check_perception_config, load_perception_config

logger = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    p = service_parser(
        "feeding-perception",
        "Perception stand-in (a wrist RGB-D camera and a face tracker): subscribes sim/truth/head; publishes "
        "perception/person at the camera's rate, late, noisy, with dropouts and loss of the face at close range.",
    )
    p.add_argument("--rate", type=float, help="Hz of sim time, camera frames (default: config)")
    p.add_argument("--latency", type=float, help="s from capture to publication (default: config)")
    p.add_argument("--noise", type=float, help="m, position noise std per axis (default: config)")
    p.add_argument(
        "--orientation-noise", type=float, help="deg, head pose and facing rotation noise std (default: config)"
    )
    p.add_argument("--dropout", type=float, help="probability a frame is lost (default: config)")
    p.add_argument("--min-range", type=float, help="m, face lost when the camera is nearer (default: config)")
    p.add_argument("--seed", type=int, help="noise and dropout seed (default: config)")
    add_lockstep_flag(p)
    return p


def _body(args: argparse.Namespace, stop: threading.Event) -> None:
    from services.perception.node import PerceptionNode

    cfg = load_perception_config(args.config)
    overrides = {
        "rate_hz": args.rate,
        "latency_s": args.latency,
        "position_noise": args.noise,
        "orientation_noise_deg": args.orientation_noise,
        "dropout": args.dropout,
        "min_range": args.min_range,
        "seed": args.seed,
    }
    cfg = check_perception_config(dataclasses.replace(cfg, **{k: v for k, v in overrides.items() if v is not None}))
    # The guard holds when the face track is older than it allows near the face: frames starved by a busy
    # machine would read as a lost track. A real camera pipeline has hardware of its own.
    sim = load_config(args.config).sim
    period_ns = grid_ns(sim.lockstep.period_s, sim.timestep) if args.lockstep else 0
    serve(
        args,
        stop,
        lambda session: PerceptionNode(cfg, session, Keys(args.namespace), lockstep_ns=period_ns),
        before_run=lambda: raise_priority(0, realtime=0 if args.lockstep else cfg.realtime_priority),
    )


def main(argv: list[str] | None = None) -> int:
    return run_service("perception", build_parser().parse_args(argv), _body)


if __name__ == "__main__":
    raise SystemExit(main())
