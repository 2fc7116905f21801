"""Scripted head motions with seeded randomisation (issue 13): what a person does while being fed (pure).

A :class:`HeadMotion` is a profile with its drawn parameters; :meth:`HeadMotion.target`
gives the neck's drive target (offset from rest, turn and nod angles) ``t`` seconds after
the motion started. The sim moves its neck actuators to that target every physics step, so
the head follows through the neck's own dynamics (spring and damper, common.scene) and the
mouth frame (point and facing) moves with it.

Profiles, each drawn from ``numpy.random.default_rng(seed)``:

* ``still`` -- no motion.
* ``drift`` -- a slow drift of 2-4 cm at 0.5-1.5 cm/s, mostly sideways, that stays.
* ``nod`` -- one to three nods of 9-17 degrees at 0.4-0.8 Hz, then still.
* ``turn_away`` -- the head turns 46-80 degrees aside (either side) at 0.8-1.5 rad/s, stays
  turned 2-6 s, and turns back.
* ``lean_in`` -- the head leans 3-6 cm towards the robot at 1-4 cm/s and stays there.
* ``cough`` -- a 2-5 cm jerk forward at 0.2-0.4 m/s with the chin down, back after 0.3 s.

Directions are the sim's: the person faces -x (towards the robot), z is up; a positive turn
turns the face towards -y, a positive nod tips the chin down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.messages import HEAD_MOTIONS

Array = npt.NDArray[np.float64]

PROFILES: tuple[str, ...] = HEAD_MOTIONS


@dataclass(frozen=True, slots=True)
class HeadTarget:
    """Where the neck drives the head: offset from rest (m, (3,)), turn about z and nod (rad)."""

    offset: Array
    yaw: float
    pitch: float


def _ramp(t: float, t0: float, duration: float) -> float:
    """0 before t0, 1 after t0 + duration, linear in between."""
    if duration <= 0.0:
        return 1.0 if t >= t0 else 0.0
    return min(max((t - t0) / duration, 0.0), 1.0)


def _smooth(x: float) -> float:
    """Minimum-jerk smoothstep on [0, 1]."""
    return x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)


@dataclass(frozen=True, slots=True)
class HeadMotion:
    """A profile and its parameters (SI units, documented per profile in the module docstring)."""

    profile: str
    seed: int
    params: tuple[tuple[str, float], ...] = ()

    def param(self, name: str) -> float:
        return dict(self.params)[name]

    @property
    def duration(self) -> float:
        """s after its start by which the motion has settled (still: 0)."""
        p = dict(self.params)
        if self.profile == "drift":
            return p["delay"] + p["distance"] / p["speed"]
        if self.profile == "nod":
            return p["delay"] + p["nods"] / p["frequency"]
        if self.profile == "turn_away":
            return p["delay"] + 2.0 * p["angle"] / p["rate"] + p["hold"]
        if self.profile == "lean_in":
            return p["delay"] + p["distance"] / p["speed"]
        if self.profile == "cough":
            return p["delay"] + p["distance"] / p["speed"] + p["hold"] + p["distance"] / p["back_speed"]
        return 0.0

    def target(self, t: float) -> HeadTarget:  # noqa: C901 - one flat case per profile
        """The drive target ``t`` s after the motion started."""
        p = dict(self.params)
        zero = np.zeros(3)
        if self.profile == "still":
            return HeadTarget(zero, 0.0, 0.0)
        if self.profile == "drift":
            d = np.array([0.0, p["dir_y"], p["dir_z"]])
            s = _ramp(t, p["delay"], p["distance"] / p["speed"])
            return HeadTarget(d * p["distance"] * s, 0.0, 0.0)
        if self.profile == "nod":
            t0, f, n = p["delay"], p["frequency"], p["nods"]
            if t0 <= t <= t0 + n / f:
                return HeadTarget(zero, 0.0, p["amplitude"] * 0.5 * (1.0 - math.cos(2.0 * math.pi * f * (t - t0))))
            return HeadTarget(zero, 0.0, 0.0)
        if self.profile == "turn_away":
            t0, a, rate, hold = p["delay"], p["angle"], p["rate"], p["hold"]
            ramp = a / rate
            out = _ramp(t, t0, ramp)
            back = _ramp(t, t0 + ramp + hold, ramp)
            return HeadTarget(zero, p["side"] * a * (out - back), 0.0)
        if self.profile == "lean_in":
            s = _ramp(t, p["delay"], p["distance"] / p["speed"])
            return HeadTarget(np.array([-p["distance"] * s, 0.0, 0.0]), 0.0, 0.0)
        if self.profile == "cough":
            t0, dist, v, hold, vb = p["delay"], p["distance"], p["speed"], p["hold"], p["back_speed"]
            out = _ramp(t, t0, dist / v)
            back = _ramp(t, t0 + dist / v + hold, dist / vb)
            s = out - back
            return HeadTarget(np.array([-dist * s, 0.0, -0.3 * dist * s]), 0.0, p["chin"] * _smooth(s))
        raise ValueError(f"unknown head motion profile {self.profile!r}; one of {list(PROFILES)}")


def draw(profile: str, seed: int) -> HeadMotion:
    """A motion of ``profile`` with parameters drawn from ``seed`` (the same seed, the same motion)."""
    if profile not in PROFILES:
        raise ValueError(f"unknown head motion profile {profile!r}; one of {list(PROFILES)}")
    rng = np.random.default_rng([seed, PROFILES.index(profile)])
    u = rng.uniform
    params: dict[str, float] = {}
    if profile == "drift":
        angle = u(0.0, 2.0 * math.pi)
        d = np.array([math.cos(angle), 0.5 * math.sin(angle)])  # mostly sideways
        d /= np.linalg.norm(d)
        params = {
            "dir_y": float(d[0]),
            "dir_z": float(d[1]),
            "distance": u(0.02, 0.04),
            "speed": u(0.005, 0.015),
            "delay": u(0.0, 1.0),
        }
    elif profile == "nod":
        params = {
            "amplitude": u(math.radians(9), math.radians(17)),
            "frequency": u(0.4, 0.8),
            "nods": float(rng.integers(1, 4)),
            "delay": u(0.0, 2.0),
        }
    elif profile == "turn_away":
        params = {
            "angle": u(math.radians(46), math.radians(80)),
            "side": float(rng.choice([-1.0, 1.0])),
            "rate": u(0.8, 1.5),
            "hold": u(2.0, 6.0),
            "delay": u(0.5, 2.0),
        }
    elif profile == "lean_in":
        params = {"distance": u(0.03, 0.06), "speed": u(0.01, 0.04), "delay": u(0.0, 2.0)}
    elif profile == "cough":
        params = {
            "distance": u(0.02, 0.05),
            "speed": u(0.2, 0.4),
            "hold": 0.3,
            "back_speed": 0.1,
            "chin": u(0.1, 0.25),
            "delay": u(0.0, 2.0),
        }
    return HeadMotion(profile, seed, tuple(sorted(params.items())))
