"""The campaign's targets by who moves (tests/scenarios/targets.py) and the table against them (pure)."""

from __future__ import annotations

import math

import pytest

from common.body import REGIONS, impact_force
from tests.scenarios.campaign import PROFILES, TrialResult
from tests.scenarios.campaign_table import target_markdown, target_rows
from tests.scenarios.targets import WHO_MOVES, Mover, force_target, judge, judges_speed, pfl_speed


def test_every_profile_says_who_moves() -> None:
    """Each campaign profile is person-caused, robot-caused or nominal, as the issue classifies them."""
    assert set(WHO_MOVES) == set(PROFILES)
    person = {p for p, w in WHO_MOVES.items() if w is Mover.PERSON}
    robot = {p for p, w in WHO_MOVES.items() if w is Mover.ROBOT}
    assert person == {"lean_in", "cough", "head_turn", "hand_into_robot"}
    assert robot == {"hand_seen", "hand_unseen", "hand_plate", "arm_on_table", "mouth_misplaced"}
    assert WHO_MOVES["nominal"] is Mover.NOMINAL


def test_the_head_and_neck_get_25_n_whoever_moves() -> None:
    """Face, skull and neck: 25 N for the person moving as for the robot."""
    for region in ("face", "skull", "neck"):
        assert force_target(region, Mover.PERSON) == force_target(region, Mover.ROBOT) == 25.0


def test_a_person_moving_into_the_robot_gets_the_transient_limit() -> None:
    """Outside the head, person-caused: the region's ISO transient limit; robot-caused: 25 N."""
    assert force_target("hand", Mover.PERSON) == REGIONS["hand"].transient_n == 280.0
    assert force_target("lower_arm", Mover.PERSON) == 320.0
    assert force_target("hand", Mover.ROBOT) == 25.0
    assert judges_speed("hand", Mover.PERSON) and not judges_speed("face", Mover.PERSON)
    assert not judges_speed("hand", Mover.ROBOT)


def test_an_unknown_region_is_refused_with_the_known_ones() -> None:
    """A typo in a region names the regions there are."""
    with pytest.raises(ValueError, match="unknown body region 'palm'; known: skull"):
        force_target("palm", Mover.ROBOT)


def test_the_pfl_speed_gives_25_n() -> None:
    """At v_pfl the ISO transient force on the region is the 25 N the speed is for."""
    v = pfl_speed("hand", 3.0)
    k, m = REGIONS["hand"].stiffness, REGIONS["hand"].effective_mass
    assert impact_force(v, m_human=m, m_robot=3.0, stiffness=k) == pytest.approx(25.0)


def test_judge_checks_force_and_the_first_contacts_speed() -> None:
    """A person-caused hand trial misses on a robot faster than v_pfl at the first contact, not on force."""
    ok = judge("hand_into_robot", {"hand": 60.0}, first_region="hand", robot_speed=0.01, v_pfl=0.12)
    assert [v.met for v in ok] == [True]
    fast = judge("hand_into_robot", {"hand": 60.0}, first_region="hand", robot_speed=0.2, v_pfl=0.12)
    assert fast[0].force_met and not fast[0].speed_met
    unmeasured = judge("hand_into_robot", {"hand": 60.0}, first_region="hand")
    assert not unmeasured[0].speed_met  # a speed that was not measured is not a pass
    robot = judge("hand_seen", {"hand": 30.0}, first_region="hand", robot_speed=0.5, v_pfl=0.12)
    assert math.isnan(robot[0].speed_ratio) and not robot[0].met  # 25 N, the speed not judged


def _result(profile: str, index: int, regions: dict[str, float], **kw: object) -> TrialResult:
    base: dict[str, object] = {
        "profile": profile,
        "index": index,
        "params": {},
        "expect_contact": profile != "nominal",
        "nominal": profile == "nominal",
        "contact": bool(regions),
        "tripped": bool(regions),
        "trip_reason": "",
        "latency_ms": 5.0 if regions else math.nan,
        "peak_n": max(regions.values(), default=0.0),
        "regions": regions,
        "head_speed": math.nan,
        "commanded_speed": math.nan,
        "sim_time": 36.0,
        "who": WHO_MOVES[profile].value,
        "first_region": next(iter(regions), ""),
    }
    base.update(kw)
    return TrialResult(**base)  # type: ignore[arg-type]


def test_the_table_has_a_row_per_profile_and_region_with_its_verdict() -> None:
    """Rows per touched region, the target by who moves, met/missed counted, nominal judged by its trips."""
    results = [
        _result("hand_into_robot", 0, {"hand": 90.0}, robot_speed=0.0, v_pfl=0.13),
        _result("hand_into_robot", 1, {"hand": 120.0}, robot_speed=0.01, v_pfl=0.13),
        _result("cough", 0, {"face": 30.0}),
        _result("cough", 1, {"face": 10.0}),
        _result("hand_plate", 0, {"hand": 20.0, "lower_arm": 3.0}),
        _result("nominal", 0, {}),
        _result("nominal", 1, {}, tripped=True),
    ]
    rows = {(r.profile, r.region): r for r in target_rows(results)}
    assert rows["hand_into_robot", "hand"].target_n == 280.0 and rows["hand_into_robot", "hand"].met
    assert rows["hand_into_robot", "hand"].speed_judged == 2
    cough = rows["cough", "face"]
    assert (cough.target_n, cough.over, cough.met, cough.force[2]) == (25.0, 1, False, 30.0)
    assert rows["hand_plate", "lower_arm"].met and rows["hand_plate", "lower_arm"].first == 0
    nominal = rows["nominal", ""]
    assert (nominal.trips, nominal.false_trips, nominal.met) == (1, 1, False)
    assert nominal.false_per_hour == pytest.approx(1 / (72 / 3600))
    assert [r.who for r in target_rows(results)] == ["person"] * 2 + ["robot"] * 2 + ["nominal"]
    table = target_markdown(results)
    assert "| cough | person | face | 2 | 2 | 2/2 | 20.0 / 29.8 / 30.0 | ≤ 25 N (1 over) |" in table, table
    assert "**missed** (1 of 2)" in table and "**missed** (1 trips)" in table
    assert "| nominal | nominal | – | 2 |" in table and "1 (50.0/h over 1.2 min)" in table
