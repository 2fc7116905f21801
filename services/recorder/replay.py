"""``feeding replay FILE``: republish a recording at recorded pace, like ``ros2 bag play``.

Only the msgpack channels are replayed: the exact bytes received, each on its recorded key; the
JSON copies are for Foxglove and are never published. Messages go out in log-time order, spaced
by their log-time differences divided by ``--rate``.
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
from common.keys import Keys
from common.session import open_session, options_from_args
from services.recorder.files import RecordedMessage, read_messages, recording_info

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
    parser = service_parser(
        prog,
        "Republish a recording's msgpack channels at recorded pace (JSON copies are not "
        "published). --namespace NS republishes under NS instead of the recorded namespace.",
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
        help="first wait up to SECONDS until every recorded key has a subscriber (default 0)",
    )
    # None: keep the recorded namespace; service_parser's "" would mean "strip it".
    parser.set_defaults(namespace=None)
    return parser


def remap(topic: str, recorded: str, target: str | None) -> str:
    """The key to republish ``topic`` on: moved from namespace ``recorded`` to ``target``."""
    if target is None or target == recorded:
        return topic
    rest = Keys(recorded).relative(topic)
    return Keys(target).join(rest)


def due_s(log_ns: int, first_ns: int, rate: float) -> float:
    """Seconds after the start at which a message logged at ``log_ns`` is republished."""
    return (log_ns - first_ns) / 1e9 / rate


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
        if m.message_encoding != "msgpack":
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


def _replay(args: argparse.Namespace, stop: threading.Event) -> None:
    info = recording_info(args.file)
    recorded_ns = info.metadata.get("namespace", "")
    session = open_session(options_from_args(args))
    try:
        publishers = {
            t: session.declare_publisher(
                remap(t, recorded_ns, args.namespace),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            for t in info.raw_topics
        }
        logger.info(
            "replaying %s: %d keys, %.1f s recorded, at rate %g",
            args.file,
            len(publishers),
            info.duration_ns / 1e9,
            args.rate,
        )
        if args.wait_subscribers > 0:
            _wait_for_subscribers(publishers, args.wait_subscribers, stop)
        total, t0 = 0, time.monotonic()
        while not stop.is_set():
            messages = read_messages(args.file, topics=info.raw_topics)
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
