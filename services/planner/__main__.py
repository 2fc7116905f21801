"""feeding-planner: the hybrid-planner sequencer (issue #4; not implemented yet)."""

from __future__ import annotations

import argparse
import logging
import threading

from common.cli import run_service, service_parser
from common.errors import ServiceError

logger = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    return service_parser(
        "feeding-planner",
        "Hybrid planner sequencer: the paper's 8-waypoint feeding cycle (PTP transport, LIN feeding). "
        "Not implemented yet: tracked as issue #4.",
    )


def _body(args: argparse.Namespace, stop: threading.Event) -> None:
    raise ServiceError("feeding-planner is not implemented yet (issue #4); `feeding demo` runs a scripted trajectory")


def main(argv: list[str] | None = None) -> int:
    return run_service("planner", build_parser().parse_args(argv), _body)


if __name__ == "__main__":
    raise SystemExit(main())
