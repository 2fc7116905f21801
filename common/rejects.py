"""Refused input, one way for every node: logged, and published as an ErrorReport on the service's errors key.

A payload that does not decode, or decodes to something that cannot be a measurement, is never acted on:
the node says why (the key it came on, the reason, its size) where its sender and the recorder see it, and
goes on. :meth:`Rejects.decoded` is the decode-or-report step every callback starts with.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TypeVar

import zenoh

from common.errors import DecodeError, ValidationError
from common.messages import ErrorReport, Message

M = TypeVar("M", bound=Message)


class Rejects:
    """A node's refused inputs, on ``publisher`` (its ``<service>/errors``), stamped by ``stamp_ns()``."""

    def __init__(
        self,
        publisher: zenoh.Publisher,
        service: str,
        stamp_ns: Callable[[], int],
        logger: logging.Logger,
        *,
        log_format: str = "%s: %s",
    ) -> None:
        self.publisher = publisher
        self.service = service
        self.stamp_ns = stamp_ns  # the node's latest sim time (0 before it has one)
        self.logger = logger  # the node's own, so the log says who refused
        self.log_format = log_format  # key, reason

    def report(self, key: str, reason: str, size: int = 0, *, stamp_ns: int | None = None) -> ErrorReport:
        """Log the refusal and publish it; the report, for a queryable's ``reply_err``."""
        self.logger.warning(self.log_format, key, reason)
        report = ErrorReport.about(
            stamp_ns=self.stamp_ns() if stamp_ns is None else stamp_ns,
            service=self.service,
            key=key,
            reason=reason,
            received_bytes=size,
        )
        self.publisher.put(report.encode())
        return report

    def decoded(self, cls: type[M], payload: bytes, key: str, what: str) -> M | None:
        """``payload`` as a ``cls``; None, reported as "``what``: why", when it is not one."""
        try:
            return cls.decode(payload)
        except (DecodeError, ValidationError) as exc:
            self.report(key, f"{what}: {exc}", len(payload))
            return None
