"""The speed check: measured and commanded approach speeds against the body-model limit (pure).

On each joint state the monitor asks :meth:`SpeedCheck.check` whether any probe point of the
arm (common/impact.py: the spoon tip, the flange, the wrists, the elbow) moves towards any body
region of the person faster than that pair's v_allowed(separation): the ISO/TS 15066 transient
limit F_max/sqrt(μk) with the arm's reflected mass along the approach, or more where the
separation leaves room to slow down (speed and separation monitoring). Two velocities are
judged at the measured configuration: the measured one (J·q̇) and the commanded one (J·q̇_ref,
from the mirrored reference). The head is where the person guard's track last saw it; the
other regions are the config's seated person. A speed above (1 + tolerance)·v_allowed + floor
is an excess; the monitor trips on it (estimator "speed").
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.body import REGIONS, max_speed
from common.config import FeedingConfig
from common.impact import Excess, ImpactModel, impact_model, load_speed_limits
from common.model import RobotModel

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SpeedVerdict:
    """One joint state's check: the worst pair of each velocity, and the excess if there is one."""

    measured: Excess  # the pair closest to (or furthest over) its threshold, measured velocity
    commanded: Excess | None  # the same for the commanded velocity (None: not given)
    over: Excess | None  # the worst pair over its threshold, if any
    over_kind: str  # "measured" | "commanded" | "" (none over)
    use: float  # largest speed / threshold of either velocity (>= 1: over)

    @property
    def reason(self) -> str:
        """Why it trips: the point, the region, the speed and the limit."""
        e = self.over
        if e is None:
            return ""
        return (
            f"{self.over_kind} {e.probe} towards the {e.region} ({e.part}) at {e.speed * 1000:.0f} mm/s > "
            f"{e.limit * 1000:.0f} mm/s allowed ({e.separation * 1000:.0f} mm away, m_R {e.robot_mass:.1f} kg)"
        )


class SpeedCheck:
    """Judges the arm's approach speeds against :class:`common.impact.ImpactModel`'s limits."""

    def __init__(self, impact: ImpactModel) -> None:
        self.impact = impact
        self.tolerance = impact.cfg.monitor_tolerance
        self.floor = impact.cfg.monitor_floor
        # An upper bound on any probe's distance from any joint axis, m: the chain's link offsets and the
        # farthest probe frame beyond wrist_3 (triangle inequality). A point then moves at most Σ|q̇_i|·reach.
        model = impact.model
        links = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in range(2, model.njoints))
        tips = [float(np.linalg.norm(model.frames[f].placement.translation)) for f in impact.frames]
        self.reach = links + max(tips)
        # The lowest threshold any pair can have: v_pfl is smallest for an immovable robot (m_R = inf, μ = m_H).
        v_min = min(
            max_speed(impact.cfg.force_limit_n, m_human=r.effective_mass, m_robot=math.inf, stiffness=r.stiffness)
            for r in REGIONS.values()
        )
        self.lowest_threshold = v_min * (1.0 + self.tolerance) + self.floor  # m/s

    def at_rest(self, v: Array, commanded: Array | None) -> bool:
        """True when no probe point can approach anything faster than the lowest threshold (skip the check)."""
        fastest = float(np.abs(v).sum())
        if commanded is not None:
            fastest = max(fastest, float(np.abs(commanded).sum()))
        return fastest * self.reach <= self.lowest_threshold

    def check(self, q: Array, v: Array, *, commanded: Array | None, head_center: Array | None) -> SpeedVerdict:
        """The verdict at joint positions ``q`` (6,) rad, measured rates ``v`` and ``commanded`` rates (6,) rad/s.

        ``head_center`` (m, (3,)): the perceived head; None: the scene's rest position.
        """
        ev = self.impact.evaluate(q, head_center=head_center)
        threshold = ev.allowed * (1.0 + self.tolerance) + self.floor
        best: tuple[float, str, Excess] | None = None
        worst: dict[str, Excess] = {}
        for kind, rates in (("measured", v), ("commanded", commanded)):
            if rates is None:
                continue
            speed = ev.approach(np.asarray(rates, dtype=np.float64))
            ratio = speed / threshold
            i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            e = Excess(
                probe=self.impact.probes[i].name,
                part=self.impact.parts[j],
                region=ev.region(int(i), int(j)),
                speed=float(speed[i, j]),
                limit=float(ev.allowed[i, j]),
                separation=float(ev.separation[i, j]),
                robot_mass=float(ev.robot_mass[i, j]),
            )
            worst[kind] = e
            r = float(ratio[i, j])
            if best is None or r > best[0]:
                best = (r, kind, e)
        assert best is not None
        use, kind, e = best
        over = e if use > 1.0 else None
        return SpeedVerdict(worst["measured"], worst.get("commanded"), over, kind if over else "", use)


def speed_check(cfg: FeedingConfig, robot: RobotModel) -> SpeedCheck:
    """The check for the configured scene, with ``[speed_limits]`` from the same config file.

    Without the plate's reach zone: that is where the planner assumes a hand it cannot see and times its paths
    for one; the monitor judges the person it perceives and the configured body, and every motion, the scripted
    ones of the tests and benches too (docs/safety.md, "Where a hand can be unseen").
    """
    return SpeedCheck(impact_model(cfg, robot, load_speed_limits(cfg.source), unseen_hands=False))
