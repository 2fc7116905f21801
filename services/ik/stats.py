"""The IK service's call counters, published as IkStatus on ik/status. Pure: no Zenoh, no clock."""

from __future__ import annotations

from dataclasses import dataclass

from common.messages import IkReply, IkStatus


@dataclass
class IkStats:
    """Counts of answered ik/query and ik/fk requests and their solve times (not thread-safe: one worker)."""

    calls: int = 0
    successes: int = 0
    failures: int = 0
    rejected: int = 0
    poses: int = 0
    fk_calls: int = 0
    solve_ms_sum: float = 0.0  # ms, over answered ik/query requests
    max_solve_ms: float = 0.0  # ms
    last_error: str = ""
    seq: int = 0  # statuses made

    def answered(self, reply: IkReply, *, poses: int) -> None:
        """An ik/query answered with ``reply`` (solved or not) for a request of ``poses`` poses."""
        self.calls += 1
        self.poses += poses
        if reply.ok:
            self.successes += 1
        else:
            self.failures += 1
            self.last_error = reply.message
        ms = reply.solve_time_s * 1e3
        self.solve_ms_sum += ms
        self.max_solve_ms = max(self.max_solve_ms, ms)

    def refused(self, reason: str) -> None:
        """An ik/query answered with reply_err (malformed, or an internal error)."""
        self.calls += 1
        self.failures += 1
        self.rejected += 1
        self.last_error = reason

    def fk(self) -> None:
        """An ik/fk request answered."""
        self.fk_calls += 1

    def status(self, stamp_ns: int) -> IkStatus:
        """The counters as a message, stamped with the latest sim time the service saw."""
        solved = self.calls - self.rejected
        msg = IkStatus(
            stamp_ns=stamp_ns,
            seq=self.seq,
            calls=self.calls,
            successes=self.successes,
            failures=self.failures,
            rejected=self.rejected,
            poses=self.poses,
            fk_calls=self.fk_calls,
            mean_solve_ms=self.solve_ms_sum / solved if solved else 0.0,
            max_solve_ms=self.max_solve_ms,
            last_error=self.last_error[:1024],
        )
        self.seq += 1
        return msg
