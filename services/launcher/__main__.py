"""feeding: the umbrella CLI (demo, render, replay, report)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from pathlib import Path

from common.cli import install_stop_handlers, setup_logging
from common.config import DEFAULT_CONFIG, load_config
from common.errors import FeedingError

logger = logging.getLogger(__name__)


def _speed(text: str) -> float:
    from services.sim.__main__ import parse_speed

    return parse_speed(text)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="feeding", description="Assistive feeding robot stack: demo and tools.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("demo", help="run every service on localhost, a feeding job, and record it")
    d.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="feeding TOML config")
    d.add_argument("--speed", type=_speed, default=1.0, help="sim real-time factor, or 'max' (default: 1)")
    d.add_argument("--runs", type=Path, default=Path("runs"), help="where run directories go (default: runs/)")
    d.add_argument("--namespace", default="", help="key prefix for every service")
    d.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="log level of the services (their logs go to the run directory)",
    )

    r = sub.add_parser("render", help="write PNG views of the scene, offscreen")
    r.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    r.add_argument("--output", type=Path, default=Path("renders"), help="output directory (default: renders/)")
    r.add_argument("--joints", type=float, nargs=6, metavar="Q", help="arm joint positions, rad (default: home)")
    r.add_argument("--camera", action="append", choices=("overview", "side"), help="camera, repeatable (default: all)")
    r.add_argument("--size", type=int, nargs=2, default=(960, 720), metavar=("W", "H"))

    sub.add_parser("replay", help="republish a recording at recorded pace (see: feeding replay --help)", add_help=False)
    rp = sub.add_parser("report", help="dashboard.png, metrics.json and metrics.md from a recording")
    rp.add_argument("mcap", type=Path, help="the recording (finished or cut by a kill)")
    rp.add_argument("--output", type=Path, help="output directory (default: next to the recording)")
    rp.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    return p


def _render(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from services.sim.render import CAMERAS, render_views

    cams = tuple(args.camera) if args.camera else CAMERAS
    paths = render_views(
        load_config(args.config), args.output, joints=args.joints, cameras=cams, width=args.size[0], height=args.size[1]
    )
    for path in paths:
        print(path)
    return 0


def _report(args: argparse.Namespace) -> int:
    from services.report import metrics_markdown, write_report

    out, rep = write_report(args.mcap, args.output, config=args.config)
    print(metrics_markdown(rep, args.mcap))
    print(f"wrote {out / 'dashboard.png'}, {out / 'metrics.json'}, {out / 'metrics.md'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "replay":
        from services.recorder.replay import main as replay_main

        return replay_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        if args.command == "render":
            return _render(args)
        if args.command == "report":
            return _report(args)
        if args.command == "demo":
            from services.launcher.demo import run_demo

            setup_logging("WARNING", "feeding")
            stop = threading.Event()
            install_stop_handlers(stop)
            return run_demo(args, stop)
    except FeedingError as exc:
        print(f"feeding {args.command}: {exc}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
