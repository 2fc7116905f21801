"""Scripted head motions (issue 13 req 1): seeded, in their documented ranges; the mouth frame moves with the head."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import load_config
from services.sim.head_motion import PROFILES, draw
from services.sim.physics import SimWorld
from services.sim.truth import head_truth


@pytest.mark.parametrize("profile", PROFILES)
def test_a_seed_draws_the_same_motion_and_another_seed_another(profile: str) -> None:
    a, b, c = draw(profile, 3), draw(profile, 3), draw(profile, 4)
    assert a == b
    if profile != "still":
        assert a.params != c.params


def test_unknown_profiles_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="unknown head motion profile 'dance'"):
        draw("dance", 0)


@pytest.mark.parametrize("seed", range(20))
def test_the_drawn_parameters_stay_in_the_documented_ranges(seed: int) -> None:
    drift = draw("drift", seed)
    assert 0.02 <= drift.param("distance") <= 0.04 and 0.005 <= drift.param("speed") <= 0.015
    nod = draw("nod", seed)
    assert math.radians(9) <= nod.param("amplitude") <= math.radians(17) and nod.param("nods") in (1, 2, 3)
    turn = draw("turn_away", seed)
    assert math.radians(46) <= turn.param("angle") <= math.radians(80) and 2.0 <= turn.param("hold") <= 6.0
    lean = draw("lean_in", seed)
    assert 0.03 <= lean.param("distance") <= 0.06 and 0.01 <= lean.param("speed") <= 0.04
    cough = draw("cough", seed)
    assert 0.02 <= cough.param("distance") <= 0.05 and 0.2 <= cough.param("speed") <= 0.4


@pytest.mark.parametrize("profile", PROFILES)
def test_each_profile_starts_at_rest_and_ends_where_it_says(profile: str) -> None:
    m = draw(profile, 1)
    start, end = m.target(0.0), m.target(m.duration + 1.0)
    assert np.allclose(start.offset, 0.0) and start.yaw == 0.0 and start.pitch == 0.0
    if profile in ("drift", "lean_in"):  # these stay where they went
        assert np.linalg.norm(end.offset) == pytest.approx(m.param("distance"))
    else:
        assert np.allclose(end.offset, 0.0, atol=1e-12) and abs(end.yaw) < 1e-12 and abs(end.pitch) < 1e-12


def test_turn_away_turns_past_45_degrees_and_back_and_lean_in_comes_towards_the_robot() -> None:
    turn = draw("turn_away", 2)
    ts = np.linspace(0.0, turn.duration, 400)
    peak = max(abs(turn.target(float(t)).yaw) for t in ts)
    assert peak == pytest.approx(turn.param("angle")) and peak > math.radians(45)
    lean = draw("lean_in", 2)
    assert lean.target(lean.duration).offset[0] < -0.029  # the person faces -x: towards the robot


def _play(world: SimWorld, motion_target, seconds: float) -> None:  # noqa: ANN001 - a HeadTarget factory
    steps = round(seconds / world.model.opt.timestep)
    q = world.q()
    z = np.zeros(6)
    for k in range(steps):
        t = motion_target(k * world.model.opt.timestep)
        world.set_head_offset(t.offset)
        world.set_head_yaw(t.yaw)
        world.set_head_pitch(t.pitch)
        world.step(q, z, z)


def test_in_the_sim_the_mouth_frame_turns_and_nods_with_the_head() -> None:
    """The mouth point and facing are the head's: a turn rotates the facing, a nod tips it down and lowers the lips."""
    cfg = load_config("config/feeding.toml")
    world = SimWorld(cfg)
    rest = head_truth(world)
    assert np.allclose(rest.facing, (-1.0, 0.0, 0.0), atol=1e-6)
    turn = draw("turn_away", 5)
    angle = turn.param("angle") * turn.param("side")
    t_peak = turn.param("delay") + turn.param("angle") / turn.param("rate") + 0.5 * turn.param("hold")
    _play(world, turn.target, t_peak)
    turned = head_truth(world)
    seen = math.degrees(math.atan2(-turned.facing[1], -turned.facing[0]))
    assert seen == pytest.approx(math.degrees(angle), abs=3.0)  # the drive settles within 3 degrees
    radius = np.linalg.norm(np.array(rest.mouth) - np.array(rest.center))
    assert np.linalg.norm(np.array(turned.mouth) - np.array(turned.center)) == pytest.approx(radius, abs=1e-6)

    world = SimWorld(cfg)
    nod = draw("nod", 5)
    _play(world, nod.target, nod.param("delay") + 0.5 / nod.param("frequency"))  # the bottom of the first nod
    nodded = head_truth(world)
    tipped = math.degrees(math.asin(-nodded.facing[2]))
    assert tipped == pytest.approx(math.degrees(nod.param("amplitude")), abs=4.0)
    assert nodded.mouth[2] < rest.mouth[2] - 0.005
