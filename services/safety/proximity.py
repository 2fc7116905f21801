"""The person guard: react to the tracked head and hand *before* they touch the spoon (pure).

The contact estimators can only react after a contact has begun, and an impact's
first milliseconds are physics, not control: a 4.5 kg head leaning at 6 cm/s into a
held spoon peaks near v·sqrt(k·m) ≈ 35 N on 75 N/mm of face (ISO/TS 15066 body model)
whatever the monitor does next. The paper's head is static (its §4 limitation); ours is
perceived (perception/person: a wrist camera's frames, late, noisy and sometimes missing,
each filtered here by an alpha-beta filter and predicted to the monitor's time), so the
monitor can act on separation:

* **head closing in** -- the head moves towards the spoon faster than
  ``closing_speed`` and would reach it within ``horizon_s`` (plus ``head_margin``).
  Only the *head's* velocity counts: the spoon's own planned approach to the mouth
  is the task, a person leaning into it is not.
* **hand in the path** -- speed and separation monitoring (ISO/TS 15066 §5.5.4): the
  spoon approaches a tracked hand and the separation is below the protective distance
  S_p = v_rel·(T_r + T_s) + C.

The spoon is a capsule from the flange to the tip; the hand a capsule along world y
(common/scene.py); the head a sphere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig
from common.scene import HAND_HALF_LENGTH, HAND_RADIUS
from services.safety.config import ProximityConfig

Array = npt.NDArray[np.float64]


def closest_points(p0: Array, p1: Array, q0: Array, q1: Array) -> tuple[Array, Array]:
    """Closest points of segments p0-p1 and q0-q1 (m, each (3,)); degenerate segments allowed."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    eps = 1e-12
    if a <= eps and e <= eps:
        return p0.copy(), q0.copy()
    if a <= eps:
        s, t = 0.0, float(np.clip(f / e, 0.0, 1.0))
    else:
        c = float(d1 @ r)
        if e <= eps:
            s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = float(np.clip((b * f - c * e) / denom, 0.0, 1.0)) if denom > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
            elif t > 1.0:
                s, t = float(np.clip((b - c) / a, 0.0, 1.0)), 1.0
    return p0 + d1 * s, q0 + d2 * t


@dataclass(frozen=True, slots=True)
class Spoon:
    """The spoon at one instant: its axis (flange to tip), and the tip's twist."""

    tip: Array  # m (3,)
    flange: Array  # m (3,)
    velocity: Array  # m/s (3,), linear velocity of the tip
    omega: Array  # rad/s (3,), angular velocity of the tool

    def velocity_at(self, p: Array) -> Array:
        """Linear velocity of the spoon's point ``p`` (m/s, (3,))."""
        return self.velocity + np.cross(self.omega, p - self.tip)


@dataclass(frozen=True, slots=True)
class Alert:
    reason: str
    head: bool  # True: the head closing in (retract from it); False: a hand in the path (hold)
    closing_speed: float  # m/s of the head towards the spoon (head) or of the spoon towards the hand
    separation: float  # m, surface to surface
    hand: Array | None = None  # m (3,), the hand's estimated centre (a hand alert)
    hand_speed: float = 0.0  # m/s of the hand's own motion towards the spoon (a hand alert)


class AlphaBetaTrack:
    """An alpha-beta filter of one tracked point (m), fed stamped, late, noisy and sometimes missing samples.

    Each sample carries its capture time; the filter predicts its state to that time, corrects it
    by ``alpha`` of the residual (position) and ``beta / dt`` of it (velocity), and answers for any
    later time by constant-velocity prediction, which undoes the pipeline's latency. A missing
    sample costs nothing but a longer prediction; samples out of order are ignored.
    """

    def __init__(self, alpha: float, beta: float) -> None:
        self.alpha, self.beta = alpha, beta
        self.x: Array | None = None
        self.v = np.zeros(3)
        self.t: float | None = None  # s of sim time: stamp of the last sample taken
        self.samples = 0  # samples taken since the track (re)started

    def push(self, t: float, z: Array) -> None:
        """One measurement ``z`` (m, (3,)) captured at sim time ``t`` s."""
        z = np.asarray(z, dtype=np.float64)
        if self.x is None or self.t is None or t < self.t - 1.0:  # new, or time went back (a restarted sim)
            self.x, self.v, self.t, self.samples = z.copy(), np.zeros(3), t, 1
            return
        dt = t - self.t
        if dt <= 0.0:
            return
        predicted = self.x + self.v * dt
        residual = z - predicted
        self.x = predicted + self.alpha * residual
        self.v = self.v + (self.beta / dt) * residual
        self.t = t
        self.samples += 1

    def clear(self) -> None:
        self.x, self.v, self.t, self.samples = None, np.zeros(3), None, 0

    @property
    def last_t(self) -> float | None:
        return self.t

    def estimate(self, t: float) -> tuple[Array, Array] | None:
        """Position (m) and velocity (m/s) predicted to sim time ``t`` s; None before any sample."""
        if self.x is None or self.t is None:
            return None
        return self.x + self.v * max(t - self.t, 0.0), self.v.copy()


@dataclass(frozen=True, slots=True)
class TrackEstimate:
    """A filtered track predicted to one instant."""

    position: Array  # m (3,), predicted to the instant asked for
    velocity: Array  # m/s (3,)
    age: float  # s from the newest sample's capture to that instant (latency included)


class PersonGuard:
    """Filters the perceived head and hand and warns when either is about to touch the spoon."""

    def __init__(
        self,
        cfg: ProximityConfig,
        *,
        head_radius: float,
        hand_radius: float,
        hand_half_length: float,
        spoon_radius: float,
    ) -> None:
        self.cfg = cfg
        self.head_radius = head_radius
        self.hand_radius = hand_radius
        self.hand_half = hand_half_length
        self.spoon_radius = spoon_radius
        self.head = AlphaBetaTrack(cfg.filter_alpha, cfg.filter_beta)
        self.hand = AlphaBetaTrack(cfg.filter_alpha, cfg.filter_beta)
        self._now: float | None = None

    def on_person(self, t: float, head: Array | None, hand: Array | None) -> None:
        """One perceived frame captured at sim time ``t`` s: head centre (None: face lost) and hand (None: not seen).

        A frame without the face leaves the head track to age (its loss is the fail-safe's business);
        a frame without the hand ends the hand track (nothing there is the camera's answer).
        """
        if head is not None:
            self.head.push(t, np.asarray(head, dtype=np.float64))
        if hand is None:
            self.hand.clear()
        else:
            self.hand.push(t, np.asarray(hand, dtype=np.float64))

    def head_estimate(self, t: float) -> TrackEstimate | None:
        """The head centre's filtered position and velocity at sim time ``t`` s; None when never seen or lost."""
        return self._estimate(self.head, t)

    def hand_estimate(self, t: float) -> TrackEstimate | None:
        """The hand centre's filtered position and velocity at sim time ``t`` s; None when not seen or lost."""
        return self._estimate(self.hand, t)

    def _estimate(self, track: AlphaBetaTrack, t: float) -> TrackEstimate | None:
        last = track.last_t
        if last is None or t - last > self.cfg.track_timeout_s:
            return None
        est = track.estimate(t)
        assert est is not None
        # A fresh track's velocity is its first residuals' noise: read it as still until the filter settles.
        settled = track.samples >= self.cfg.settle_frames
        return TrackEstimate(position=est[0], velocity=est[1] if settled else np.zeros(3), age=t - last)

    def check(self, spoon: Spoon, *, t: float, near_face: bool, moving_in_reach: bool = False) -> Alert | None:
        """The first warning that applies to this spoon state at sim time ``t`` s, or None.

        ``near_face``: the spoon is inside the safety sphere, where a lost head track is itself a
        threat (fail-safe: the guard cannot see the head, so the spoon must not stay there moving).
        ``moving_in_reach``: the arm moves within reach of the person (``reach``), where perception
        silent for longer than ``silence_timeout_s`` is one too (the guard is blind to a person who
        can reach the spoon; an arm at rest needs no hold).
        """
        last = self.head.last_t
        age = math.inf if last is None else t - last
        seen = "never seen" if last is None else f"{age * 1000:.0f} ms old"
        if near_face and age > self.cfg.track_timeout_s:
            return Alert(f"head track lost near the face ({seen})", False, 0.0, math.nan)
        if moving_in_reach and age > self.cfg.silence_timeout_s:
            return Alert(
                f"perception silent while the arm moves within reach of the person (head track {seen}, "
                f"> {self.cfg.silence_timeout_s * 1000:.0f} ms)",
                False,
                0.0,
                math.nan,
            )
        return self._head(spoon, t) or self._hand(spoon, t)

    def _head(self, spoon: Spoon, t: float) -> Alert | None:
        est = self.head_estimate(t)
        if est is None:
            return None
        c = est.position
        p, _ = closest_points(spoon.flange, spoon.tip, c, c)
        away = p - c
        dist = float(np.linalg.norm(away))
        if dist < 1e-9:
            return None
        n = away / dist
        closing = float(est.velocity @ n)  # the head's speed towards the spoon
        separation = dist - self.head_radius - self.spoon_radius
        limit = closing * self.cfg.head_horizon_s + self.cfg.head_margin
        if closing > self.cfg.closing_speed and separation < limit:
            return Alert(
                f"head closing on the spoon at {closing * 1000:.0f} mm/s, {separation * 1000:.0f} mm away "
                f"(< {limit * 1000:.0f} mm)",
                True,
                closing,
                separation,
            )
        return None

    def _hand(self, spoon: Spoon, t: float) -> Alert | None:
        est = self.hand_estimate(t)
        if est is None:
            return None
        h = est.position
        axis = np.array([0.0, self.hand_half, 0.0])
        p, q = closest_points(spoon.flange, spoon.tip, h - axis, h + axis)
        gap = q - p
        dist = float(np.linalg.norm(gap))
        separation = dist - self.hand_radius - self.spoon_radius
        n = gap / dist if dist > 1e-9 else np.zeros(3)
        closing = float((spoon.velocity_at(p) - est.velocity) @ n)  # towards each other
        protective = max(closing, 0.0) * self.cfg.stop_time_s + self.cfg.hand_margin
        if closing > self.cfg.closing_speed and separation < protective:
            return Alert(
                f"hand in the spoon's path: {separation * 1000:.0f} mm away at {closing * 1000:.0f} mm/s "
                f"(< protective {protective * 1000:.0f} mm)",
                False,
                closing,
                separation,
                hand=h.copy(),
                hand_speed=max(-float(est.velocity @ n), 0.0),
            )
        return None


def person_guard(cfg: FeedingConfig, pcfg: ProximityConfig) -> PersonGuard | None:
    """The guard for the configured scene (None when disabled)."""
    if not pcfg.enabled:
        return None
    return PersonGuard(
        pcfg,
        head_radius=cfg.scene.person.head_radius,
        hand_radius=HAND_RADIUS,
        hand_half_length=HAND_HALF_LENGTH,
        spoon_radius=max(cfg.tool.bowl_half_size[1], cfg.tool.handle_radius),
    )
