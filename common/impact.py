"""Speed limits from the body model: how fast each robot point may move towards each body region (pure).

ISO/TS 15066 power and force limiting (Annex A.3.3): a robot point of reflected mass m_R
that hits a body region (spring constant k, effective mass m_H, :mod:`common.body`) at a
relative speed v gives a transient force F = v·sqrt(μ·k), μ = (1/m_H + 1/m_R)⁻¹. So the
speed *towards* the region is limited to

    v_pfl = F_max / sqrt(μ·k)

with m_R the arm's reflected mass along the approach direction u at that point, from
the operational-space inertia: m_R = 1 / (uᵀ J M⁻¹ Jᵀ u), J the point's linear Jacobian
(LOCAL_WORLD_ALIGNED), M the joint-space inertia (``pin.crba``, armature included).

Where the separation s (surface to surface) leaves room, speed and separation monitoring
(ISO/TS 15066 §5.5.4) allows more: the robot keeps its speed v for the tracker latency T_l
and the monitor's reaction T_r, then stops; a servo hold stops in a distance proportional to
the speed (d = v·T_s, ``bench/stopping.py``), so slowing from v to v_pfl takes (v − v_pfl)·T_s.
Contact then comes at v_pfl at most if

    v·(T_l + T_r) + (v − v_pfl)·T_s + C ≤ s   →   v_ssm(s) = (s − C + v_pfl·T_s) / (T_l + T_r + T_s)

and the limit is v_allowed(s) = max(v_pfl, v_ssm(s)) (continuous: v_ssm = v_pfl at
s = C + v_pfl·(T_l + T_r)). docs/safety.md derives and tabulates the figures.

The robot side is a small set of *probe points* (the spoon tip and points on the links that
can reach the person), each a sphere; the person is the config's seated figure: the head
sphere (face or skull by where it would be hit), the neck, the torso (chest), upper and
lower arms and the hands, as capsules and a box. The planner and the safety monitor both
evaluate :meth:`ImpactModel.evaluate`.

One more part is not a place the person's body is, but a place a hand can be unseen: the plate,
as a cylinder over it (``[speed_limits] hand_reach_height``), the person's hand (ISO/TS 15066
"hand and fingers"). A hand there may be anywhere in it, so it is met in whatever direction the
point moves: its speed counts whole (not its component towards the part), and the robot's
reflected mass is the largest along any direction (1 / the smallest eigenvalue of J M⁻¹ Jᵀ).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from common.body import PAPER_FORCE_LIMIT_N, REGIONS
from common.config import FeedingConfig, load_section
from common.errors import ConfigError
from common.model import FLANGE_FRAME, TOOL_FRAME, RobotModel
from common.scene import FACE_BROW_SIN, FACE_FACING_COS, person_parts

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SpeedLimitConfig:
    """The ``[speed_limits]`` table: the body-model limit's parameters (docs/safety.md, "Speed limits")."""

    force_limit_n: float  # N, F_max: the target transient force on any region (paper §2.5.3 V: 25 N)
    tracker_latency_s: float  # s, T_l: age of the perceived person when the monitor judges it
    reaction_s: float  # s, T_r: joint-state period + transport + the hold's delivery
    stop_time_s: float  # s, T_s: stopping distance / speed of a held arm (d = v·T_s)
    margin: float  # m, C: intrusion distance and geometric uncertainty
    monitor_tolerance: float  # dimensionless: the monitor trips above (1 + this) × v_allowed + monitor_floor
    monitor_floor: float  # m/s added to the monitor's threshold (velocity noise at rest)
    hand_reach_height: float = 0.15  # m over the plate's top: where an unseen hand can be (0: no such part)
    monitor_exact_above: float = 0.5  # the monitor evaluates in full every state its bound cannot show below this

    def check(self) -> SpeedLimitConfig:
        for name in ("force_limit_n",):
            if not getattr(self, name) > 0:
                raise ConfigError(f"speed_limits.{name} must be positive, got {getattr(self, name)!r}")
        for name in (
            "tracker_latency_s",
            "reaction_s",
            "stop_time_s",
            "margin",
            "monitor_tolerance",
            "monitor_floor",
            "hand_reach_height",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"speed_limits.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 < self.monitor_exact_above <= 1:
            raise ConfigError(f"speed_limits.monitor_exact_above must be in (0, 1], got {self.monitor_exact_above!r}")
        if self.tracker_latency_s + self.reaction_s + self.stop_time_s <= 0:
            raise ConfigError("speed_limits: tracker_latency_s + reaction_s + stop_time_s must be positive")
        return self


def load_speed_limits(path: Path | str) -> SpeedLimitConfig:
    """Read and check ``[speed_limits]``."""
    return load_section(path, "speed_limits", SpeedLimitConfig).check()


@dataclass(frozen=True, slots=True)
class Probe:
    """A robot point that can reach the person: a sphere on a Pinocchio frame."""

    name: str
    frame: str  # Pinocchio frame name (its origin is the point)
    radius: float  # m, the link's collision radius there


def default_probes(cfg: FeedingConfig) -> tuple[Probe, ...]:
    """The spoon tip, the flange and the wrist and elbow joint origins (radii: Menagerie's collision capsules)."""
    t = cfg.tool
    return (
        Probe("spoon_tip", TOOL_FRAME, max(t.bowl_half_size[1], t.handle_radius)),  # the bowl's half width
        Probe("flange", FLANGE_FRAME, max(t.holder_radius, 0.04)),  # wrist_3's cylinder, r 0.04
        Probe("wrist_3", "wrist_3_joint", 0.04),  # wrist_2_link's capsule, r 0.04
        Probe("wrist_2", "wrist_2_joint", 0.04),  # wrist_1_link's capsule, r 0.04
        Probe("forearm_end", "wrist_1_joint", 0.04),  # the forearm's end: forearm r 0.038, wrist_1 0.04
        Probe("elbow", "elbow_joint", 0.055),  # the elbow's capsule, r 0.055
    )


@dataclass(frozen=True, slots=True)
class Capsule:
    """A body part: the segment a–b swept by ``radius`` (a sphere when a = b)."""

    part: str  # e.g. "upper_arm_left"
    region: str  # its common.body region; "head": face or skull by the contact point
    a: Array  # m (3,)
    b: Array  # m (3,)
    radius: float  # m


@dataclass(frozen=True, slots=True)
class ReachZone:
    """A vertical cylinder where a hand can be that perception may not see (over the plate)."""

    part: str  # its name among the parts, e.g. "plate_reach"
    region: str  # the common.body region a point meets there ("hand")
    center: Array  # m (2,), x and y of its axis
    radius: float  # m
    z_lo: float  # m, its bottom (the plate's top)
    z_hi: float  # m, its top

    def separation(self, points: Array) -> tuple[Array, Array]:
        """Distance (P,) m from each point to the cylinder (0 inside) and the unit direction (P, 3) to its nearest
        point (0 inside)."""
        rel = points[:, :2] - self.center[None, :]
        rho = np.linalg.norm(rel, axis=1)
        scale = np.where(rho > self.radius, self.radius / np.where(rho > 0, rho, 1.0), 1.0)
        z = np.clip(points[:, 2], self.z_lo, self.z_hi)
        near = np.column_stack([self.center[None, :] + rel * scale[:, None], z])
        gap = near - points
        dist = np.linalg.norm(gap, axis=1)
        unit = np.where(dist[:, None] > 1e-9, gap / np.where(dist > 1e-9, dist, 1.0)[:, None], 0.0)
        return dist, unit


@dataclass(frozen=True, slots=True)
class PersonGeometry:
    """The seated person of the config's scene, for the speed limits (head at its rest centre)."""

    head_center: Array  # m (3,), rest centre (scene.head_center)
    head_radius: float  # m
    neck_radius: float  # m
    neck_bottom: Array  # m (3,), where the neck meets the torso (its top end follows the head)
    torso_lo: Array  # m (3,), the torso box's lower corner
    torso_hi: Array  # m (3,), upper corner
    limbs: tuple[Capsule, ...]  # upper arms, lower arms, hands
    reach: ReachZone | None = None  # where a hand can be unseen (None: nowhere but the limbs)


def person_geometry(cfg: FeedingConfig, *, hand_reach_height: float = 0.0) -> PersonGeometry:
    """The person at rest from ``common.scene.person_parts``: the very parts the sim's body model is built of, and
    the plate's cylinder to ``hand_reach_height`` m over its top (0: none) as where a hand can be unseen."""
    parts = {part.name: part for part in person_parts(cfg)}
    head, neck, torso = parts["head"], parts["neck"], parts["torso"]
    limbs = tuple(
        Capsule(part.name, part.region, np.array(part.a), np.array(part.b), part.radius)
        for part in parts.values()
        if part.region in ("upper_arm", "lower_arm", "hand")
    )
    centre, half = np.array(torso.a), np.array(torso.half_size)
    return PersonGeometry(
        head_center=np.array(head.a),
        head_radius=head.radius,
        neck_radius=neck.radius,
        neck_bottom=np.array(neck.a),
        torso_lo=centre - half,
        torso_hi=centre + half,
        limbs=limbs,
        reach=_plate_reach(cfg, hand_reach_height) if hand_reach_height > 0 else None,
    )


def _plate_reach(cfg: FeedingConfig, height: float) -> ReachZone:
    """The cylinder over the plate: its rim, from its top to ``height`` m above (a hand steadying the plate or
    held over the food while the spoon scoops)."""
    plate, top = cfg.scene.plate, cfg.scene.table.top_z + cfg.scene.plate.height
    return ReachZone("plate_reach", "hand", np.array(plate.center, dtype=np.float64), plate.radius, top, top + height)


@dataclass(frozen=True, slots=True)
class Evaluation:
    """The limits at one configuration: every (probe, part) pair. Arrays are (P, K) unless noted."""

    parts: tuple[str, ...]  # (K,) body part names: head, neck, chest, the limbs
    part_regions: tuple[str, ...]  # (K,) their common.body regions; the head's ("") is face or skull per point
    face: npt.NDArray[np.bool_]  # (P,) the point would meet the head's face (else its skull and forehead)
    points: Array  # (P, 3) m, the probe points
    jacobians: Array  # (P, 3, 6) linear Jacobians, LOCAL_WORLD_ALIGNED
    normals: Array  # (P, K, 3) unit direction from each point towards the part's nearest point
    separation: Array  # m, surface to surface (negative: penetrating)
    robot_mass: Array  # kg, m_R along the normal
    v_pfl: Array  # m/s, the power-and-force limit
    allowed: Array  # m/s, max(v_pfl, v_ssm(separation))
    whole: npt.NDArray[np.bool_]  # (K,) parts met whichever way a point moves (a reach zone): the speed counts whole

    def region(self, i: int, j: int) -> str:
        """The common.body region probe ``i`` would meet on part ``j``."""
        if j == 0:
            return "face" if bool(self.face[i]) else "skull"
        return self.part_regions[j]

    @property
    def regions(self) -> npt.NDArray[np.str_]:
        """(P, K) region names of every pair (for reports; the check itself uses :meth:`region`)."""
        return np.array([[self.region(i, j) for j in range(len(self.parts))] for i in range(len(self.face))])

    def approach(self, qd: Array) -> Array:
        """Speed of each point towards each part (m/s, (P, K); positive: approaching) for joint rates qd (6,)."""
        v = self.jacobians @ qd  # (P, 3)
        towards = np.einsum("pkx,px->pk", self.normals, v)
        if self.whole.any():
            towards[:, self.whole] = np.linalg.norm(v, axis=1)[:, None]
        return towards


@dataclass(frozen=True, slots=True)
class Excess:
    """The worst (probe, part) pair of a speed check."""

    probe: str
    part: str
    region: str
    speed: float  # m/s towards the part
    limit: float  # m/s, v_allowed
    separation: float  # m
    robot_mass: float  # kg

    @property
    def ratio(self) -> float:
        return self.speed / self.limit


class ImpactModel:
    """Reflected masses and allowed approach speeds of the probe points towards the person (one Pinocchio data)."""

    def __init__(
        self,
        robot: RobotModel,
        person: PersonGeometry,
        cfg: SpeedLimitConfig,
        *,
        probes: tuple[Probe, ...],
    ) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.new_data()
        self.person = person
        self.cfg = cfg
        self.probes = probes
        self.frames = [self.model.getFrameId(p.frame) for p in probes]
        if any(f >= self.model.nframes for f in self.frames):
            raise ConfigError(f"probe frames {[p.frame for p in probes]}: not all in the robot model")
        self.probe_radius = np.array([p.radius for p in probes])
        limbs = person.limbs
        self.reach = person.reach
        zone = (self.reach.part,) if self.reach else ()
        self.parts = ("head", "neck", "chest") + tuple(c.part for c in limbs) + zone
        self._limb_a = np.array([c.a for c in limbs]).reshape(-1, 3)
        self._limb_b = np.array([c.b for c in limbs]).reshape(-1, 3)
        self._limb_r = np.array([c.radius for c in limbs])
        self._limb_region = [c.region for c in limbs]
        self._neck_bottom = person.neck_bottom
        # Per region: k (N/m) and m_H (kg); the head's pairs choose face or skull per contact point.
        fixed = ["", "neck", "chest"] + self._limb_region + ([self.reach.region] if self.reach else [])
        self._k = np.array([0.0] + [REGIONS[r].stiffness for r in fixed[1:]])
        self._m_h = np.array([0.0] + [REGIONS[r].effective_mass for r in fixed[1:]])
        self.part_regions = tuple(fixed)
        face, skull = REGIONS["face"], REGIONS["skull"]
        self._head_k = (face.stiffness, skull.stiffness)
        self._head_m = (face.effective_mass, skull.effective_mass)
        self.horizon = cfg.tracker_latency_s + cfg.reaction_s + cfg.stop_time_s
        self._whole = np.array([False] * (len(self.parts) - 1) + [self.reach is not None])

    # -- the two formulas

    def reflected_mass(self, q: Array, probe: int, u: Array) -> float:
        """m_R = 1/(uᵀ J M⁻¹ Jᵀ u), kg, of probe ``probe`` (index) along the unit direction ``u`` (3,) at ``q``."""
        jac, minv = self._kinematics(np.asarray(q, dtype=np.float64))
        j = jac[probe]
        u = np.asarray(u, dtype=np.float64)
        return float(1.0 / (u @ j @ minv @ j.T @ u))

    def allowed_speed(self, separation: Array | float, v_pfl: Array | float) -> Array:
        """v_allowed = max(v_pfl, (s − C + v_pfl·T_s)/(T_l + T_r + T_s)), m/s (element-wise)."""
        c = self.cfg
        ssm = (np.asarray(separation) - c.margin + np.asarray(v_pfl) * c.stop_time_s) / self.horizon
        return np.maximum(v_pfl, ssm)

    # -- evaluation

    def _kinematics(self, q: Array) -> tuple[Array, Array]:
        """Linear Jacobians of the probes (P, 3, 6) and M⁻¹ (6, 6) at q; leaves the frames placed."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        jac = np.array([pin.getFrameJacobian(m, d, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3] for f in self.frames])
        mass = pin.crba(m, d, q)  # includes the model's armature (as MuJoCo's); upper triangle
        mass = np.triu(mass) + np.triu(mass, 1).T
        return jac, np.linalg.inv(mass)

    def evaluate(self, q: Array, *, head_center: Array | None = None) -> Evaluation:
        """The limits of every probe towards every body part at joint positions ``q`` (6,) rad.

        ``head_center`` (m, (3,)): the perceived head centre; None: the scene's rest centre. The neck
        runs from the torso top to the head, so it follows the head.
        """
        q = np.asarray(q, dtype=np.float64)
        jac, minv = self._kinematics(q)
        pts = np.array([self.data.oMf[f].translation for f in self.frames])  # (P, 3)
        head = self.person.head_center if head_center is None else np.asarray(head_center, dtype=np.float64)
        pers = self.person
        # Capsules: head (a sphere), neck, limbs.
        a = np.vstack([head, self._neck_bottom, self._limb_a])
        b = np.vstack([head, head - np.array([0.0, 0.0, pers.head_radius]), self._limb_b])
        r = np.concatenate([[pers.head_radius, pers.neck_radius], self._limb_r])
        ab = b - a  # (C, 3)
        len2 = np.einsum("cx,cx->c", ab, ab)
        rel = pts[:, None, :] - a[None, :, :]  # (P, C, 3)
        t = np.where(len2 > 0, np.einsum("pcx,cx->pc", rel, ab) / np.where(len2 > 0, len2, 1.0), 0.0)
        near = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
        gap = near - pts[:, None, :]
        dist = np.linalg.norm(gap, axis=2)
        sep_caps = dist - r[None, :]
        # The torso box.
        box_near = np.clip(pts, pers.torso_lo, pers.torso_hi)
        box_gap = box_near - pts
        box_dist = np.linalg.norm(box_gap, axis=1)
        inside = box_dist < 1e-9
        centre = (pers.torso_lo + pers.torso_hi) / 2
        box_gap = np.where(inside[:, None], centre - pts, box_gap)
        box_sep = np.where(inside, -np.min(np.minimum(pts - pers.torso_lo, pers.torso_hi - pts), axis=1), box_dist)
        # Order the parts as self.parts: head, neck, chest, limbs.
        gaps = np.concatenate([gap[:, :2], box_gap[:, None], gap[:, 2:]], axis=1)  # (P, K, 3)
        sep = np.concatenate([sep_caps[:, :2], box_sep[:, None], sep_caps[:, 2:]], axis=1)
        norm = np.linalg.norm(gaps, axis=2, keepdims=True)
        normals = np.where(norm > 1e-9, gaps / np.where(norm > 1e-9, norm, 1.0), 0.0)
        # m_R along each normal: 1/(nᵀ J M⁻¹ Jᵀ n).
        lam_inv = (jac @ minv) @ jac.transpose(0, 2, 1)  # (P, 3, 3)
        inv_mr = np.maximum(np.einsum("pkx,pkx->pk", normals @ lam_inv, normals), 1e-12)
        if self.reach is not None:
            # Met whichever way the point moves: the largest reflected mass of any direction.
            zone_sep, zone_dir = self.reach.separation(pts)
            sep = np.column_stack([sep, zone_sep])
            normals = np.concatenate([normals, zone_dir[:, None, :]], axis=1)
            inv_mr = np.column_stack([inv_mr, np.maximum(np.linalg.eigvalsh(lam_inv)[:, 0], 1e-12)])
        sep = sep - self.probe_radius[:, None]
        robot_mass = 1.0 / inv_mr
        # The head: face below the brow on the robot's side, skull and forehead elsewhere.
        outward = -normals[:, 0, :]  # the head surface's normal where the point would hit
        face = (-outward[:, 0] >= FACE_FACING_COS) & (outward[:, 2] <= FACE_BROW_SIN)
        k = np.broadcast_to(self._k, sep.shape).copy()
        m_h = np.broadcast_to(self._m_h, sep.shape).copy()
        k[:, 0] = np.where(face, *self._head_k)
        m_h[:, 0] = np.where(face, *self._head_m)
        mu = 1.0 / (1.0 / m_h + inv_mr)
        v_pfl = self.cfg.force_limit_n / np.sqrt(mu * k)
        return Evaluation(
            parts=self.parts,
            part_regions=self.part_regions,
            face=face,
            points=pts,
            jacobians=jac,
            normals=normals,
            separation=sep,
            robot_mass=robot_mass,
            v_pfl=v_pfl,
            allowed=self.allowed_speed(sep, v_pfl),
            whole=self._whole,
        )

    def worst(self, ev: Evaluation, speed: Array) -> Excess:
        """The pair whose approach ``speed`` (m/s, (P, K)) is the largest fraction of its limit."""
        ratio = speed / ev.allowed
        i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        return Excess(
            probe=self.probes[i].name,
            part=self.parts[j],
            region=ev.region(int(i), int(j)),
            speed=float(speed[i, j]),
            limit=float(ev.allowed[i, j]),
            separation=float(ev.separation[i, j]),
            robot_mass=float(ev.robot_mass[i, j]),
        )


def impact_model(
    cfg: FeedingConfig, robot: RobotModel, slc: SpeedLimitConfig, *, unseen_hands: bool = True
) -> ImpactModel:
    """The model for the configured scene and tool, with the default probe points; ``unseen_hands``: with the
    plate's reach zone (``slc.hand_reach_height``) as a hand, as the planner times its paths."""
    if slc.force_limit_n != PAPER_FORCE_LIMIT_N:
        logger.info("speed limits for %.1f N (the paper's threshold is %.1f N)", slc.force_limit_n, PAPER_FORCE_LIMIT_N)
    person = person_geometry(cfg, hand_reach_height=slc.hand_reach_height if unseen_hands else 0.0)
    return ImpactModel(robot, person, slc, probes=default_probes(cfg))
