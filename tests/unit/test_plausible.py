"""common/plausible.py: which decoded states can be measurements of this cell, and why the others cannot."""

from __future__ import annotations

import dataclasses

import pytest

from common.messages import JOINT_NAMES, JointState
from common.plausible import JointStateFilter, StampOrder, outside_workspace

LOWER, UPPER = (-6.28,) * 6, (6.28, 6.28, 3.14, 6.28, 6.28, 6.28)
Q = (-1.57, -1.9, 2.3, -1.9, -1.57, 0.0)
MS = 1_000_000


def js(stamp_ms: float, q: tuple[float, ...] = Q, name: tuple[str, ...] = JOINT_NAMES) -> JointState:
    return JointState(
        stamp_ns=round(stamp_ms * MS), seq=0, name=name, position=q, velocity=(0.0,) * 6, effort=(0.0,) * 6
    )


def moved(j: int, by: float) -> tuple[float, ...]:
    q = list(Q)
    q[j] += by
    return tuple(q)


def make(**kw: float) -> JointStateFilter:
    return JointStateFilter(LOWER, UPPER, velocity=3.14, resync_after_s=0.1, **kw)


def test_a_live_stream_passes() -> None:
    """States 4 ms apart moving at the velocity limit are all accepted."""
    f = make()
    for k in range(50):
        assert f.check(js(4 * k, moved(0, 3.14 * 0.004 * k)), wall=0.002 * k) is None


def test_old_and_repeated_stamps_are_refused() -> None:
    """A state not after the last accepted one is refused, with both stamps named; the live one goes on."""
    f = make()
    assert f.check(js(1000), wall=0.0) is None
    assert f.check(js(1000), wall=0.001) == (
        "stamp 1.000000 s is not after the last joint state's 1.000000 s (an old or replayed message)"
    )
    assert "is not after" in (f.check(js(200), wall=0.002) or "")
    assert f.check(js(1004), wall=0.003) is None


def test_joints_outside_the_limits_are_refused() -> None:
    """A joint beyond its limit by more than the margin is refused, named with its value and limits."""
    f = make()
    assert f.check(js(0, moved(2, 3.14 + 0.04 - Q[2])), wall=0.0) is None  # within the 0.05 rad margin
    why = make().check(js(0, moved(2, 3.3 - Q[2])), wall=0.0)
    assert why == "elbow_joint = 3.3000 rad is outside its limits [-6.3300, 3.1900] (margin included)"


def test_a_jump_faster_than_the_arm_is_refused_and_not_remembered() -> None:
    """0.5 rad in 4 ms is refused; the next live state is judged against the last accepted one, not the jump."""
    f = make()
    assert f.check(js(0), wall=0.0) is None
    why = f.check(js(4, moved(3, 0.5)), wall=0.001)
    assert why is not None and why.startswith("wrist_1_joint moved 0.5000 rad in 0.0040 s")
    assert f.check(js(8), wall=0.002) is None


def test_names_in_another_order_are_refused() -> None:
    """Positions in another joint order, or with an unknown joint, would be misread: refused."""
    f = make()
    why = f.check(js(0, name=JOINT_NAMES[::-1]), wall=0.0)
    assert why is not None and why.startswith("JointState.name: expected the UR order")


def test_a_new_sequence_after_silence() -> None:
    """After resync_after_s of wall time with nothing accepted, a restarted stream (stamps from 0) is taken."""
    f = make()
    assert f.check(js(50_000), wall=0.0) is None
    assert f.check(js(4, moved(0, 1.0)), wall=0.05) is not None  # the live stream still runs: refused
    assert f.check(js(4, moved(0, 1.0)), wall=0.2) is None  # silent for 0.2 s: a new sequence


def test_max_ahead_refuses_a_stamp_from_the_future() -> None:
    """With max_ahead_s a stamp far ahead of the live stream is refused, so it cannot blind the receiver."""
    f = make(max_ahead_s=0.5)
    assert f.check(js(1000), wall=0.0) is None
    why = f.check(js(10**9), wall=0.001)
    assert why is not None and "more than 0.5 s (not the live stream)" in why
    assert f.check(js(1004), wall=0.002) is None


def test_stamp_order_allows_equal_stamps_unless_strict() -> None:
    """A non-strict stream (sim/status: several at one step) takes an equal stamp; a strict one does not."""
    loose, strict = StampOrder(strict=False, resync_after_s=1.0), StampOrder(strict=True, resync_after_s=1.0)
    for s in (loose, strict):
        s.accept(5 * MS, 0.0)
    assert loose.problem(5 * MS, 0.1, what="sim status") is None
    assert strict.problem(5 * MS, 0.1, what="frame") is not None
    assert loose.problem(4 * MS, 0.1, what="sim status") is not None
    assert loose.problem(4 * MS, 1.5, what="sim status") is None  # silence: a new sequence


@pytest.mark.parametrize(
    ("points", "expected"),
    [
        ({"center": (0.6, 0.0, 0.5), "hand_center": None}, None),
        ({"center": (0.6, 0.0, 0.5), "mouth": (1e4, 0.0, 0.0)}, "HeadPose.mouth is 10000.0 m from the robot's base"),
    ],
)
def test_outside_workspace(points: dict, expected: str | None) -> None:  # type: ignore[type-arg]
    """A position beyond the 3 m cell is named with its distance; absent ones are skipped."""
    why = outside_workspace("HeadPose", points)
    if expected is None:
        assert why is None
    else:
        assert why is not None and why.startswith(expected)


def test_filter_does_not_change_the_message() -> None:
    """Checking is read-only on the message (a frozen dataclass: replace, not mutate)."""
    state = js(0)
    make().check(state, wall=0.0)
    assert dataclasses.replace(state) == state


def test_after_silence_a_forward_state_is_still_judged_against_the_last() -> None:
    """A forged state that happens to come first after a stall is refused if the arm could not be there;
    a real one after the same gap, where the arm could have moved, is taken."""
    f = make()
    assert f.check(js(1000), wall=0.0) is None
    why = f.check(js(1040, moved(0, 5.0)), wall=0.3)  # 0.3 s of silence, 40 ms of sim time: 5 rad is no measurement
    assert why is not None and why.startswith("shoulder_pan_joint moved 5.0000 rad in 0.0400 s")
    assert f.check(js(2300, moved(0, 1.0)), wall=0.31) is None  # a real gap (1.3 s of sim time, 1 rad)
