"""``feeding-recorder``: record every key of a namespace to MCAP, or recover a cut recording.

    feeding-recorder [--output PATH | --output-dir DIR] [zenoh options]
    feeding-recorder --recover FILE

See docs/recording.md.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

from common.cli import add_lockstep_flag, raise_priority, run_service, service_parser
from common.config import load_config
from common.keys import Keys
from common.lockstep import grid_ns
from common.recording.core import RecordingError
from common.recording.files import RecordingFile, recover_file
from common.session import open_session, options_from_args
from services.recorder.node import RecorderNode

logger = logging.getLogger(__name__)

DEFAULT_DIR = Path("runs")
"""Where recordings go without --output: runs/<UTC timestamp>/run.mcap."""

DEFAULT_NICE = -10
"""The recorder's nice increment: ahead of every normal-priority process, behind the SCHED_FIFO ones.

With joint states at 1 kHz and ten subscriber processes beside the stack on two cores, the recorder got
1-2 % of a core, at nice 0 and at nice -10 alike while only the process's nice was set (autogroup
scheduling: common.cli.raise_priority now sets its group's too), wrote 22-155 messages/s against ~2000
arriving and fell minutes behind (bench/load.py, 2026-12-18); with its group at -10 it got 16 % and kept
up. It needs ~90 us per joint state written (in process, idle core), ~15 % of a core at 1 kHz. Not
SCHED_FIFO: a writer draining a backlog is busy for seconds and would starve the IK service and the
observers; under CFS nice -10 weighs ~9x a nice-0 process."""


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        "feeding-recorder",
        "Record every key of the namespace to an MCAP file: the exact msgpack bytes on <key>, "
        "a JSON copy with a JSON schema on <key>/json (for Foxglove). SIGINT/SIGTERM finish the "
        "file; a file cut by a kill is recovered with --recover, or on start when it is --output.",
    )
    out = parser.add_mutually_exclusive_group()
    out.add_argument(
        "--output",
        type=Path,
        metavar="PATH",
        help="recording to write; if it exists unfinished it is recovered and continued "
        "(original kept as PATH.cut); a finished one is never overwritten",
    )
    out.add_argument(
        "--output-dir",
        type=Path,
        metavar="DIR",
        help=f"write DIR/<UTC timestamp>/run.mcap (default: {DEFAULT_DIR})",
    )
    parser.add_argument(
        "--no-3d",
        action="store_true",
        help="do not write the Foxglove 3D channels (/tf, /scene, /joint_states) derived from joint states",
    )
    parser.add_argument(
        "--nice",
        type=int,
        default=DEFAULT_NICE,
        help=f"scheduling priority increment at start (default: {DEFAULT_NICE}, ahead of observers; "
        "needs CAP_SYS_NICE, else a warning; 0: none)",
    )
    parser.add_argument(
        "--recover",
        type=Path,
        metavar="FILE",
        help="rewrite FILE, cut by a kill, as an indexed recording at the same path "
        "(original kept as FILE.cut), print what was recovered and exit",
    )
    add_lockstep_flag(parser)
    return parser


def default_output(directory: Path, now: datetime) -> Path:
    """``directory/<UTC timestamp>/run.mcap``, with a suffix if that folder is taken."""
    stamp = now.astimezone(UTC).strftime("%Y%m%dT%H%M%SZ")
    folder = directory / stamp
    n = 2
    while folder.exists():
        folder = directory / f"{stamp}-{n}"
        n += 1
    return folder / "run.mcap"


def _recover(args: argparse.Namespace, _stop: threading.Event) -> None:
    print(recover_file(args.recover).describe())


def _record(args: argparse.Namespace, stop: threading.Event) -> None:
    raise_priority(args.nice)
    keys = Keys(args.namespace)
    now = datetime.now(UTC)
    path = args.output or default_output(args.output_dir or DEFAULT_DIR, now)
    metadata = {
        "namespace": args.namespace,
        "keys": keys.everything,
        "started_utc": now.isoformat(),
    }
    session = open_session(replace(options_from_args(args), timestamping=True))  # receive times: node.py
    try:
        sim = load_config(args.config).sim
        node = RecorderNode(
            session, keys, lockstep_ns=grid_ns(sim.lockstep.period_s, sim.timestep) if args.lockstep else 0
        )
        try:
            derive = None
            if not args.no_3d:
                from common.recording.scene3d import TypedRecording

                derive = TypedRecording(load_config(args.config), keys)
            out = RecordingFile(path, metadata=metadata, derive=derive)
        except RecordingError as exc:
            node.report(keys.everything, str(exc), 0)
            raise
        if out.resumed is not None:
            logger.warning(
                "%s was unfinished (recorder killed?): kept it as %s and continued it after %s",
                path,
                out.backup,
                out.resumed.describe(),
            )
        try:
            node.run(out.recorder, stop)
        except RecordingError:
            _close_after_failure(out)
            raise
        try:
            out.close()
        except RecordingError as exc:
            node.report(keys.everything, str(exc), 0)
            raise
        logger.info("finished %s (%d messages)", path, out.recorder.messages)
        node.close()
    finally:
        session.close()


def _close_after_failure(out: RecordingFile) -> None:
    try:
        out.close()
    except RecordingError as exc:
        logger.error("could not finish %s either (%s); recover it with --recover", out.path, exc)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.recover is not None:
        if args.output is not None or args.output_dir is not None:
            parser.error("--recover FILE runs alone; drop --output/--output-dir")
        return run_service("feeding-recorder", args, _recover)
    return run_service("feeding-recorder", args, _record)


if __name__ == "__main__":
    sys.exit(main())
