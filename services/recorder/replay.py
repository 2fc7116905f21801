"""``feeding replay FILE``: republish a recording at recorded pace, like ``ros2 bag play``, but inert.

Only the msgpack channels are replayed: the exact bytes received, in log-time order, spaced by their
log-time differences divided by ``--rate``; the JSON copies are for Foxglove and are never published.

Inert by default (services/recorder/replay_keys.py): the keys that command or gate motion
(``Keys.commands()``: robot/trajectory, sim/scene, planner/control, safety/**) are withheld, and the
observations go under the ``replay`` namespace, where no live stack listens. ``--namespace NS`` puts
them on NS; ``--include-commands`` publishes the commands too, with a warning.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path

import zenoh

from common.cli import run_service, service_parser
from common.keys import REPLAY_NAMESPACE, Keys
from common.recording.files import RecordedMessage, read_messages, recording_info
from common.session import open_session, options_from_args
from services.recorder.replay_keys import ReplayPlan, due_s, plan_replay

logger = logging.getLogger(__name__)


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def build_parser(prog: str = "feeding replay") -> argparse.ArgumentParser:
    commands = ", ".join(Keys().commands())
    parser = service_parser(
        prog,
        "Republish a recording's msgpack channels at recorded pace (JSON copies are not published), "
        "like ros2 bag play, but inert by default: the keys that command or gate motion "
        f"({commands}) are withheld, and the observations go under the namespace "
        f"'{REPLAY_NAMESPACE}' (e.g. {Keys(REPLAY_NAMESPACE).joint_states}), where no live stack "
        f"listens; watch them with e.g. feeding-viz --namespace {REPLAY_NAMESPACE}. See docs/recording.md.",
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="a finished recording (.mcap)")
    parser.add_argument(
        "--rate",
        type=_positive,
        default=1.0,
        help="speed factor, 2.0 = twice as fast (default 1.0)",
    )
    parser.add_argument("--loop", action="store_true", help="start again at the end, until SIGINT")
    parser.add_argument(
        "--wait-subscribers",
        type=_non_negative,
        default=0.0,
        metavar="SECONDS",
        help="first wait up to SECONDS until every replayed key has a subscriber (default 0)",
    )
    parser.add_argument(
        "--include-commands",
        action="store_true",
        help=f"also publish the keys that command or gate motion ({commands}): a sim, safety service or "
        "planner on the target namespace then acts on them (the arm moves as recorded). Logged as a warning",
    )
    # The shared --namespace (a prefix for every key) here says where the replay goes.
    parser.set_defaults(namespace=REPLAY_NAMESPACE)
    for action in parser._actions:  # noqa: SLF001 - argparse has no public way to reword a shared option
        if action.dest == "namespace":
            action.help = (
                f"publish under this namespace instead of the recorded one (default: {REPLAY_NAMESPACE!r}); "
                "'' is the root namespace. A live stack on NS hears the observations: its safety monitor "
                "trips on a second stream of joint states"
            )
    return parser


def play(
    messages: Iterable[RecordedMessage],
    publishers: dict[str, zenoh.Publisher],
    *,
    rate: float,
    stop: threading.Event,
) -> int:
    """Publish the msgpack messages at recorded pace until done or ``stop``; returns the count."""
    start = time.monotonic()
    first: int | None = None
    n = 0
    for m in messages:
        if m.message_encoding != "msgpack" or m.topic not in publishers:
            continue
        if first is None:
            first = m.log_time_ns
        wait = start + due_s(m.log_time_ns, first, rate) - time.monotonic()
        if (wait > 0 and stop.wait(wait)) or stop.is_set():
            break
        publishers[m.topic].put(m.data)
        n += 1
    return n


def _wait_for_subscribers(publishers: dict[str, zenoh.Publisher], timeout: float, stop: threading.Event) -> None:
    deadline = time.monotonic() + timeout
    while not stop.is_set():
        missing = [k for k, p in publishers.items() if not p.matching_status]
        if not missing:
            return
        if time.monotonic() >= deadline:
            logger.warning("starting anyway; no subscriber yet on %s", ", ".join(missing))
            return
        stop.wait(0.01)


def _log_plan(plan: ReplayPlan, recorded_ns: str, target_ns: str) -> None:
    if plan.withheld:
        logger.info(
            "not replaying %d keys that command or gate motion (%s); --include-commands publishes them",
            len(plan.withheld),
            ", ".join(plan.withheld),
        )
    commands = plan.published_commands()
    if commands:
        logger.warning(
            "--include-commands: publishing keys that command or gate motion (%s); a sim, safety service or "
            "planner on namespace %r acts on them",
            ", ".join(commands),
            target_ns,
        )
    if plan.publish and target_ns == recorded_ns:
        logger.warning(
            "replaying onto the recorded namespace %r: a live stack there hears these observations (its safety "
            "monitor trips on a second stream of joint states)",
            target_ns,
        )


def _declare(session: zenoh.Session, plan: ReplayPlan) -> dict[str, zenoh.Publisher]:
    """A publisher per published topic; a topic that is no Zenoh key (a foreign file's) is skipped."""
    publishers: dict[str, zenoh.Publisher] = {}
    for topic, key in plan.publish.items():
        try:
            publishers[topic] = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        except zenoh.ZError as exc:
            logger.warning("not replaying %r: it is not a valid Zenoh key expression (%s)", topic, exc)
    return publishers


def _replay(args: argparse.Namespace, stop: threading.Event) -> None:
    info = recording_info(args.file)
    recorded_ns = info.metadata.get("namespace", "")
    plan = plan_replay(
        info.raw_topics, recorded_ns=recorded_ns, target_ns=args.namespace, include_commands=args.include_commands
    )
    _log_plan(plan, recorded_ns, args.namespace)
    session = open_session(options_from_args(args))
    try:
        publishers = _declare(session, plan)
        logger.info(
            "replaying %s: %d keys under namespace %r, %.1f s recorded, at rate %g",
            args.file,
            len(publishers),
            args.namespace,
            info.duration_ns / 1e9,
            args.rate,
        )
        if args.wait_subscribers > 0:
            _wait_for_subscribers(publishers, args.wait_subscribers, stop)
        total, t0 = 0, time.monotonic()
        while not stop.is_set() and publishers:
            messages = read_messages(args.file, topics=list(publishers))
            n = play(messages, publishers, rate=args.rate, stop=stop)
            total += n
            if not args.loop or n == 0:
                break
        print(f"replayed {total} messages on {len(publishers)} keys in {time.monotonic() - t0:.2f} s")
    finally:
        session.close()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_service("feeding replay", args, _replay)


if __name__ == "__main__":
    sys.exit(main())
