"""The person-safety campaign (tests/scenarios/campaign.py, bench/person.py): seeded trials, every profile, a table."""

from __future__ import annotations

import dataclasses

import pytest

from tests.scenarios.campaign import PHASES, PROFILES, commanded_head_speed, generate, run_trial
from tests.scenarios.campaign_table import markdown


def _key(t: object) -> object:
    return dataclasses.astuple(t)  # type: ignore[call-overload]


def test_the_generator_is_seeded_and_deterministic() -> None:
    """The same seed draws the same trials (every parameter); another seed draws others."""
    a, b = generate(48, seed=7), generate(48, seed=7)
    assert [_key(t) for t in a] == [_key(t) for t in b]
    assert [t.params for t in generate(48, seed=8)] != [t.params for t in a]


def test_every_profile_gets_its_share_and_the_issue_ranges() -> None:
    """1000 trials give >= 100 per profile; the drawn speeds and distances lie in the issue's ranges."""
    trials = generate(1000, seed=0)
    for p in PROFILES:
        assert sum(t.profile == p for t in trials) >= 100, p
    for t in trials:
        if t.profile == "lean_in":
            assert 0.02 <= float(t.params["speed_mps"]) <= 0.3
        if t.profile == "cough":
            assert 0.2 <= float(t.params["speed_mps"]) <= 0.5 and 0.02 <= float(t.params["distance_m"]) <= 0.10
        if t.profile == "head_turn":
            assert abs(float(t.params["yaw_rad"])) > 0.785  # > 45°
        if t.profile in ("hand_seen", "hand_unseen", "hand_plate", "arm_on_table"):  # a still hand: settled first
            assert 0.3 <= float(t.params["margin_s"]) <= 1.0
        if t.profile in ("hand_seen", "hand_unseen", "hand_plate", "arm_on_table"):
            ready = float(t.params["hand_arrives_s"]) + float(t.params["margin_s"])
            assert float(t.params["spoon_there_s"]) >= ready - 2e-3  # in place before the spoon comes (to rounding)
        if t.profile == "hand_into_robot":  # the arm still at a point of the cycle; the segment never commanded
            assert len(t.start_q) == 6 and t.hold_phase in PHASES and float(t.params["segment_start_s"]) > 1e5
            assert 0.2 <= float(t.params["hand_speed_mps"]) <= 0.5
    for p in ("hand_seen", "hand_unseen"):
        assert {t.params["phase"] for t in trials if t.profile == p} == set(PHASES), p
    for p in ("hand_plate", "arm_on_table", "hand_into_robot"):  # seen and unseen hands both drawn
        assert {t.params["tracked"] for t in trials if t.profile == p} == {True, False}, p
    assert {t.params["on"] for t in trials if t.profile == "arm_on_table"} == {"plate", "table"}


def test_an_unknown_profile_is_refused_with_the_known_ones() -> None:
    """A typo in a profile name names the profiles there are."""
    with pytest.raises(ValueError, match="unknown profile.*known: lean_in"):
        generate(4, profiles=("leanin",))


def test_the_commanded_head_speed_gives_the_actual_speed_asked() -> None:
    """The calibrated ramp brings the actual head to the asked speed, or says the neck caps it (short, fast)."""
    cmd, actual = commanded_head_speed(0.05, 0.3)
    assert actual == pytest.approx(0.3, rel=0.02) and cmd < 0.3
    cmd, actual = commanded_head_speed(0.02, 0.5)
    assert actual < 0.25  # a 2 cm move of a 15 rad/s neck peaks near omega * d


def test_a_tiny_run_produces_a_row_per_profile() -> None:
    """One shortened trial per profile runs with imperfections on and the table has a row for each."""
    results = [run_trial(t, duration_scale=0.15) for t in generate(len(PROFILES), seed=1)]
    table = markdown(results)
    for p in PROFILES:
        assert f"| {p} | 1 |" in table, table
    assert all(r.sim_time > 0 for r in results)
