"""The sim loop's pacing and real-time factor (services/sim/pacing.py), on an injected clock."""

from __future__ import annotations

import pytest

from services.sim.pacing import Pacer, Viewer


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_real_time_waits_for_the_wall_clock_to_catch_up() -> None:
    clock = Clock()
    pacer = Pacer(1.0, 0.0, clock)
    assert pacer.after_step(0.010) == pytest.approx(0.010)  # 10 ms of sim time at once: wait 10 ms
    clock.now += 0.010
    assert pacer.after_step(0.0105) == 0.0  # 0.5 ms ahead: under the 1 ms that is worth a wait
    clock.now += 0.02
    assert pacer.after_step(0.02) == 0.0  # 10 ms behind: no wait (it catches up running flat out)
    assert pacer.after_step(0.03) == 0.0  # caught up to the wall clock: still no wait
    assert pacer.after_step(0.032) == pytest.approx(0.002)


def test_a_stall_is_not_caught_up_the_sim_paces_on_from_where_it_is() -> None:
    """A SIGSTOPped sim that made up its 3 s ran them flat out, its readers flooded: it paces on instead."""
    clock = Clock()
    pacer = Pacer(1.0, 0.0, clock)
    clock.now += 3.0
    assert pacer.after_step(0.002) == 0.0  # 3 s behind: no wait, and the debt is dropped
    assert pacer.after_step(0.004) == pytest.approx(0.002)  # the next step waits for its own 2 ms again


def test_a_faster_speed_waits_less_and_max_never_waits() -> None:
    clock = Clock()
    assert Pacer(4.0, 0.0, clock).after_step(0.040) == pytest.approx(0.010)
    assert Pacer(0.0, 0.0, clock).after_step(10.0) == 0.0


def test_the_factor_is_measured_over_each_wall_second_and_a_restart_paces_from_then() -> None:
    clock = Clock()
    pacer = Pacer(0.0, 0.0, clock)
    clock.now += 0.5
    pacer.after_step(1.0)
    assert pacer.rtf == 0.0  # not a whole second yet
    clock.now += 0.5
    pacer.after_step(3.0)
    assert pacer.rtf == pytest.approx(3.0)
    paced = Pacer(1.0, 0.0, clock)
    clock.now += 5.0  # a lockstep start-up wait: no debt to catch up on afterwards
    paced.restart(0.0)
    assert paced.after_step(0.002) == pytest.approx(0.002)


class Handle:
    def __init__(self) -> None:
        self.running, self.syncs, self.closed = True, 0, False

    def is_running(self) -> bool:
        return self.running

    def sync(self) -> None:
        self.syncs += 1

    def close(self) -> None:
        self.closed = True


def test_the_viewer_syncs_at_most_60_times_a_second_and_says_when_it_is_closed() -> None:
    clock, handle = Clock(), Handle()
    viewer = Viewer(handle, clock)
    assert viewer.frame() and handle.syncs == 0  # too soon
    clock.now += 0.02
    assert viewer.frame() and handle.syncs == 1
    assert viewer.frame() and handle.syncs == 1
    handle.running = False
    clock.now += 0.02
    assert not viewer.frame()
    viewer.close()
    assert handle.closed
    assert Viewer(None, clock).frame()  # headless: nothing to sync, never closed
