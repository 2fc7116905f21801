"""The IK service's counters (services/ik/stats.py) and their IkStatus message."""

from __future__ import annotations

import pytest

from common.errors import ValidationError
from common.messages import IkReply, IkStatus, decode_any
from services.ik.stats import IkStats

Q = (0.1, -1.2, 1.3, -1.4, -1.5, 0.2)


def _reply(ok: bool, solve_s: float, message: str = "") -> IkReply:
    return IkReply(
        ok=ok,
        positions=Q if ok else None,
        position_error_m=0.0,
        orientation_error_rad=0.0,
        iterations=3,
        seed_used="explicit",
        message=message,
        solve_time_s=solve_s,
    )


def test_counts_successes_failures_and_rejections() -> None:
    """Two solved, one unsolved, one refused: 4 calls, 2 failures (1 rejected), solve ms over the answered three."""
    stats = IkStats()
    stats.answered(_reply(True, 0.001), poses=1)
    stats.answered(_reply(True, 0.003), poses=10)
    stats.answered(_reply(False, 0.002, "unreachable"), poses=1)
    stats.refused("IkRequest.frame: expected one of ['tool', 'flange'], got 'elbow'")
    stats.fk()
    st = stats.status(42)
    assert (st.calls, st.successes, st.failures, st.rejected, st.poses, st.fk_calls) == (4, 2, 2, 1, 12, 1)
    assert st.mean_solve_ms == pytest.approx(2.0) and st.max_solve_ms == pytest.approx(3.0)
    assert st.last_error.startswith("IkRequest.frame") and st.stamp_ns == 42 and st.seq == 0
    assert stats.status(43).seq == 1


def test_status_round_trip() -> None:
    """An IkStatus decodes to an equal message from its own encoding (and a fresh one is all zeros)."""
    st = IkStats().status(0)
    assert decode_any(st.encode()) == st and st.calls == 0 and st.mean_solve_ms == 0.0
    stats = IkStats()
    stats.answered(_reply(False, 0.5, "no solution"), poses=3)
    st = stats.status(7)
    assert decode_any(st.encode()) == st


def test_status_counts_must_add_up() -> None:
    """calls = successes + failures and rejected <= failures, or the message is refused naming the field."""
    base = {
        "stamp_ns": 0,
        "seq": 0,
        "poses": 0,
        "fk_calls": 0,
        "mean_solve_ms": 0.0,
        "max_solve_ms": 0.0,
        "last_error": "",
    }
    with pytest.raises(ValidationError, match=r"IkStatus.calls: expected successes \+ failures, got 3"):
        IkStatus(calls=3, successes=1, failures=1, rejected=0, **base)  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match=r"IkStatus.rejected: expected at most failures \(1\), got 2"):
        IkStatus(calls=2, successes=1, failures=1, rejected=2, **base)  # type: ignore[arg-type]
