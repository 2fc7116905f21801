"""feeding-safety: the safety monitor (issue #5; not implemented yet)."""

from __future__ import annotations

import argparse
import logging
import threading

from common.cli import run_service, service_parser
from common.errors import ServiceError

logger = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    return service_parser(
        "feeding-safety",
        "Safety monitor: the paper's impedance monitor and contact estimators, fail-safe holds. "
        "Not implemented yet: tracked as issue #5.",
    )


def _body(args: argparse.Namespace, stop: threading.Event) -> None:
    raise ServiceError("feeding-safety is not implemented yet (issue #5)")


def main(argv: list[str] | None = None) -> int:
    return run_service("safety", build_parser().parse_args(argv), _body)


if __name__ == "__main__":
    raise SystemExit(main())
