"""``feeding-app``: the feeding app, a web page on localhost for the person and the caregiver (docs/app.md)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import threading
import tomllib
from pathlib import Path

import zenoh

from common.cli import run_service, service_parser
from common.config import load_config
from common.errors import ConfigError
from common.keys import Keys
from common.session import open_session, options_from_args
from services.app.bridge import Bridge

logger = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        "feeding-app",
        "The feeding app: a web page (next bite, pause, stop, return home, reset, preferences; operable by one "
        "switch or the keyboard) linked to the bus by a WebSocket. Open http://HOST:PORT/ in a browser.",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to serve the page on (default: 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8080, help="TCP port of the page (default: 8080; 0: any free)")
    parser.add_argument("--no-scene", action="store_true", help="no scene view (no offscreen rendering)")
    parser.add_argument(
        "--operator-link",
        type=Path,
        default=None,
        metavar="PATH",
        help="secure mode: the operator's Zenoh config less its password (app/operator-link.json5 of `feeding "
        "secure-config`); a reset from the page then needs the operator's password, which the router checks",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="the bus is open, without credentials or access control (feeding demo --insecure passes it): the page "
        "says at the top, and the log at start, that any process that can reach the bus can move the arm (said too "
        "whenever the app's own session has no credential)",
    )
    return parser


def open_bus(args: argparse.Namespace, conf: zenoh.Config) -> str:
    """Why the bus the app is on is open ('' when it has no reason to think so): --insecure, or a session without
    a credential (a bus that lets the app in without one lets anyone in)."""
    if args.insecure:
        return "--insecure"
    if not json.loads(conf.get_json("transport/auth/usrpwd/user")):
        return "the app's session has no credential (no --zenoh-config with a user and password)"
    return ""


def _serve(args: argparse.Namespace, stop: threading.Event) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")  # the scene view renders offscreen, before mujoco is imported
    import uvicorn

    from services.app.scene_view import SceneView
    from services.app.web import make_app

    feeding = load_config(args.config)
    link = args.operator_link
    if link is not None and not link.is_file():
        raise ConfigError(f"--operator-link {link}: no such file (app/operator-link.json5 of a secure deployment)")
    opts = options_from_args(args)
    why_open = open_bus(args, opts.to_config())
    if why_open:
        logger.warning(
            "the open bus (%s): any process that can reach the bus can move the arm; the page says so at the top. "
            "Run feeding demo without --insecure for the secure deployment",
            why_open,
        )
    session = open_session(opts)
    try:
        bridge = Bridge(session, Keys(args.namespace), operator_link=link)
        scene = None if args.no_scene else SceneView(feeding, bridge.scene)
        limits = _limits(args.config)
        app = make_app(bridge, scene.png if scene else (lambda: None), limits=limits, open_bus=bool(why_open))
        server = uvicorn.Server(
            uvicorn.Config(app, host=args.host, port=args.port, log_level="warning", lifespan="off")
        )
        thread = threading.Thread(target=server.run, name="app-http", daemon=True)
        thread.start()
        while not server.started and thread.is_alive() and not stop.wait(0.05):
            pass
        if server.started:
            port = server.servers[0].sockets[0].getsockname()[1]
            logger.info("feeding app on http://%s:%d/", args.host, port)
            print(f"feeding app: open http://{args.host}:{port}/", flush=True)
        stop.wait()
        server.should_exit = True
        thread.join(timeout=5.0)
        if scene is not None:
            scene.close()
        bridge.close()
    finally:
        session.close()


def _limits(path: Path) -> dict[str, float]:
    """The ranges of the person's preferences the page offers: [planner] speed_scale_min, mouth_distance_min and
    _max (the planner checks every request against them itself)."""
    with path.open("rb") as f:
        planner = tomllib.load(f).get("planner", {})
    return {
        "speed_min": float(planner.get("speed_scale_min", 1.0)),
        "distance_min": float(planner.get("mouth_distance_min", 0.02)),
        "distance_max": float(planner.get("mouth_distance_max", 0.02)),
    }


def main(argv: list[str] | None = None) -> int:
    return run_service("app", build_parser().parse_args(argv), _serve)


if __name__ == "__main__":
    raise SystemExit(main())
