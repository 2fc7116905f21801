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

Most states are far from any threshold, and the limits change at the rate the arm and the head move,
not at 250 Hz. :meth:`SpeedCheck.judge` therefore evaluates the body model in full only where a cheap,
rigorous bound cannot show that every probe is below ``exact_above`` (``[speed_limits]
monitor_exact_above``, 0.5) of every threshold; it keeps the last full evaluation (at q₀, head₀) and
bounds, at the state's q:

- each probe's speed, by the Jacobian at q₀ and how far it can have turned since: column i is
  zᵢ × (p − oᵢ), so |Δcolᵢ| ≤ ρ_{p,i}·Σ_{k<i}|Δq_k| + |Δp| + |Δoᵢ|, with ρ_{p,i} ≥ |p − oᵢ| for every
  q (the chain's link offsets from joint i to the probe) and |Δp| ≤ Σ_k ρ_{p,k}|Δq_k|;
- each separation, by s₀ less |Δp| and the head's own displacement (the head and neck follow it;
  distance to a capsule or box is 1-Lipschitz in the point and the segment);
- each threshold, by v_allowed ≥ max(v_min, v_ssm(s, v_min)) with v_min the region's limit for an
  immovable robot (the lowest v_pfl can be).

Every state is judged; one the bound clears is not over, and its use is below ``exact_above``, so
the reported peak use is exact wherever it is at or above that fraction.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.body import REGIONS, max_speed
from common.config import FeedingConfig
from common.impact import Evaluation, Excess, ImpactModel, impact_model, load_speed_limits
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


@dataclass(frozen=True, slots=True)
class _Full:
    """The last full evaluation :meth:`SpeedCheck.judge` bounds from."""

    q: Array  # (6,) rad
    head: Array  # (3,) m
    jacobians: Array  # (P, 3, 6)
    ssm_head: Array  # (P,) m/s, min over the head and the neck of v_ssm(s₀, v_min)
    ssm_static: Array  # (P,) m/s, the same over the parts that do not move with the head


class SpeedCheck:
    """Judges the arm's approach speeds against :class:`common.impact.ImpactModel`'s limits."""

    def __init__(self, impact: ImpactModel) -> None:
        self.impact = impact
        self.tolerance = impact.cfg.monitor_tolerance
        self.floor = impact.cfg.monitor_floor
        self.exact_above = impact.cfg.monitor_exact_above
        self.full_evaluations = self.judged = 0  # states judged, and of them evaluated in full (for benches)
        self._full: _Full | None = None
        # An upper bound on any probe's distance from any joint axis, m: the chain's link offsets and the
        # farthest probe frame beyond wrist_3 (triangle inequality). A point then moves at most Σ|q̇_i|·reach.
        model = impact.model
        links = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in range(2, model.njoints))
        tips = [float(np.linalg.norm(model.frames[f].placement.translation)) for f in impact.frames]
        self.reach = links + max(tips)
        # v_pfl is smallest for an immovable robot (m_R = inf, μ = m_H): each region's floor.
        cfg = impact.cfg

        def floor_of(region: str) -> float:
            r = REGIONS[region]
            return max_speed(cfg.force_limit_n, m_human=r.effective_mass, m_robot=math.inf, stiffness=r.stiffness)

        # The lowest threshold any pair can have.
        self.lowest_threshold = min(map(floor_of, REGIONS)) * (1.0 + self.tolerance) + self.floor  # m/s
        self._rho = _lever_arms(impact)
        # Per part: the lowest v_pfl any point can meet there (the head: face or skull); and whether it moves with
        # the perceived head (the head and the neck up to it) or stays where the config puts it.
        regions = impact.part_regions
        self._v_min = np.array([min(floor_of("face"), floor_of("skull"))] + [floor_of(r) for r in regions[1:]])
        self._follows_head = np.array([True, True] + [False] * (len(regions) - 2))
        self._v_floor = float(self._v_min.min())
        # |Δzᵢ|·|p − oᵢ| + |Δoᵢ| per unit of upstream turn: ρ_{p,i}, and ``reach`` for any joint origin's lever arm.
        self._rho_plus = self._rho + self.reach
        self._limit_scale = self.exact_above * (1.0 + self.tolerance)
        self._limit_floor = self.exact_above * self.floor

    def at_rest(self, v: Array, commanded: Array | None) -> bool:
        """True when no probe point can approach anything faster than the lowest threshold (skip the check)."""
        fastest = float(np.abs(v).sum())
        if commanded is not None:
            fastest = max(fastest, float(np.abs(commanded).sum()))
        return fastest * self.reach <= self.lowest_threshold

    def _keep(self, q: Array, head: Array, ev: Evaluation) -> _Full:
        """What the bound needs of a full evaluation: per probe, the lowest v_ssm(s₀, v_min) of the fixed parts and
        of those that follow the head."""
        cfg = self.impact.cfg
        ssm = (ev.separation - cfg.margin + self._v_min * cfg.stop_time_s) / self.impact.horizon  # (P, K)
        head_parts = self._follows_head
        return _Full(
            q=np.array(q, dtype=np.float64),
            head=np.array(head, dtype=np.float64),
            jacobians=ev.jacobians,
            ssm_head=ssm[:, head_parts].min(axis=1),
            ssm_static=ssm[:, ~head_parts].min(axis=1) if (~head_parts).any() else np.full(len(ssm), np.inf),
        )

    def judge(self, q: Array, v: Array, *, commanded: Array | None, head_center: Array | None) -> SpeedVerdict | None:
        """:meth:`check`, or None where the bound shows every probe below ``exact_above`` of every threshold."""
        self.judged += 1
        head = self.impact.person.head_center if head_center is None else np.asarray(head_center, dtype=np.float64)
        if self._full is not None and self._cleared(q, v, commanded, head):
            return None
        self.full_evaluations += 1
        return self.check(q, v, commanded=commanded, head_center=head)

    def _cleared(self, q: Array, v: Array, commanded: Array | None, head: Array) -> bool:
        """True when no probe can approach any part faster than ``exact_above`` of its threshold (module doc)."""
        full = self._full
        assert full is not None
        dq = np.abs(q - full.q)
        moved = self._rho @ dq  # (P,) |Δp| bound
        upstream = dq.cumsum() - dq  # (6,) Σ_{k<i} |Δq_k|: how far axis i has turned
        col_error = self._rho_plus * upstream  # (P, 6) |Δcolᵢ| bound, less |Δp| (added below, per unit of Σ|q̇|)
        d = head - full.head
        head_moved = math.sqrt(float(d @ d))
        # v_allowed ≥ max(v_min, ssm(s₀ − Δs, v_min)) ≥ max(min v_min, min_j ssm_j(s₀) − Δs_j / horizon) (module doc)
        h = self.impact.horizon
        ssm = np.minimum(full.ssm_static, full.ssm_head - head_moved / h) - moved / h
        limit = self._limit_scale * np.maximum(self._v_floor, ssm) + self._limit_floor  # (P,)
        # (Numpy's methods, not its functions: at six probes the call overhead is the cost.)
        for rates in (v, commanded):
            if rates is None:
                continue
            lin = full.jacobians @ rates  # (P, 3) each probe's velocity by the Jacobian at q₀
            r = np.abs(rates)
            speed = np.sqrt((lin * lin).sum(axis=1)) + col_error @ r + moved * r.sum()
            if (speed > limit).any():
                return False
        return True

    def check(self, q: Array, v: Array, *, commanded: Array | None, head_center: Array | None) -> SpeedVerdict:
        """The verdict at joint positions ``q`` (6,) rad, measured rates ``v`` and ``commanded`` rates (6,) rad/s.

        ``head_center`` (m, (3,)): the perceived head; None: the scene's rest position.
        """
        ev = self.impact.evaluate(q, head_center=head_center)
        head = self.impact.person.head_center if head_center is None else head_center
        self._full = self._keep(q, np.asarray(head, dtype=np.float64), ev)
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


def _lever_arms(impact: ImpactModel) -> Array:
    """(P, 6) m: ρ_{p,i} ≥ |p − oᵢ| at every configuration, 0 where joint i does not move probe p (the chain's
    link offsets from joint i to the probe's frame, triangle inequality)."""
    model = impact.model
    rho = np.zeros((len(impact.frames), 6))
    for p, f in enumerate(impact.frames):
        frame = model.frames[f]
        offset = float(np.linalg.norm(frame.placement.translation))
        for i in range(1, 7):  # Pinocchio's joints 1..6: the arm's, in order
            if frame.parentJoint >= i:
                links = range(i + 1, frame.parentJoint + 1)
                rho[p, i - 1] = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in links) + offset
    return rho


def speed_check(cfg: FeedingConfig, robot: RobotModel) -> SpeedCheck:
    """The check for the configured scene, with ``[speed_limits]`` from the same config file.

    Without the plate's reach zone: that is where the planner assumes a hand it cannot see and times its paths
    for one; the monitor judges the person it perceives and the configured body, and every motion, the scripted
    ones of the tests and benches too (docs/safety.md, "Where a hand can be unseen").
    """
    return SpeedCheck(impact_model(cfg, robot, load_speed_limits(cfg.source), unseen_hands=False))
