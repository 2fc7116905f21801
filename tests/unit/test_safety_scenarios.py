"""Ground-truth scenarios (issue #5 item 5) in process, imperfections on: the default monitor and the paper's.

The runner (tests/scenarios/runner.py) steps the sim's own world and executor with the
Monitor in the loop (no sockets); the bus-level behaviour is in tests/integration/test_safety.py.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from common.config import DEFAULT_CONFIG, load_config, with_rigid_spoon
from services.perception.config import load_perception_config
from services.safety.config import SafetyConfig, load_safety_config
from tests.scenarios.definitions import SCENARIOS
from tests.scenarios.runner import run
from tests.scenarios.table import monitor_config

LATENCY_TARGET_MS = 30.0  # issue #5: contact to hold
FORCE_TARGET_N = 25.0  # issue #5: peak true force on the person


def _contact_only() -> SafetyConfig:
    return monitor_config("contact", load_safety_config(DEFAULT_CONFIG))


@pytest.mark.parametrize("name", ["lean_in", "hand_across"])
def test_default_monitor_prevents_contact_with_a_tracked_person(name: str) -> None:
    """A head leaning in or a tracked hand in the path: the person guard holds before contact, <= 25 N."""
    r = run(SCENARIOS[name])
    assert r.prevented, f"{name}: {r.trip_reason or 'no trip'}; peak {r.peak_true_n:.1f} N"
    assert r.peak_true_n <= FORCE_TARGET_N


@pytest.mark.parametrize("name", ["lean_in", "table_hit"])
def test_contact_estimators_detect_every_sustained_collision_within_30_ms(name: str) -> None:
    """Without the guard, a collision the arm keeps pushing into trips <= 30 ms after the first true contact."""
    r = run(SCENARIOS[name], scfg=_contact_only())
    assert r.detected, f"{name}: no trip (peak true force {r.peak_true_n:.1f} N)"
    assert 0.0 <= r.latency_ms <= LATENCY_TARGET_MS, f"{name}: latency {r.latency_ms:.0f} ms ({r.trip_reason})"


@pytest.mark.parametrize("name", ["hand_across", "hand_unseen"])
def test_contact_estimators_hold_a_knocked_hand_under_25_n(name: str) -> None:
    """Without the guard, the spoon knocks the free 0.6 kg hand aside under 25 N, and the arm is held.

    The first touch is a bounce of a few ms (the hand on its soft mount is pushed away), over before
    a filtered estimate can rise; the hold comes when the hand, carried back by its mount, touches again.
    """
    r = run(SCENARIOS[name], scfg=_contact_only())
    assert r.detected, f"{name}: no trip (peak true force {r.peak_true_n:.1f} N)"
    assert r.peak_true_n <= FORCE_TARGET_N, f"{name}: {r.peak_true_n:.1f} N"


def test_default_monitor_detects_an_unseen_hand_and_stops_within_5_mm() -> None:
    """The tracker misses the hand: the default's contact estimators still hold the arm within 5 mm, under 25 N."""
    r = run(SCENARIOS["hand_unseen"])
    assert r.detected and r.stopping_mm < 5.0, r.trip_reason
    assert r.peak_true_n <= FORCE_TARGET_N, f"{r.peak_true_n:.1f} N"


def test_retract_backs_the_spoon_off_a_leaning_head() -> None:
    """reaction = retract: after the guard's trip the spoon backs off further than the head leans, as far as the
    way back is clear (the full 12 cm would fold the elbow into the wrist here: 2/3 of it is taken)."""
    sc = SCENARIOS["lean_in"]
    r = run(sc)
    lean_mm = 1000 * float(np.linalg.norm(sc.head_lean))
    distance_mm = 1000 * load_safety_config(DEFAULT_CONFIG).retract.distance
    assert lean_mm < r.stopping_mm <= distance_mm * 1.05, r.stopping_mm
    assert r.stopping_mm == pytest.approx(distance_mm * 2 / 3, rel=0.1)


def test_speed_check_holds_an_approach_too_fast_for_the_face() -> None:
    """An approach reaching the face at ~0.18 m/s: held by the speed check before contact; without it, > 25 N with
    the rigid spoon and under 25 N with the holder (its spring and the sensed push, not the speed check)."""
    r = run(SCENARIOS["too_fast_to_face"])
    assert r.prevented and r.trip_reason.startswith("speed:"), r.trip_reason
    # It comes in from the plate's side: the nearest head point is the temple (skull and forehead), or the face.
    assert re.search(r"spoon_tip towards the (face|skull)", r.trip_reason) and r.peak_true_n == 0.0, r.trip_reason
    base = load_safety_config(DEFAULT_CONFIG)
    off = dataclasses.replace(base, speed_check=False)
    rigid = run(SCENARIOS["too_fast_to_face"], cfg=with_rigid_spoon(load_config()), scfg=off)
    assert rigid.peak_true_n > FORCE_TARGET_N  # the impact the limit exists to prevent
    held = run(SCENARIOS["too_fast_to_face"], scfg=off)
    assert 0.0 < held.peak_true_n < FORCE_TARGET_N and held.trip_reason.startswith("holder:"), held


@pytest.mark.parametrize("name", ["nominal", "large_initial_error"])
def test_default_monitor_has_no_false_trip(name: str) -> None:
    """A nominal feeding cycle and the paper's large reconfiguration trip nothing: no contact happens."""
    r = run(SCENARIOS[name])
    assert r.peak_true_n == 0.0
    assert not r.tripped, r.trip_reason


def test_paper_monitor_trips_on_the_large_initial_error_trial() -> None:
    """Paper §3.3: the paper's monitor trips on the large-initial-error trial (distance to the goal, not force)."""
    r = run(SCENARIOS["large_initial_error"], scfg=monitor_config("paper", load_safety_config(DEFAULT_CONFIG)))
    assert r.tripped and r.peak_true_n == 0.0
    assert r.trip_reason.startswith("paper:") and r.peak_estimate_n > 25.0


def test_paper_monitor_misses_the_lean_in() -> None:
    """The paper's monitor does not see the head pressing on its rigid spoon: its target is the waypoint."""
    paper = monitor_config("paper", load_safety_config(DEFAULT_CONFIG))
    r = run(SCENARIOS["lean_in"], cfg=with_rigid_spoon(load_config()), scfg=paper)
    assert r.peak_true_n > 10.0 and not r.tripped


def test_a_face_lost_at_close_range_trips_the_fail_safe_within_the_track_timeout() -> None:
    """Perception losing the face nearer than 0.24 m (the approach to the mouth): 'head track lost' within the
    guard's timeout (latency + lost_after_frames + 1/2 frame, one 4 ms joint state late at most), before any contact."""
    pcfg = dataclasses.replace(load_perception_config(DEFAULT_CONFIG), min_range=0.24)
    r = run(SCENARIOS["nominal"], pcfg=pcfg)
    assert r.tripped and "head track lost near the face" in r.trip_reason, r.trip_reason
    age_ms = float(re.search(r"\((\d+) ms old\)", r.trip_reason).group(1))  # type: ignore[union-attr]
    timeout_ms = load_safety_config(DEFAULT_CONFIG).proximity.track_timeout_s * 1000
    assert timeout_ms < age_ms <= timeout_ms + 4.5 and r.peak_true_n == 0.0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_nominal_cycle_trips_nothing_whatever_the_perception_noise(seed: int) -> None:
    """Other perception seeds (noise and dropouts) than the config's: still no false trip in a nominal cycle."""
    pcfg = dataclasses.replace(load_perception_config(DEFAULT_CONFIG), seed=seed)
    r = run(SCENARIOS["nominal"], pcfg=pcfg)
    assert not r.tripped, r.trip_reason
