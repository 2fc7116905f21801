"""feeding-viz: bridge the bus to a Foxglove WebSocket server on localhost."""

from __future__ import annotations

import argparse
import threading

from common.cli import run_service, serve, service_parser
from common.config import load_config
from common.keys import Keys


def build_parser() -> argparse.ArgumentParser:
    p = service_parser(
        "feeding-viz",
        "Live view: Zenoh to a Foxglove WebSocket server (frame transforms, the scene as primitives, joint states, "
        "estimated and true force, planner phase). Open Foxglove and connect to ws://127.0.0.1:PORT.",
    )
    p.add_argument("--ws-host", default="127.0.0.1", help="address the WebSocket server binds (default: loopback)")
    p.add_argument("--ws-port", type=int, default=8765, help="WebSocket port (default: 8765; 0 picks a free one)")
    p.add_argument("--tf-rate", type=float, default=50.0, help="frame transforms per sim second (default: 50)")
    return p


def _body(args: argparse.Namespace, stop: threading.Event) -> None:
    from services.viz.node import VizNode

    cfg = load_config(args.config)
    serve(
        args,
        stop,
        lambda session: VizNode(
            cfg, session, Keys(args.namespace), host=args.ws_host, port=args.ws_port, tf_rate_hz=args.tf_rate
        ),
    )


def main(argv: list[str] | None = None) -> int:
    return run_service("viz", build_parser().parse_args(argv), _body)


if __name__ == "__main__":
    raise SystemExit(main())
