"""A trajectory or a stop request that arrived, judged and handed to the executor (the loop thread; pure: no Zenoh).

Malformed: rejected. Not a hold, and the safety gate refuses motion (from this sender): rejected
with the gate's reason. Else the executor's own checks decide (services/sim/core.py).
"""

from __future__ import annotations

import logging

from common.errors import DecodeError, ValidationError
from common.messages import JointTrajectory, StopRequest
from common.trajectory import Limits
from services.sim.core import Executor, is_hold
from services.sim.physics import SimWorld
from services.sim.safety_link import SafetyLink

logger = logging.getLogger(__name__)


def take(
    ex: Executor,
    w: SimWorld,
    limits: Limits,
    gate: SafetyLink,
    payload: bytes,
    *,
    from_monitor: bool,
    decel: float = 0.0,
) -> str:
    """Judge ``payload`` (a JointTrajectory) and command it: what the sender is told it did wrong ('' none).

    A hold from the planner (or anyone on robot/trajectory) is a controlled stop at ``decel`` (rad/s², peak); the
    monitor's own (``from_monitor``) stays a hold at once: it answers a contact."""
    t = w.time
    try:
        traj = JointTrajectory.decode(payload)
    except (DecodeError, ValidationError) as exc:
        reason = f"malformed trajectory rejected: {exc}"
        ex.reject(t, w.q(), reason)
        return reason
    if not is_hold(traj, w.q(), limits.start_tolerance) and not gate.accepts(from_monitor=from_monitor):
        reason = gate.refusal()
        ex.reject(t, w.q(), reason, traj.id)
        return f"trajectory {traj.id!r} from {traj.source!r} rejected: {reason}"
    outcome = ex.command(traj, t, w.q(), w.qd(), stop_deceleration=0.0 if from_monitor else decel)
    if not outcome.accepted:
        return f"trajectory {traj.id!r} from {traj.source!r} rejected: {outcome.reason}"
    logger.info(
        "trajectory %s from %s (%s, %d points, %.2f s) %s",
        traj.id,
        traj.source,
        traj.phase,
        len(traj.points),
        ex.plan.duration if ex.queued is None else ex.queued[1].duration,
        outcome.reason or outcome.state.value,
    )
    return ""


def stop(ex: Executor, w: SimWorld, payload: bytes, *, deceleration: float) -> str:
    """robot/stop: stop now, a controlled stop at ``deceleration`` (0: a hold at once, where the arm is). Even a
    request that does not decode stops the arm: a stop line must never be the reason it keeps moving. Returns
    what the sender is told ('' nothing)."""
    report = ""
    try:
        req: StopRequest | None = StopRequest.decode(payload)
    except (DecodeError, ValidationError) as exc:
        req, report = None, f"malformed stop request: holding anyway ({exc})"
    who = req.source if req is not None else "unknown"
    reason = f"stop requested by {who}" + (f": {req.reason}" if req is not None and req.reason else "")
    logger.warning("%s: stopping", reason)
    ex.halt(w.time, w.q(), reason=reason, deceleration=deceleration)
    ex.trajectory_id, ex.phase, ex.waypoint = f"stop:{who}", "hold", ""
    return report
