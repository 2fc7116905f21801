"""The campaign's targets by who moves (tests/scenarios/targets.py, pure)."""

from __future__ import annotations

import math

import pytest

from common.body import REGIONS, impact_force
from tests.scenarios.targets import WHO_MOVES, Mover, force_target, judge, judges_speed, pfl_speed


def test_every_profile_says_who_moves() -> None:
    """Each campaign profile is person-caused, robot-caused or nominal, as the issue classifies them."""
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
