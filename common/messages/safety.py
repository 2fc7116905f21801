"""Messages of the safety monitor: its status (read by the sim's gate and the planner) and its reset reply."""

from __future__ import annotations

from typing import ClassVar

from common.errors import ValidationError
from common.messages.base import Message, f_bool, f_float, f_floats, f_int, f_str, f_strs, message
from common.messages.robot import PHASES

# --------------------------------------------------------------------------- safety (shared)

SAFETY_STATES: tuple[str, ...] = ("ok", "tripped", "fault")


@message
class SafetyStatus(Message):
    """The safety monitor's verdict, published at >= 20 Hz as its heartbeat.

    ``tripped``: an estimator crossed its threshold and the monitor holds the arm
    (latched until reset); ``fault``: its inputs are missing or stale, so it holds
    the arm too. Only ``ok`` lets anything move.
    """

    TYPE: ClassVar[str] = "SafetyStatus"

    stamp_ns: int = f_int("sim time of the joint state the verdict is based on (0 before any)", unit="ns")
    seq: int = f_int("heartbeat counter")
    state: str = f_str("verdict", choices=SAFETY_STATES)
    estimator: str = f_str("estimator(s) that tripped, or the active set when ok", max_len=128)
    force_n: float = f_float("raw estimated contact force of the deciding estimator", unit="N", minimum=0.0)
    filtered_n: float = f_float("filtered estimate compared with the threshold", unit="N", minimum=0.0)
    threshold_n: float = f_float("threshold", unit="N", minimum=0.0)
    phase: str = f_str("task phase the gain was taken from", choices=PHASES)
    gain: float = f_float("phase gain applied to the stiffness (paper Table 1)", minimum=0.0)
    reason: str = f_str("why tripped or faulted ('' when ok)", max_len=1024)
    estimator_names: tuple[str, ...] = f_strs("every active estimator, in order (absent: not reported)", default=())
    estimator_filtered_n: tuple[float, ...] = f_floats(
        "each active estimator's filtered estimate, in the order of estimator_names", unit="N", default=()
    )
    instance: str = f_str(
        "the monitor instance that sent it: the last chunk of its liveliness token safety/alive/<instance> "
        "('': none; the sim follows only the instance whose token is alive)",
        max_len=64,
        default="",
    )
    resets: int = f_int(
        "resets this instance has granted: the sim's gate reopens after a block only as it grows", default=0
    )
    judged: int = f_int(
        "joint states this instance has judged since it started; the node judges the newest of those waiting, so "
        "below the rate they arrive at when it falls behind (bench/load.py compares it with the sim's sequence)",
        default=0,
    )

    def check(self) -> None:
        if len(self.estimator_filtered_n) != len(self.estimator_names):
            raise ValidationError(
                self.TYPE,
                "estimator_filtered_n",
                f"{len(self.estimator_names)} numbers (one per estimator_names)",
                self.estimator_filtered_n,
            )


# --------------------------------------------------------------------------- ---- safety
# The safety service's reset reply and the sim's head pose (issue #5, docs/safety.md).


@message
class SafetyResetReply(Message):
    """The answer on safety/reset: whether the latch was cleared, and why (not)."""

    TYPE: ClassVar[str] = "SafetyResetReply"

    ok: bool = f_bool("the monitor is ok after the request")
    state: str = f_str("state after the request", choices=SAFETY_STATES)
    reason: str = f_str("what was reset, or why it was refused", max_len=1024)
