"""feeding: the umbrella CLI (demo, render, replay, report)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

import numpy as np

from common.cli import install_stop_handlers, setup_logging
from common.config import DEFAULT_CONFIG, load_config
from common.errors import ConfigError, FeedingError
from common.keys import Keys
from common.messages import HEAD_MOTIONS
from common.session import add_session_args, fk_probe
from services.planner.task import STRATEGIES

if TYPE_CHECKING:
    from common.render import SceneState

logger = logging.getLogger(__name__)

COMPOSE_MOUNT = PurePosixPath("/etc/feeding/zenoh")
"""Where docker/compose.yaml mounts each container's own folder of the secure deployment."""
COMPOSE_UID = 1000
"""The image's user (docker/Dockerfile: useradd --uid 1000 feeding): the uid every compose service runs as."""


def _speed(text: str) -> float:
    from services.sim.__main__ import parse_speed

    return parse_speed(text)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="feeding", description="Assistive feeding robot stack: demo and tools.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("demo", help="run every service on localhost, a feeding job, and record it")
    _add_run_args(d)
    d.add_argument(
        "--no-safety",
        action="store_true",
        help="run without the safety monitor (for fast runs at --speed > 1 on a small machine; says so)",
    )
    d.add_argument(
        "--fixed-duration",
        type=float,
        metavar="S",
        help="seconds per planner segment (the paper's 8-10 s, §3.1) instead of the shortest within the limits",
    )
    d.add_argument(
        "--paper-safety", action="store_true", help="the paper's safety monitor exactly (feeding-safety --paper)"
    )
    d.add_argument(
        "--rigid-spoon",
        action="store_true",
        help="the paper's rigid spoon instead of the force-limited holder: gives up the holder's limit on the force a "
        "person moving into the spoon meets (a cough at the lips: 140 N and more; docs/scene.md)",
    )
    d.add_argument(
        "--paper",
        action="store_true",
        help="the paper's configuration: its safety monitor and its rigid spoon (--paper-safety --rigid-spoon)",
    )
    d.add_argument(
        "--head-motion",
        choices=HEAD_MOTIONS,
        help="the person moves: a scripted head motion from the start (feeding-sim --head-motion; docs/scene.md)",
    )
    d.add_argument("--head-seed", type=int, default=0, help="seed of the head motion's parameters (default: 0)")
    d.add_argument(
        "--app",
        type=int,
        nargs="?",
        const=8080,
        metavar="PORT",
        help="serve the feeding app (feeding-app) on http://127.0.0.1:PORT/ (default 8080) and let the person start "
        "each bite from it instead of running one cycle; Ctrl-C stops everything and writes the report (docs/app.md)",
    )

    rep = sub.add_parser(
        "replicate",
        help="the paper's configuration and ours, one demo run each, and a side-by-side table with Table 2",
        description=(
            "Runs two full demo cycles one after the other, each recorded to its own MCAP with its report: "
            "the paper's configuration (planner --fixed-duration 8, safety monitor --paper: the paper's "
            "estimator only) and our default configuration. Writes replication.md and replication.json "
            "(rows: Table 2's metrics; columns: the paper's published value, threshold, each run with "
            "pass/fail) in runs/<UTC time>-replicate/ and prints the table. At --speed 1 (the default: the "
            "safety monitor cannot keep its 50 Hz heartbeat faster on a 2-core machine) it takes two "
            "cycles of wall time plus start-up and reports (about two minutes on a 2-core machine; "
            "docs/replication.md has the measured figures). On a loaded machine "
            "the safety monitor may fault (stale joint states) and abort a cycle: the table then says so."
        ),
    )
    _add_run_args(rep)

    r = sub.add_parser("render", help="write PNG views of the scene, offscreen")
    r.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    r.add_argument("--output", type=Path, default=Path("renders"), help="output directory (default: renders/)")
    r.add_argument("--joints", type=float, nargs=6, metavar="Q", help="arm joint positions, rad (default: home)")
    r.add_argument("--camera", action="append", choices=("overview", "side"), help="camera, repeatable (default: all)")
    r.add_argument("--size", type=int, nargs=2, default=(960, 720), metavar=("W", "H"))
    r.add_argument("mcap", type=Path, nargs="?", help="a recording: draw the arm where it was (with --at or --strip)")
    r.add_argument("--at", type=float, action="append", metavar="T", help="sim time in s of the recording, repeatable")
    r.add_argument("--strip", type=int, metavar="N", help="N frames evenly over the recording, side by side")

    sub.add_parser(
        "replay",
        help="republish a recording's observations at recorded pace under replay/, never its commands unless "
        "--include-commands (see: feeding replay --help)",
        add_help=False,
    )
    h = sub.add_parser("health", help="exit 0 if a service answers on its key (for container health checks)")
    g = h.add_mutually_exclusive_group(required=True)
    g.add_argument("--key", help="a key the service publishes (e.g. sim/status): wait for one sample")
    g.add_argument(
        "--query",
        help=f"a queryable the service serves, asked a valid request ({', '.join(HEALTH_PROBES)}): an answer counts",
    )
    h.add_argument("--timeout", type=float, default=3.0, help="seconds to wait (default: 3)")
    add_session_args(h)

    ro = sub.add_parser("router", help="a Zenoh router in Python (for --router demos and multi-host tests)")
    add_session_args(ro, default_listen=("tcp/127.0.0.1:7447",), default_connect=())
    ro.set_defaults(mode="router")
    ro.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    ro.add_argument(
        "--realtime-priority",
        type=int,
        default=0,
        metavar="N",
        help="SCHED_FIFO priority where permitted, else nice -5 (the router relays the sim's joint states to the "
        "safety monitor, both real-time; default 0: normal priority)",
    )
    # --zenoh-config (add_session_args): a zenohd JSON5 config, e.g. docker/zenoh-router.json5 or the secure
    # router.json5 of `feeding secure-config`, with its access control; --listen/--connect replace its endpoints.

    sc = sub.add_parser(
        "secure-config",
        help="write a secure deployment: per-service credentials, certificates, router config with access control",
        description=(
            "Writes DIR/router/ (the router's config with TLS requiring client certificates, user/password "
            "authentication and the access-control policy) and DIR/<name>/zenoh.json5 with its certificate for "
            "each service (sim, perception, ik, planner, safety, recorder) and for the operator (resets, planner "
            "control, scene commands) and the observer (read-only). Start the router with "
            "`feeding router --zenoh-config DIR/router/router.json5` and each service with "
            "`--zenoh-config DIR/<name>/zenoh.json5`. Secrets are random and new on every run; files with secrets "
            "are 0600. See docs/deployment.md."
        ),
    )
    sc.add_argument("output", type=Path, help="the directory to write (created; its files are replaced)")
    sc.add_argument("--namespace", default="", help="the key prefix the services run under (default: none)")
    sc.add_argument("--host", help="the router's name as clients reach it, in its certificate (default: localhost)")
    sc.add_argument("--bind", help="the address the router listens on (default: 127.0.0.1)")
    sc.add_argument("--port", type=int, help="the router's port (default: 7447)")
    sc.add_argument(
        "--mount",
        type=PurePosixPath,
        help="where each principal's folder is mounted at run time, as the configs name their files "
        "(default: where it is written)",
    )
    sc.add_argument(
        "--tools-host",
        help="the router's name for the operator and observer credentials, used outside the containers "
        "(default: --host)",
    )
    sc.add_argument("--no-tls", action="store_true", help="user/password over plain tcp, no certificates")
    sc.add_argument("--days", type=int, default=30, help="certificate validity in days (default: 30)")
    sc.add_argument(
        "--owner",
        type=int,
        metavar="UID",
        help="give the router's and the services' folders to this uid, the user their processes run as (needs "
        "root unless it is yours; default: whoever runs this; the operator's and observer's always stay theirs)",
    )
    sc.add_argument(
        "--compose",
        action="store_true",
        help="for docker/compose.yaml: --host zenoh --bind 0.0.0.0 --port 7447 --mount /etc/feeding/zenoh "
        f"--tools-host localhost --owner {COMPOSE_UID} (the image's user; write it to docker/generated)",
    )

    rp = sub.add_parser("report", help="dashboard.png, metrics.json and metrics.md from a recording")
    rp.add_argument("mcap", type=Path, help="the recording (finished or cut by a kill)")
    rp.add_argument("--output", type=Path, help="output directory (default: next to the recording)")
    rp.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    rp.add_argument(
        "--no-render",
        action="store_true",
        help="do not draw the scene at the safety trips (trip_<t>.png; drawing needs MUJOCO_GL=egl headless)",
    )
    return p


def _add_run_args(d: argparse.ArgumentParser) -> None:
    """The options of a demo run (demo, replicate)."""
    d.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="feeding TOML config")
    d.add_argument("--speed", type=_speed, default=1.0, help="sim real-time factor, or 'max' (default: 1)")
    d.add_argument(
        "--lockstep",
        action="store_true",
        help="lockstep co-simulation: the sim advances only as the monitor, the perception stand-in, the planner and "
        "the recorder judge its states, as fast as the machine allows and the same in every run; --speed is "
        "ignored (docs/reliability.md)",
    )
    d.add_argument("--runs", type=Path, default=Path("runs"), help="where run directories go (default: runs/)")
    d.add_argument("--namespace", default="", help="key prefix for every service")
    bus = d.add_mutually_exclusive_group()
    bus.add_argument(
        "--secure",
        action="store_true",
        help="the default, named for scripts that say it: a secure deployment generated into the run directory, a "
        "Zenoh router and every service as its client with its own credential (TLS client certificate and password) "
        "under the router's access control (only the planner moves the arm, only the safety service speaks for "
        "safety, resets only from the operator; docs/deployment.md)",
    )
    bus.add_argument(
        "--insecure",
        action="store_true",
        help="the open bus instead: Zenoh peers on loopback (or, with --router, a router) with no credentials and no "
        "access control, so that any process that can reach the bus can read every key and move the arm; said at "
        "start, in logs/demo.log and on the app's page",
    )
    d.add_argument(
        "--router",
        action="store_true",
        help="with --insecure: an open Zenoh router (feeding router) and every service as its client, instead of peers",
    )
    d.add_argument(
        "--strategy",
        choices=STRATEGIES,
        default="hybrid",
        help="the planner's strategy (paper §3.4; default: hybrid)",
    )
    d.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="log level of the services (their logs go to the run directory)",
    )


def _render(args: argparse.Namespace) -> int:
    """0 when the images are written (notes on what the recording lacks go to stderr), 2 when none could be."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    cfg = load_config(args.config)
    if args.mcap is None and (args.at or args.strip):
        raise ConfigError("--at and --strip need a recording: feeding render RUN.mcap --at T")
    notes: list[str] = []
    try:
        # mujoco reads MUJOCO_GL on import, and raises there on a bad value: the import is part of rendering
        from common.render import CAMERAS, render_frames, render_views

        cams = tuple(args.camera) if args.camera else CAMERAS
        if args.mcap is None:
            paths = render_views(
                cfg, args.output, joints=args.joints, cameras=cams, width=args.size[0], height=args.size[1]
            )
        else:
            frames, notes = recorded_frames(args.mcap, at=args.at or [], strip=args.strip or 0)
            paths = render_frames(
                cfg, args.output, frames, cameras=cams, width=args.size[0], height=args.size[1], strip=bool(args.strip)
            )
    except FeedingError:
        raise  # not a recording, nothing in it to draw: main() says why
    except OSError as exc:
        print(f"feeding render: cannot write to {args.output}: {exc}; choose another --output", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - no GL, no EGL, a driver error: each raises its own type
        print(
            f"feeding render: rendering failed ({type(exc).__name__}: {exc}); where there is no display run "
            "with MUJOCO_GL=egl (or osmesa), which needs the EGL (or OSMesa) library",
            file=sys.stderr,
        )
        return 2
    for path in paths:
        print(path)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    return 0


def recorded_frames(mcap: Path, *, at: list[float], strip: int) -> tuple[list[tuple[str, SceneState]], list[str]]:
    """(label, scene state) at the recorded joint states nearest to each time in ``at`` (sim s), or ``strip``
    evenly spaced ones, with the head (and hand) where the recording has them; and notes on what the
    recording lacks, a time outside it among them. RecordingError when ``mcap`` is no recording,
    ConfigError when it has no joint states or no asked time is within it."""
    from services.report.load import load_recording
    from services.report.moments import RecordedScene

    scene = RecordedScene(load_recording(mcap))
    t0, t1 = scene.span()
    times = list(at)
    if strip:
        times += list(np.linspace(t0, t1, strip))
    if not times:
        raise ConfigError("give --at T (sim seconds) or --strip N with a recording")
    frames = []
    notes = list(scene.notes)
    skipped = []
    for want in sorted(times):
        try:
            t, state = scene.at(want)
        except ConfigError as exc:
            skipped.append(str(exc))
            continue
        frames.append((f"t{t:08.3f}", state))
    if not frames:
        raise ConfigError("; ".join(skipped))
    return frames, notes + [f"not drawn: {s}" for s in skipped]


def _router(args: argparse.Namespace) -> int:
    """Run a router-mode Zenoh session until SIGINT/SIGTERM."""
    from common.cli import raise_priority, run_service
    from common.session import listen_endpoints, open_session, options_from_args

    def body(a: argparse.Namespace, stop: threading.Event) -> None:
        if a.zenoh_config is not None and not a.zenoh_config.exists():
            # docker compose up before the deployment was generated: the mounted folder is empty or missing.
            raise ConfigError(
                f"no router config at {a.zenoh_config}: generate the secure deployment first, `feeding secure-config "
                "DIR`, and start the router with --zenoh-config DIR/router/router.json5 (for docker/compose.yaml: "
                "`.venv/bin/feeding secure-config docker/generated --compose`, then `docker compose up` again; "
                "docs/deployment.md)"
            )
        opts = options_from_args(a)
        if a.realtime_priority > 0:  # before the session, so that Zenoh's threads inherit it
            raise_priority(-5, realtime=a.realtime_priority)
        session = open_session(opts)
        try:
            logger.info("zenoh router listening on %s", listen_endpoints(opts))
            stop.wait()
        finally:
            session.close()

    args.mode = "router"
    return run_service("router", args, body)


def _secure_config(args: argparse.Namespace) -> int:
    from services.launcher.policy import PRINCIPALS
    from services.launcher.secure import SecureSpec, generate

    preset = (
        SecureSpec(host="zenoh", bind="0.0.0.0", mount=COMPOSE_MOUNT, tools_host="localhost", owner=COMPOSE_UID)
        if args.compose
        else SecureSpec()
    )
    spec = SecureSpec(
        namespace=args.namespace,
        host=args.host or preset.host,
        bind=args.bind or preset.bind,
        port=args.port or preset.port,
        tls=not args.no_tls,
        mount=args.mount or preset.mount,
        tools_host=args.tools_host or preset.tools_host,
        days=args.days,
        owner=args.owner if args.owner is not None else preset.owner,
    )
    dep = generate(args.output, spec)
    print(f"wrote a secure deployment for {spec.connect} to {dep.root}:")
    print(f"  router: feeding router --zenoh-config {dep.router_config}")
    for name in PRINCIPALS:
        print(f"  {name + ':':<11} --zenoh-config {dep.client_config(name)}")
    if spec.mount is not None:
        print(f"  (the router's and the services' configs name their files under {spec.mount}: mount each there;")
        print(f"   the operator and observer connect to {spec.tools_connect} from where they were written)")
    return 0


HEALTH_PROBES: dict[str, Callable[[], bytes]] = {Keys().ik_fk: fk_probe}  # relative keys: --namespace joins them
"""A valid request per queryable that `feeding health --query` may ask (common.session.fk_probe)."""


def _health(args: argparse.Namespace) -> int:
    """0 when the key delivers a sample (or the queryable a reply) within --timeout, else 1."""
    import time

    from common.session import open_session, options_from_args

    keys = Keys(args.namespace)
    session = open_session(options_from_args(args))
    try:
        if args.query:
            probe = HEALTH_PROBES.get(args.query)
            if probe is None:
                print(f"no health probe for {args.query!r}; known queryables: {sorted(HEALTH_PROBES)}", file=sys.stderr)
                return 2
            replies = list(session.get(keys.join(args.query), payload=probe(), timeout=args.timeout))
            ok = any(r.ok is not None for r in replies)  # an answer, not an error reply
        else:
            got = threading.Event()
            sub = session.declare_subscriber(keys.join(args.key), lambda _s: got.set())
            deadline = time.monotonic() + args.timeout
            ok = got.wait(max(0.0, deadline - time.monotonic()))
            sub.undeclare()
    finally:
        session.close()
    what = args.query or args.key
    print(f"{what}: {'ok' if ok else f'nothing within {args.timeout:g} s'}")
    return 0 if ok else 1


def _report(args: argparse.Namespace) -> int:
    """0 when the report is written (what the recording lacks is in its notes), 2 when nothing could be."""
    from services.report import metrics_markdown, write_report

    try:
        out, rep = write_report(args.mcap, args.output, config=args.config, render_trips=not args.no_render)
    except OSError as exc:
        where = args.output or args.mcap.parent
        print(f"feeding report: cannot write the report in {where}: {exc}; choose another --output", file=sys.stderr)
        return 2
    print(metrics_markdown(rep, args.mcap))
    images = "".join(f", {out / name}" for name in rep.trip_images)
    print(f"wrote {out / 'dashboard.png'}, {out / 'metrics.json'}, {out / 'metrics.md'}{images}")
    if rep.notes:
        print(f"with {len(rep.notes)} notes on what the recording lacks (listed above and in metrics.md)")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "replay":
        from services.recorder.replay import main as replay_main

        return replay_main(argv[1:])
    args = build_parser().parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")  # renders (render, report's trip moments) run headless
    try:
        if args.command == "render":
            return _render(args)
        if args.command == "report":
            return _report(args)
        if args.command == "health":
            return _health(args)
        if args.command == "router":
            return _router(args)
        if args.command == "secure-config":
            return _secure_config(args)
        if args.command in ("demo", "replicate"):
            if args.router and not args.insecure:
                raise ConfigError(
                    "--router alone would run an open bus through a router without credentials: add --insecure for "
                    "that, or leave --router out (the default already runs every service as a client of a router, "
                    "each with its own credential)"
                )
            setup_logging("WARNING", "feeding")
            stop = threading.Event()
            install_stop_handlers(stop)
            if args.command == "replicate":
                from services.launcher.replicate import run_replicate

                return run_replicate(args, stop)
            from services.launcher.demo import run_demo

            return run_demo(args, stop)
    except FeedingError as exc:
        print(f"feeding {args.command}: {exc}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
