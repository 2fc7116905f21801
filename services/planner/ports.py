"""What the planner's core (services/planner/core.py) needs of its transport: the node implements both.

Kept apart so the core names its dependencies without importing Zenoh, and a test can stand in for either.
"""

from __future__ import annotations

from typing import Protocol

from common.messages import JointTrajectory, PlannerStatus, StopRequest


class Outputs(Protocol):
    """What the planner says on the bus."""

    def trajectory(self, traj: JointTrajectory, attachment: bytes | None = None) -> None: ...

    def status(self, status: PlannerStatus) -> None: ...

    def error(self, key: str, reason: str) -> None: ...

    def stop(self, request: StopRequest) -> None: ...


class LockstepLink(Protocol):
    """The planner's part in lockstep (common.lockstep_link.Participant)."""

    def sent(self, key: str) -> None: ...

    def tag(self, key: str) -> bytes: ...

    def arrived(self, key: str, tag: tuple[str, int] | None) -> None: ...

    def ack(self, stamp_ns: int) -> None: ...

    def upstream_done(self) -> int: ...

    def close(self) -> None: ...
