"""The planner's client of ``ik/query`` over Zenoh (an :class:`~services.planner.segments.IkClient`).

Every failure becomes a :class:`PlanningError` with the reason: no IK service
answering at all (no queryable: Zenoh returns no reply at once), a timeout (the
reply carries an error), a malformed-request error, or no solution.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import zenoh

from common.errors import FeedingError
from common.geometry import se3_to_quaternion
from common.keys import Keys
from common.messages import ErrorReport, IkPose, IkReply, IkRequest
from services.planner.path import PlanningError

Array = npt.NDArray[np.float64]


_RETRY_S = 0.1  # s between asks while no IK service is routed


class ZenohIk:
    """Asks the IK service on ``keys.ik_query``; ``timeout`` s of solve budget, ``margin`` s for the reply."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, *, timeout: float, margin: float, lower: Array, upper: Array
    ):
        self.session = session
        self.key = keys.ik_query
        self.timeout = timeout
        self.margin = margin
        self.lower = lower
        self.upper = upper

    def _ask(self, request: IkRequest) -> IkReply:
        wait = self.timeout + self.margin
        deadline = time.monotonic() + wait
        replies = list(self.session.get(self.key, payload=request.encode(), timeout=wait))
        while not replies and time.monotonic() < deadline - _RETRY_S:
            # No queryable matched (none answers at once): a peer that joined a moment ago may not be routed yet.
            time.sleep(_RETRY_S)
            replies = list(self.session.get(self.key, payload=request.encode(), timeout=deadline - time.monotonic()))
        if not replies:
            raise PlanningError(f"no IK service answers on {self.key}: start feeding-ik; the segment was not executed")
        reply = replies[0]
        if reply.ok is None:
            err = reply.err.payload.to_bytes() if reply.err is not None else b""
            try:
                reason = ErrorReport.decode(err).reason
            except FeedingError:
                reason = err.decode(errors="replace") or "no answer"
            raise PlanningError(f"{self.key} did not answer within {wait:g} s ({reason}); the segment was not executed")
        try:
            answer = IkReply.decode(reply.ok.payload.to_bytes())
        except FeedingError as exc:
            raise PlanningError(f"{self.key} sent an undecodable reply: {exc}") from exc
        if not answer.ok:
            raise PlanningError(f"IK found no solution: {answer.message}")
        return answer

    def solve_pose(self, pose: pin.SE3, *, seed_name: str) -> Array:
        request = IkRequest(
            position=tuple(pose.translation),
            quaternion=tuple(se3_to_quaternion(pose)),
            seed_name=seed_name,
            timeout_ms=self.timeout * 1000.0,
        )
        answer = self._ask(request)
        assert answer.positions is not None  # ok replies carry positions (IkReply.check)
        return np.array(answer.positions)

    def solve_path(self, poses: list[pin.SE3], *, seed: Array) -> tuple[Array, Array]:
        path = tuple(IkPose(position=tuple(p.translation), quaternion=tuple(se3_to_quaternion(p))) for p in poses)
        request = IkRequest(
            path=path, seed=tuple(np.clip(seed, self.lower, self.upper)), timeout_ms=self.timeout * 1000.0
        )
        answer = self._ask(request)
        q = np.array([r.positions for r in answer.results], dtype=np.float64)
        steps = np.array([r.joint_step_rad for r in answer.results], dtype=np.float64)
        return q, steps
