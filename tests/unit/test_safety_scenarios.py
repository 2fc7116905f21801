"""Ground-truth scenarios (issue #5 item 5) in process, imperfections on: the default monitor and the paper's.

The runner (tests/scenarios/runner.py) steps the sim's own world and executor with the
Monitor in the loop (no sockets); the bus-level behaviour is in tests/integration/test_safety.py.
"""

from __future__ import annotations

import pytest

from tests.scenarios.definitions import SCENARIOS
from tests.scenarios.runner import run

LATENCY_TARGET_MS = 30.0  # issue #5: contact to hold


@pytest.mark.parametrize("name", ["lean_in", "hand_across", "table_hit"])
def test_default_monitor_detects_every_collision_within_30_ms(name: str) -> None:
    """Each collision scenario trips the default monitor <= 30 ms after the first true contact."""
    r = run(SCENARIOS[name])
    assert r.detected, f"{name}: no trip (peak true force {r.peak_true_n:.1f} N)"
    assert 0.0 <= r.latency_ms <= LATENCY_TARGET_MS, f"{name}: latency {r.latency_ms:.0f} ms ({r.trip_reason})"
    assert r.stopping_mm < 5.0


@pytest.mark.parametrize("name", ["nominal", "large_initial_error"])
def test_default_monitor_has_no_false_trip(name: str) -> None:
    """A nominal feeding cycle and the paper's large reconfiguration trip nothing: no contact happens."""
    r = run(SCENARIOS[name])
    assert r.peak_true_n == 0.0
    assert not r.tripped, r.trip_reason


def test_paper_monitor_trips_on_the_large_initial_error_trial() -> None:
    """Paper §3.3: the paper's monitor trips on the large-initial-error trial (distance to the goal, not force)."""
    r = run(SCENARIOS["large_initial_error"], estimators=("paper",))
    assert r.tripped and r.peak_true_n == 0.0
    assert r.trip_reason.startswith("paper:") and r.peak_estimate_n > 25.0


def test_paper_monitor_misses_the_lean_in() -> None:
    """The paper's monitor does not see the head pressing on a waiting spoon: its target is the waypoint."""
    r = run(SCENARIOS["lean_in"], estimators=("paper",))
    assert r.peak_true_n > 10.0 and not r.tripped
