"""What every service CLI shares: argparse options, logging, clean shutdown.

A service's ``main()`` builds its parser with :func:`service_parser`, then
calls :func:`run_service` with a function that, given the parsed args and a
stop event, opens its session, runs until the event is set, and closes it.
SIGINT and SIGTERM set the event; a second signal exits at once.
"""

from __future__ import annotations

import argparse
import logging
import os
import queue
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import zenoh

from common.config import DEFAULT_CONFIG
from common.errors import FeedingError
from common.session import DEFAULT_HUB, add_session_args, open_session, options_from_args

logger = logging.getLogger(__name__)


def service_parser(
    prog: str,
    description: str,
    *,
    default_listen: tuple[str, ...] = ("tcp/127.0.0.1:0",),
    default_connect: tuple[str, ...] = (DEFAULT_HUB,),
) -> argparse.ArgumentParser:
    """A parser with the shared --config, --log-level and Zenoh options."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument(
        "--config", type=Path, default=DEFAULT_CONFIG, help=f"feeding TOML config (default: {DEFAULT_CONFIG})"
    )
    parser.add_argument(
        "--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"), help="log level (default: INFO)"
    )
    add_session_args(parser, default_listen=default_listen, default_connect=default_connect)
    return parser


def add_lockstep_flag(parser: argparse.ArgumentParser) -> None:
    """``--lockstep``: take part in the sim's lockstep co-simulation (common/lockstep.py)."""
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="take part in lockstep co-simulation: the sim (feeding-sim --lockstep) waits for this service to judge "
        "each grid time of sim time; real-time scheduling is off (docs/reliability.md)",
    )


def setup_logging(level: str, name: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level),
        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def install_stop_handlers(stop: threading.Event) -> None:
    """SIGINT/SIGTERM set ``stop``; a second one exits immediately.

    The handler does not set ``stop`` itself: it runs in the main thread between two bytecodes,
    maybe while that thread holds the event's own lock inside ``stop.wait()``, and ``Event.set``
    would then wait for that lock for ever (measured: 7 of 200 processes looping on
    ``stop.wait(0.0002)`` hung on one SIGINT). It hands the signal to a thread through a
    ``queue.SimpleQueue``, whose ``put`` is safe in a signal handler."""
    received: list[int] = []
    relay: queue.SimpleQueue[int] = queue.SimpleQueue()

    def set_stop() -> None:
        relay.get()
        stop.set()

    threading.Thread(target=set_stop, name="stop-on-signal", daemon=True).start()

    def handler(signum: int, _frame: object) -> None:
        if received:
            logger.warning("second signal %d: exiting now", signum)
            raise SystemExit(130)
        received.append(signum)
        logger.info("signal %d: shutting down", signum)
        relay.put(signum)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


MEMORY_TRACE_ENV = "FEEDING_MEMORY_TRACE"
"""A folder: every service started with it in its environment counts its live objects there on SIGUSR2."""


def install_memory_trace(name: str) -> None:
    """With ``$FEEDING_MEMORY_TRACE`` set to a folder, SIGUSR2 writes this process's live objects there.

    A diagnostic for memory growth (``bench/soak.py --trace-memory``): each SIGUSR2 writes, to
    ``<folder>/<name>-<pid>-<n>.json``, the number and the shallow size of the objects the garbage
    collector tracks (containers and instances: where a Python leak grows), by type, after a full
    collection. Nothing runs until asked: tracemalloc, tried first, slowed the planner's motion
    planning from ~0.1 s to 2.6 s and made it miss its hand-overs. Written under another name, then
    renamed, so a reader never sees half a file; on its own thread, never in the signal handler.
    """
    folder = os.environ.get(MEMORY_TRACE_ENV)
    if not folder:
        return
    import gc
    import json

    requests: queue.SimpleQueue[int] = queue.SimpleQueue()

    def dump() -> None:
        n = 0
        while True:
            requests.get()
            gc.collect()
            count: dict[str, list[int]] = {}
            for obj in gc.get_objects():
                kind = type(obj)
                entry = count.setdefault(f"{kind.__module__}.{kind.__qualname__}", [0, 0])
                entry[0] += 1
                entry[1] += sys.getsizeof(obj, 0)
            path = Path(folder) / f"{name}-{os.getpid()}-{n}.json"
            part = path.with_name(path.name + ".part")
            part.write_text(json.dumps(count))
            part.rename(path)
            logger.info("memory trace: %d live objects counted in %s", sum(c for c, _ in count.values()), path)
            n += 1

    threading.Thread(target=dump, name="memory-trace", daemon=True).start()
    signal.signal(signal.SIGUSR2, lambda signum, frame: requests.put(signum))


def raise_priority(increment: int, *, realtime: int = 0) -> None:
    """Run this process ahead of the others, where permitted.

    ``realtime`` > 0: every thread of the process (and each it starts later) gets SCHED_FIFO at that
    priority, as a robot's control loop does: a busy machine then delays it by microseconds, not the
    tens of milliseconds a nice value still allows under CFS. Only for a loop that sleeps most of the
    time (a FIFO thread that never blocks takes a whole core). Where that is refused, or with
    ``realtime`` 0, the nice value changes by ``increment`` (negative: ahead). Both need root or
    CAP_SYS_NICE (or RLIMIT_RTPRIO / RLIMIT_NICE); without them, a warning and normal priority.
    """
    if realtime > 0:
        try:
            param = os.sched_param(realtime)
            for tid in os.listdir("/proc/self/task"):  # threads already started (imports may start some)
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, param)
        except OSError as exc:
            logger.warning("could not get real-time scheduling (SCHED_FIFO %d: %s): using nice", realtime, exc)
        else:
            logger.info("scheduling: SCHED_FIFO priority %d", realtime)
            return
    if increment == 0:
        return
    try:
        now = os.nice(increment)
    except OSError as exc:
        logger.warning("could not change scheduling priority by %d (%s): running at normal priority", increment, exc)
        return
    logger.info("scheduling priority: nice %d%s", now, _autogroup_nice(now))


AUTOGROUP = Path("/proc/sys/kernel/sched_autogroup_enabled")
OWN_AUTOGROUP = Path("/proc/self/autogroup")


def autogroup_in_effect() -> bool:
    """Whether CFS shares this process's CPU by autogroup: enabled, and the process in no CPU cgroup of its own.

    The kernel prints nothing in /proc/self/autogroup for a task in a non-root CPU cgroup (a container's,
    say), where the cgroup, not the session, is the group that shares.
    """
    try:
        return AUTOGROUP.read_text().strip() == "1" and bool(OWN_AUTOGROUP.read_text().strip())
    except OSError:
        return False


def _autogroup_nice(nice: int) -> str:
    """Give this process's autogroup the nice value ``nice`` too, where that is what decides; a note for the log.

    With autogroup scheduling (Linux's default on desktops and on this machine) CFS first shares the CPU
    equally between autogroups, one per session, and only then by nice within each: every service the
    launcher or the tests start is its own session, so a process's nice alone changes nothing against the
    others (the recorder at nice -10 beside ten busy subscribers still got 1-2 % of a core; bench/load.py).
    A session leader owns its autogroup and sets the group's nice (/proc/self/autogroup); a process in
    someone else's session (a shell's) leaves the group alone and competes by nice inside it.
    """
    if not autogroup_in_effect():
        return ""
    if os.getsid(0) != os.getpid():
        return " (inside its session's autogroup)"
    try:
        OWN_AUTOGROUP.write_text(str(nice))
    except OSError as exc:
        return f" (its autogroup's nice is unchanged: {exc})"
    return ", and its autogroup too"


class Node(Protocol):
    """A service's thin node: runs until ``stop`` is set, then releases what it declared."""

    def run(self, stop: threading.Event) -> None: ...

    def close(self) -> None: ...


def serve(
    args: argparse.Namespace,
    stop: threading.Event,
    make_node: Callable[[zenoh.Session], Node],
    *,
    before_run: Callable[[], None] | None = None,
) -> None:
    """Open the session from the CLI options, build the node on it, run it, and close both, always.

    ``before_run``: called once the node is built, before it runs (:func:`raise_priority` there: a process still
    building its models at SCHED_FIFO took a core from the running ones; a monitor's heartbeat came 202 ms late)."""
    session = open_session(options_from_args(args))
    try:
        node = make_node(session)
        if before_run is not None:
            before_run()
        try:
            node.run(stop)
        finally:
            node.close()
    finally:
        session.close()


def run_service(
    name: str, args: argparse.Namespace, body: Callable[[argparse.Namespace, threading.Event], None]
) -> int:
    """Run ``body(args, stop)`` with logging and signals set up; map errors to exit codes."""
    setup_logging(args.log_level, name)
    stop = threading.Event()
    install_stop_handlers(stop)
    install_memory_trace(name)
    try:
        body(args, stop)
    except FeedingError as exc:
        logger.error("%s", exc)
        return 2
    except KeyboardInterrupt:
        return 130
    logger.info("%s stopped", name)
    return 0
