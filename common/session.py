"""Zenoh session options shared by every CLI, and opening a session from them.

Default: peer mode on loopback with multicast scouting off, so the demo and the
tests need no router. The sim listens on ``DEFAULT_HUB``; every other service
connects to it and listens on an ephemeral loopback port, and Zenoh's gossip
links the peers to each other.
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import dataclass

import zenoh

from common.errors import ConfigError

logger = logging.getLogger(__name__)

DEFAULT_HUB = "tcp/127.0.0.1:7447"
"""The endpoint the sim listens on and the other services connect to by default."""


@dataclass(frozen=True, slots=True)
class SessionOptions:
    """How to open a Zenoh session."""

    mode: str = "peer"  # peer | client | router
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast: bool = False  # multicast scouting; off keeps tests hermetic

    def to_config(self) -> zenoh.Config:
        if self.mode not in ("peer", "client", "router"):
            raise ConfigError(f"--mode must be peer, client or router, not {self.mode!r}")
        if self.mode == "client" and not self.connect:
            raise ConfigError("--mode client needs --connect ENDPOINT (a router or peer to reach)")
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.mode != "client":
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        return conf


def add_session_args(
    parser: argparse.ArgumentParser,
    *,
    default_listen: tuple[str, ...] = ("tcp/127.0.0.1:0",),
    default_connect: tuple[str, ...] = (DEFAULT_HUB,),
) -> None:
    """Add --mode/--connect/--listen/--multicast/--namespace to a parser."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--mode", choices=("peer", "client", "router"), default="peer", help="zenoh session mode (default: peer)"
    )
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default: {', '.join(default_connect) or 'none'})",
    )
    g.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default: {', '.join(default_listen) or 'none'})",
    )
    g.add_argument("--no-connect", action="store_true", help="connect to nothing (ignore the default endpoint)")
    g.add_argument("--multicast", action="store_true", help="enable multicast scouting (off by default)")
    g.add_argument("--namespace", default="", help="key prefix, so several robots share one network (e.g. bed3)")
    parser.set_defaults(_default_listen=default_listen, _default_connect=default_connect)


def options_from_args(args: argparse.Namespace) -> SessionOptions:
    connect = tuple(args.connect) if args.connect else tuple(args._default_connect)
    if args.no_connect:
        connect = ()
    listen = tuple(args.listen) if args.listen else tuple(args._default_listen)
    return SessionOptions(mode=args.mode, connect=connect, listen=listen, multicast=args.multicast)


def open_session(opts: SessionOptions) -> zenoh.Session:
    """Open a Zenoh session; raises ConfigError with a hint when it cannot."""
    try:
        session = zenoh.open(opts.to_config())
    except zenoh.ZError as exc:
        raise ConfigError(
            f"cannot open a zenoh session ({exc}); check --listen/--connect: "
            "is another process already listening on that port?"
        ) from exc
    logger.info("zenoh %s session open (listen=%s connect=%s)", opts.mode, list(opts.listen), list(opts.connect))
    return session
