"""The person guard (services/safety/proximity.py): a tracked head closing in, a tracked hand in the path."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import load_config
from services.safety.config import load_safety_config
from services.safety.proximity import PersonGuard, Spoon, closest_points, person_guard

CFG = load_config()
PCFG = load_safety_config(CFG.source).proximity
HEAD = np.array([0.72, 0.0, 0.31])
R_HEAD = CFG.scene.person.head_radius


def _check(g: PersonGuard, spoon: Spoon) -> object:
    return g.check(spoon, t=0.036, near_face=False)


def _guard() -> PersonGuard:
    g = person_guard(CFG, PCFG)
    assert g is not None
    return g


def _spoon(tip: np.ndarray, velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Spoon:
    """A spoon pointing along +x (towards the person) with its tip at ``tip``."""
    return Spoon(tip=tip, flange=tip - np.array([0.2, 0.0, 0.0]), velocity=np.array(velocity), omega=np.zeros(3))


def _feed_head(g: PersonGuard, speed_x: float, *, n: int = 10, hand: np.ndarray | None = None) -> np.ndarray:
    """Head samples at 250 Hz moving along x at ``speed_x`` m/s; returns the last centre."""
    c = HEAD.copy()
    for k in range(n):
        c = HEAD + np.array([speed_x * k * 0.004, 0.0, 0.0])
        g.on_person(k * 0.004, c, hand)
    return c


def test_closest_points_of_crossing_and_parallel_segments() -> None:
    """Segment-segment closest points: crossing segments meet, parallel ones are a gap apart, points clamp."""
    x0, x1 = np.array([-1.0, 0, 0]), np.array([1.0, 0, 0])
    p, q = closest_points(x0, x1, np.array([0, -1.0, 0.5]), np.array([0, 1.0, 0.5]))
    assert np.allclose(p, [0, 0, 0]) and np.allclose(q, [0, 0, 0.5])
    p, q = closest_points(np.zeros(3), np.array([1.0, 0, 0]), np.array([2.0, 0, 0]), np.array([3.0, 0, 0]))
    assert np.allclose(p, [1, 0, 0]) and np.allclose(q, [2, 0, 0])
    p, q = closest_points(np.zeros(3), np.zeros(3), np.array([0, 0, 1.0]), np.array([1.0, 0, 1.0]))
    assert np.allclose(q, [0, 0, 1.0])


def test_a_static_head_never_alerts_even_with_the_spoon_at_the_mouth() -> None:
    """Feeding puts the spoon millimetres from a still face: that is the task, not a threat."""
    g = _guard()
    _feed_head(g, 0.0)
    tip = HEAD - np.array([R_HEAD + 0.025, 0.0, 0.0])  # 5 mm from the face (spoon radius 20 mm)
    assert _check(g, _spoon(tip, velocity=(0.05, 0.0, 0.0))) is None  # even while the spoon still approaches


def test_a_head_leaning_in_alerts_before_contact_and_says_why() -> None:
    """A head closing at 6 cm/s on a spoon 10 mm away alerts (it would arrive in ~0.17 s < 0.3 s)."""
    g = _guard()
    c = _feed_head(g, -0.06)  # towards the robot (-x), i.e. towards the spoon
    tip = c - np.array([R_HEAD + 0.02 + 0.010, 0.0, 0.0])
    alert = _check(g, _spoon(tip))
    assert alert is not None and alert.head
    assert alert.closing_speed == pytest.approx(0.06, rel=1e-6)
    assert alert.separation == pytest.approx(0.010, abs=1e-9)
    assert alert.reason.startswith("head closing on the spoon at 60 mm/s, 10 mm away")


def test_a_head_moving_away_or_far_does_not_alert() -> None:
    """Moving away, or closing but far beyond the horizon, is no threat."""
    g = _guard()
    c = _feed_head(g, +0.06)
    assert _check(g, _spoon(c - np.array([R_HEAD + 0.03, 0.0, 0.0]))) is None
    g = _guard()
    c = _feed_head(g, -0.06)
    assert _check(g, _spoon(c - np.array([R_HEAD + 0.02 + 0.10, 0.0, 0.0]))) is None  # 1.7 s away


def test_a_tracked_hand_in_the_path_alerts_inside_the_protective_distance() -> None:
    """SSM: the spoon moving at 0.2 m/s towards a still hand alerts inside v·T + C, not outside."""
    g = _guard()
    hand = np.array([0.4, 0.0, 0.2])
    _feed_head(g, 0.0, hand=hand)
    reach = g.hand_radius + g.spoon_radius
    protective = 0.2 * PCFG.stop_time_s + PCFG.hand_margin
    near = hand - np.array([0.0, 0.0, reach + protective - 0.002])  # below the hand, moving up
    far = hand - np.array([0.0, 0.0, reach + protective + 0.002])
    alert = _check(g, _spoon(near, velocity=(0.0, 0.0, 0.2)))
    assert alert is not None and not alert.head and "hand in the spoon's path" in alert.reason
    assert _check(g, _spoon(far, velocity=(0.0, 0.0, 0.2))) is None
    assert _check(g, _spoon(near, velocity=(0.0, 0.0, -0.2))) is None  # moving away
    assert _check(g, _spoon(near)) is None  # still


def test_an_untracked_hand_is_forgotten() -> None:
    """A sample without a hand clears it: the guard acts only on what the tracker sees now."""
    g = _guard()
    hand = np.array([0.4, 0.0, 0.2])
    g.on_person(0.0, HEAD, hand)
    g.on_person(0.004, HEAD, None)
    assert _check(g, _spoon(hand - np.array([0.0, 0.0, 0.07]), velocity=(0.0, 0.0, 0.2))) is None


def test_disabled_guard_is_none() -> None:
    """proximity.enabled = false gives no guard (the paper's static-head monitor)."""
    import dataclasses

    assert person_guard(CFG, dataclasses.replace(PCFG, enabled=False)) is None


def test_near_the_face_a_lost_head_track_alerts() -> None:
    """Fail-safe: inside the safety sphere, no head sample for > track_timeout_s (or none ever) alerts."""
    g = _guard()
    tip = HEAD - np.array([R_HEAD + 0.05, 0.0, 0.0])
    alert = g.check(_spoon(tip), t=1.0, near_face=True)
    assert alert is not None and "head track lost near the face (never seen)" in alert.reason
    g.on_person(1.0, HEAD, None)
    assert g.check(_spoon(tip), t=1.0 + PCFG.track_timeout_s - 0.004, near_face=True) is None
    alert = g.check(_spoon(tip), t=1.0 + PCFG.track_timeout_s + 0.05, near_face=True)
    assert alert is not None and "150 ms old" in alert.reason
    assert g.check(_spoon(tip), t=5.0, near_face=False) is None  # away from the face a stale track is no threat
