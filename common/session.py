"""Zenoh session options shared by every CLI, and opening a session from them.

Default: peer mode on loopback with multicast scouting off, so the demo and the
tests need no router. The sim listens on ``DEFAULT_HUB``; every other service
connects to it and listens on an ephemeral loopback port, and Zenoh's gossip
links the peers to each other.

``--zenoh-config FILE`` takes the session from a Zenoh JSON5 file instead: a
router's or a client's credentials, TLS certificates and endpoints (secure mode,
docs/deployment.md). Only the options given explicitly on the command line then
replace the file's values; the defaults above do not apply.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import zenoh

from common.errors import ConfigError
from common.messages import FkRequest

logger = logging.getLogger(__name__)

DEFAULT_HUB = "tcp/127.0.0.1:7447"
"""The endpoint the sim listens on and the other services connect to by default."""

MODES = ("peer", "client", "router")


@dataclass(frozen=True, slots=True)
class SessionOptions:
    """How to open a Zenoh session."""

    mode: str = "peer"  # peer | client | router; "" with zenoh_config: what the file says
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast: bool = False  # multicast scouting; off keeps tests hermetic
    zenoh_config: Path | None = None  # a Zenoh JSON5 file; the fields above replace its values only where set
    timestamping: bool = False  # stamp each sample that arrives without a Zenoh timestamp (the recorder's receive time)

    def to_config(self) -> zenoh.Config:
        if self.zenoh_config is not None:
            return self._from_file(self.zenoh_config)
        if self.mode not in MODES:
            raise ConfigError(f"--mode must be peer, client or router, not {self.mode!r}")
        if self.mode == "client" and not self.connect:
            raise ConfigError("--mode client needs --connect ENDPOINT (a router or peer to reach)")
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.mode != "client":
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.timestamping:
            conf.insert_json5("timestamping/enabled", "true")
        return conf

    def _from_file(self, path: Path) -> zenoh.Config:
        try:
            conf = zenoh.Config.from_file(str(path))
        except (zenoh.ZError, OSError) as exc:
            raise ConfigError(
                f"cannot load the zenoh config {path}: {exc}; check the path and its JSON5 against zenoh's schema"
            ) from exc
        if self.mode:
            if self.mode not in MODES:
                raise ConfigError(f"--mode must be peer, client or router, not {self.mode!r}")
            conf.insert_json5("mode", json.dumps(self.mode))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.listen and effective_mode(conf) != "client":
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.multicast:
            conf.insert_json5("scouting/multicast/enabled", "true")
        if self.timestamping:
            conf.insert_json5("timestamping/enabled", "true")
        if json.loads(conf.get_json("transport/auth/usrpwd/password")) and os.stat(path).st_mode & (
            stat.S_IRWXG | stat.S_IRWXO
        ):
            logger.warning("%s holds a password and others may read it: chmod 600 %s", path, path)
        return conf


def effective_mode(conf: zenoh.Config) -> str:
    """The mode a config opens in (Zenoh's default, peer, when it names none)."""
    mode = json.loads(conf.get_json("mode"))
    return str(mode) if mode else "peer"


def add_session_args(
    parser: argparse.ArgumentParser,
    *,
    default_listen: tuple[str, ...] = ("tcp/127.0.0.1:0",),
    default_connect: tuple[str, ...] = (DEFAULT_HUB,),
) -> None:
    """Add --mode/--connect/--listen/--multicast/--namespace/--zenoh-config to a parser."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--mode",
        choices=MODES,
        default=None,
        help="zenoh session mode (default: peer, or what --zenoh-config says)",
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
    g.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="JSON5",
        help="open the session from this Zenoh JSON5 file (credentials, TLS, endpoints: `feeding secure-config` "
        "writes one per service); --mode/--connect/--listen given too replace its values, no default applies",
    )
    parser.set_defaults(_default_listen=default_listen, _default_connect=default_connect)


def options_from_args(args: argparse.Namespace) -> SessionOptions:
    if args.zenoh_config is not None:
        if args.no_connect:
            raise ConfigError("--no-connect with --zenoh-config: set connect/endpoints in the file instead")
        return SessionOptions(
            mode=args.mode or "",
            connect=tuple(args.connect or ()),
            listen=tuple(args.listen or ()),
            multicast=args.multicast,
            zenoh_config=args.zenoh_config,
        )
    connect = tuple(args.connect) if args.connect else tuple(args._default_connect)
    if args.no_connect:
        connect = ()
    listen = tuple(args.listen) if args.listen else tuple(args._default_listen)
    return SessionOptions(mode=args.mode or "peer", connect=connect, listen=listen, multicast=args.multicast)


def open_session(opts: SessionOptions) -> zenoh.Session:
    """Open a Zenoh session; raises ConfigError with a hint when it cannot."""
    conf = opts.to_config()
    mode = effective_mode(conf)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        if opts.zenoh_config is not None and mode == "client":
            hint = f"is the router up, and do the credentials and certificates in {opts.zenoh_config} match its own?"
        else:
            hint = "check --listen/--connect: is another process already listening on that port?"
        raise ConfigError(f"cannot open a zenoh session ({exc}); {hint}") from exc
    listen = "[]" if mode == "client" else conf.get_json("listen/endpoints")
    logger.info("zenoh %s session open (listen=%s connect=%s)", mode, listen, conf.get_json("connect/endpoints"))
    return session


def listen_endpoints(opts: SessionOptions) -> str:
    """Where a session from ``opts`` listens, as its config says (for log lines)."""
    return ", ".join(opts.listen) if opts.zenoh_config is None else opts.to_config().get_json("listen/endpoints")


def track_token(alive: set[str], sample: zenoh.Sample) -> frozenset[str]:
    """Apply one liveliness sample to ``alive`` (the last chunks of the tokens alive); the set as it is now."""
    name = str(sample.key_expr).rsplit("/", 1)[-1]
    if sample.kind == zenoh.SampleKind.PUT:
        alive.add(name)
    else:
        alive.discard(name)
    return frozenset(alive)


FK_PROBE_POSITIONS = (0.0,) * 6
"""rad: the joint positions of the IK service's health probe (any inside the limits: only the answer counts)."""


def fk_probe() -> bytes:
    """A real ik/fk request, the probe that shows the IK service serving (a garbage payload made it log a
    warning and publish an error at every check)."""
    return FkRequest(positions=FK_PROBE_POSITIONS).encode()


def ik_answers(session: zenoh.Session, key: str, timeout: float) -> bool:
    """The IK service at ``key`` (its ik/fk) answers the probe with a pose within ``timeout`` s (an error reply:
    no)."""
    return any(r.ok is not None for r in session.get(key, payload=fk_probe(), timeout=timeout))
