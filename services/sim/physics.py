"""MuJoCo side of the sim: the scene, the joint servo, measurements, contacts.

The servo is the Menagerie UR5e's position actuator (force = kp·(ctrl − q) −
kd·q̇) driven with a feed-forward target:

    ctrl = q_ref + (kd·q̇_ref + τ_ff) / kp,   τ_ff = M(q)·q̈_ref + c(q, q̇) + g(q)

so the actuator force becomes kp·(q_ref − q) + kd·(q̇_ref − q̇) + τ_ff: PD tracking
plus inverse-dynamics feed-forward with gravity compensation. Without it the
arm lags by kd/kp · velocity (0.2 s · v) and sags under gravity. M and the bias
forces come from MuJoCo at the current state (``mj_step1``), the control is
set, then ``mj_step2`` integrates.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig
from common.messages import HAND_SPEED
from common.scene import REGION_GROUP, SPOON_TIP_BODY, build_model, hand_rest, index_scene
from services.sim.holder import Holder
from services.sim.tissue import TissueContacts

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]
IMPLICITFAST = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
# m/s: a bound on how fast a robot geom and a person geom close on each other (the arm at its joint limits
# reaches ~8 m/s at the spoon, a cough or a hand 0.5 m/s): pairs further apart than this times a control
# period cannot touch within it, so the tissue springs look for contacts once a period (SimWorld.advance).
NEAR_SPEED_MPS = 10.0


@dataclass(frozen=True, slots=True)
class ContactSummary:
    """Robot–scene contact forces, N (see common.messages.Contacts)."""

    person_n: float
    regions: dict[str, float]  # N per body region (common.body.REGIONS), from the tissue springs
    head_n: float
    torso_n: float
    arms_n: float
    table_n: float
    other_n: float
    max_n: float
    max_robot_body: str
    max_scene_body: str
    count: int
    self_n: float = 0.0  # the largest contact of the arm with itself (links, spoon)


def _contiguous(ids: npt.NDArray[np.int64]) -> slice:
    """The slice ``ids`` are (a view where a fancy index would copy)."""
    if not np.array_equal(ids, np.arange(ids[0], ids[0] + len(ids))):
        raise ValueError(f"expected contiguous ids, got {ids.tolist()}")
    return slice(int(ids[0]), int(ids[0]) + len(ids))


class SimWorld:
    """The feeding scene in MuJoCo, stepped with the feed-forward servo."""

    def __init__(self, cfg: FeedingConfig) -> None:
        self.cfg = cfg
        self.model = build_model(cfg)
        self.data = mujoco.MjData(self.model)
        self.idx = index_scene(self.model)
        self.hand_tracked = False  # the raised hand is reported by the "tracker" (tracked_hand)
        m, i = self.model, self.idx
        self.kp = np.array([m.actuator_gainprm[a, 0] for a in i.arm_actuators])
        self.kd = np.array([-m.actuator_biasprm[a, 2] for a in i.arm_actuators])
        self.lower = np.array([m.jnt_range[m.dof_jntid[d], 0] for d in i.arm_dof]) + cfg.sim.position_margin
        self.upper = np.array([m.jnt_range[m.dof_jntid[d], 1] for d in i.arm_dof]) - cfg.sim.position_margin
        self.feedforward = cfg.sim.feedforward
        self.imperfect = cfg.sim.imperfections
        self.rng = np.random.default_rng(self.imperfect.seed)
        if self.imperfect.enabled:
            self._apply_imperfections()
        self.head_rest = np.array(cfg.scene.head_center, dtype=np.float64)
        self.tissue = TissueContacts(m, i, damping=cfg.scene.tissue.damping)
        # The holder's hall sensor has noise whether or not the imperfections are on: it is a sensor's, seeded.
        self.holder = Holder(m, cfg.tool.compliance, np.random.default_rng([self.imperfect.seed, 1]))
        self.holder_let_go = False  # the holder's coupling let the spoon go in the last control period
        self._peak: ContactSummary | None = None  # the step with the largest contact since take_contact_peak
        self._region_peak: dict[str, float] = {}  # N, each region's largest since take_contact_peak
        self.hand_rest = np.array(hand_rest(cfg, "right"))  # where the raised hand's anchor rests
        self.hand_target: Array | None = None  # where the raised hand's anchor is going; None: the lap
        self.hand_speed = HAND_SPEED
        self._hand_still = False  # the hand's anchor is where it is going
        self.steps = 0
        self.timestep_ns = round(m.opt.timestep * 1e9)
        self._qacc = np.zeros(m.nv)
        self._mqacc = np.zeros(m.nv)
        self._effort = np.zeros(6)
        # Views on MuJoCo's arrays, made once (each attribute read makes a new one): the arm's dofs and actuators
        # are contiguous in the scene (common.scene), so these write and read in place.
        self._arm = _contiguous(i.arm_dof)
        self._v = self.data.qvel[self._arm]
        self._bias = self.data.qfrc_bias
        self._ctrl = self.data.ctrl[_contiguous(i.arm_actuators)]
        self._force = self.data.actuator_force[_contiguous(i.arm_actuators)]
        self._qacc_arm = self._qacc[self._arm]
        self._kd_kp = self.kd / self.kp
        self.free_period_step = cfg.sim.free_period_step
        regions = {r: 0.0 for r in self.tissue.region_forces()}
        self._untouched = ContactSummary(0.0, regions, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, "", "", 0)
        self.reset(np.array(cfg.sim.initial_positions, dtype=np.float64))

    def _apply_imperfections(self) -> None:
        """Joint friction and a payload heavier than the model's (the servo's feed-forward knows it)."""
        m, i, imp = self.model, self.idx, self.imperfect
        m.dof_frictionloss[i.arm_dof] = imp.friction
        m.dof_damping[i.arm_dof] = imp.damping
        for name in ("spoon", SPOON_TIP_BODY):
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name) >= 0:
                spoon = m.body(name).id
                m.body_mass[spoon] *= imp.payload_factor
                m.body_inertia[spoon] *= imp.payload_factor

    def measured(self) -> tuple[Array, Array, Array]:
        """What the joint sensors report: q rad, q̇ rad/s, effort N·m (with noise when imperfect)."""
        q, qd, tau = self.q(), self.qd(), self.effort()
        imp = self.imperfect
        if imp.enabled:
            q = q + self.rng.normal(0.0, imp.encoder_noise, 6) if imp.encoder_noise > 0 else q
            qd = qd + self.rng.normal(0.0, imp.velocity_noise, 6) if imp.velocity_noise > 0 else qd
            tau = tau + self.rng.normal(0.0, imp.effort_noise, 6) if imp.effort_noise > 0 else tau
        return q, qd, tau

    def head_center(self) -> Array:
        """World position of the head sphere's centre, m (3,)."""
        return self.data.xpos[self.idx.head_body].copy()

    def set_hand(self, pos: Array | None, *, tracked: bool = True, speed: float | None = None) -> None:
        """Raise the person's right hand towards ``pos`` (m, world; None: back to the lap) at ``speed`` m/s.

        The hand's anchor moves there in a straight line and the hand follows on its compliant
        mount: it is moved, never teleported. ``tracked`` False hides it from :meth:`tracked_hand`
        (the tracker misses it: a blind contact).
        """
        self.hand_target = None if pos is None else np.asarray(pos, dtype=np.float64).copy()
        self._hand_still = False
        if speed is not None:
            self.hand_speed = speed
        self.hand_tracked = pos is not None and tracked

    def hand_position(self) -> Array:
        """World position of the raisable hand's centre, m (3,)."""
        return self.data.xpos[self.idx.hand_body].copy()

    def tracked_hand(self) -> Array | None:
        """The raised hand's centre as a tracker reports it, m (3,); None when on the lap or untracked."""
        if not self.hand_tracked:
            return None
        return self.hand_position()

    def _move_hand_anchor(self, dt: float) -> None:
        if self._hand_still:
            return
        anchor = self.data.mocap_pos[self.idx.hand_mocap]
        target = self.hand_rest if self.hand_target is None else self.hand_target
        delta = target - anchor
        dist = float(np.linalg.norm(delta))
        if dist <= self.hand_speed * dt:
            anchor[:] = target
            self._hand_still = True  # until the next set_hand
        else:
            anchor += delta * (self.hand_speed * dt / dist)

    def reseat_spoon(self) -> str:
        """The caregiver puts a released spoon back on its holder (a no-op while it is on); '' or why it stays off.

        Not into someone: where the seated spoon would be inside a body region (the hand that knocked it off
        still there), it stays off, as a caregiver would wait for the hand to leave."""
        if not self.holder.released:
            return ""
        m, d = self.model, self.data
        self.holder.reseat(m, d)
        mujoco.mj_forward(m, d)
        for g in self.holder.geoms:
            for p in self.idx.person_geoms:
                if mujoco.mj_geomDistance(m, d, int(g), int(p), 0.001, None) < 0.0:
                    why = f"the spoon stays off: its place on the holder is inside the {m.body(m.geom_bodyid[p]).name}"
                    self.holder.let_go(m, why)
                    return why
        self.tissue.leave_out(())
        logger.info("the spoon re-seated on its holder at sim time %.3f s", d.time)
        return ""

    def reset(self, q: Array) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self._peak, self._region_peak = None, {}
        self._hand_still = False
        self.holder.reseat(self.model, self.data)
        self.tissue.leave_out(())
        self.data.qpos[self.idx.arm_qpos] = q
        self.data.ctrl[self.idx.arm_actuators] = q
        mujoco.mj_forward(self.model, self.data)
        self.steps = 0

    @property
    def stamp_ns(self) -> int:
        """Sim time in integer ns (step count × timestep, no float drift)."""
        return self.steps * self.timestep_ns

    @property
    def time(self) -> float:
        return self.stamp_ns * 1e-9

    def q(self) -> Array:
        return self.data.qpos[self.idx.arm_qpos].copy()

    def qd(self) -> Array:
        return self.data.qvel[self.idx.arm_dof].copy()

    def effort(self) -> Array:
        """Actuator torques applied over the last step, N·m (what the joints' torque sensing reads).

        The Menagerie model integrates with ``implicitfast``: the servo's damping acts on the
        step's new velocity, so the torque applied over the step is MuJoCo's ``actuator_force``
        (computed at the old velocity) minus kd·Δq̇. Without that correction a momentum observer
        reads kd·dt·q̈ (0.8 kg·m² × q̈ on the big joints) as an external torque.
        """
        return self._effort.copy()

    def step(self, q_ref: Array, qd_ref: Array, qdd_ref: Array) -> None:
        """One physics step tracking the reference."""
        self.advance(q_ref, qd_ref, qdd_ref, 1)

    def advance(self, q_ref: Array, qd_ref: Array, qdd_ref: Array, steps: int) -> None:
        """One control period of ``steps`` physics steps (``sim.control_rate_hz``) on the reference at the end of
        the first (rad, rad/s, rad/s²), carried on over the others to second order.

        The servo's target and its inverse-dynamics feed-forward are set once a period, as a UR's 500 Hz
        controller sets them; its PD acts at every physics step (MuJoCo's actuator). The tissue springs' broad
        phase runs once a period: robot–person pairs within ``NEAR_SPEED_MPS`` × the period of touching are
        looked at every step. Away from any contact (no such pair, no MuJoCo contact, the holder's slide seated
        and still) the period is one physics step (``sim.free_period_step``: 2 ms, the step the rigid spoon had
        everywhere), the seated spoon locked on its stop; near one, ``steps`` steps of ``sim.timestep``, the step
        the holder's 20 g on stiff tissue needs (0.4 ms).
        """
        m, d, v = self.model, self.data, self._v
        dt = m.opt.timestep
        self.holder_let_go = False
        mujoco.mj_step1(m, d)
        if self.feedforward:
            self._qacc_arm[:] = qdd_ref
            mujoco.mj_mulM(m, d, self._mqacc, self._qacc)
            ctrl = q_ref + (self.kd * qd_ref + self._mqacc[self._arm] + self._bias[self._arm]) / self.kp
            rate = qd_ref + self._kd_kp * qdd_ref  # d(ctrl)/dt of the reference's own drift
        else:
            ctrl, rate = q_ref, qd_ref
        self._move_hand_anchor(dt * steps)
        near = self.tissue.look(d, NEAR_SPEED_MPS * dt * steps)
        if self.free_period_step and not near and d.ncon == 0 and self.holder.settled(d):
            span = steps * dt - dt  # one step to the period's end
            self._ctrl[:] = ctrl + span * rate + 0.5 * span * span * qdd_ref
            v_before = v.copy()
            m.opt.timestep = steps * dt
            self.holder.lock(m, d)
            mujoco.mj_step1(m, d)  # the mass matrix again, with the slide locked (the feed-forward is the arm's)
            mujoco.mj_step2(m, d)
            self.holder.unlock(m, d)
            m.opt.timestep = dt
            self.steps += steps
        else:
            for n in range(steps):
                if n:
                    mujoco.mj_step1(m, d)
                k = n * dt
                self._ctrl[:] = ctrl + k * rate + 0.5 * k * k * qdd_ref
                if near:
                    self.tissue.apply(m, d)
                v_before = v.copy()
                mujoco.mj_step2(m, d)
                self.steps += 1
                if self.tissue.touches or d.ncon:  # a contact shorter than a publication period is still reported
                    self._judge_contacts()
        implicit = self.kd * (v - v_before) if m.opt.integrator == IMPLICITFAST else 0.0
        self._effort = self._force - implicit
        self._let_go(self.holder.check(m, d, []))  # past its release with no contact left (it cannot be: fail safe)

    def _judge_contacts(self) -> None:
        """After a physics step with a contact: the peak since the last publication, and the holder's coupling."""
        c = self.contacts()
        if self._peak is None or c.max_n > self._peak.max_n:
            self._peak = c
        for region, f in c.regions.items():
            if f > self._region_peak.get(region, 0.0):
                self._region_peak[region] = f
        self._let_go(self.holder.check(self.model, self.data, self.tissue.touches))

    def _let_go(self, let_go: bool) -> None:
        if let_go:
            self.holder_let_go = True
            self.tissue.leave_out(self.holder.geoms)

    def open_viewer(self):  # type: ignore[no-untyped-def]
        """MuJoCo's passive viewer on this world (--viewer), or None where there is no display."""
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            logger.warning("--viewer: no display here (DISPLAY unset); running headless")
            return None
        import mujoco.viewer

        return mujoco.viewer.launch_passive(self.model, self.data)

    def set_head_offset(self, offset: Array) -> None:
        """Drive the neck: head displacement from rest, m (x, y, z)."""
        self.data.ctrl[self.idx.neck_actuators] = offset

    def set_head_yaw(self, angle: float) -> None:
        """Drive the head's turn about z, rad: 0 faces the robot (-x); positive turns the face towards -y."""
        self.data.ctrl[self.idx.yaw_actuator] = angle

    def set_head_pitch(self, angle: float) -> None:
        """Drive the head's nod about its own y, rad: positive tips the chin down."""
        self.data.ctrl[self.idx.pitch_actuator] = angle

    def head_pose(self) -> tuple[Array, Array]:
        """World position (3,) and rotation matrix (3, 3) of the head; it faces along its -x axis."""
        return self.head_center(), self.data.xmat[self.idx.head_body].reshape(3, 3).copy()

    def site_pose(self, site: int) -> tuple[Array, Array]:
        """World position (3,) and rotation matrix (3, 3) of a site."""
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    def take_contact_peak(self) -> ContactSummary:
        """The contacts of the step with the largest force since the last call (this step's if none touched),
        with each region's largest force over those steps."""
        peak, regions = self._peak, self._region_peak
        self._peak, self._region_peak = None, {}
        if peak is None or peak.max_n <= 0.0:
            return self.contacts()
        return dataclasses.replace(peak, regions={r: max(f, regions.get(r, 0.0)) for r, f in peak.regions.items()})

    def contacts(self) -> ContactSummary:
        """Robot–scene contact forces of the last step: the person's from the tissue springs, per region and
        by group, the furniture's from MuJoCo's contacts (world-frame vector sums)."""
        m, d, i = self.model, self.data, self.idx
        if not self.tissue.touches and d.ncon == 0:  # nothing touches: the same empty summary every time
            return self._untouched
        sums = {g: np.zeros(3) for g in ("head", "torso", "arms", "table", "other")}
        best, best_pair, count, self_n = 0.0, ("", ""), 0, 0.0
        for t in self.tissue.touches:
            sums[REGION_GROUP[t.region]] += t.force
            mag = float(np.linalg.norm(t.force))
            count += 1
            if mag > best:
                best, best_pair = mag, (m.body(t.robot_body).name, m.body(t.person_body).name)
        f6 = np.zeros(6)
        for c in range(d.ncon):
            con = d.contact[c]
            b1, b2 = int(m.geom_bodyid[con.geom1]), int(m.geom_bodyid[con.geom2])
            r1, r2 = b1 in i.robot_bodies, b2 in i.robot_bodies
            if not (r1 or r2):
                continue  # scene-scene
            mujoco.mj_contactForce(m, d, c, f6)
            if r1 and r2:  # the arm into itself: a collision a real arm has too, not the person's
                self_n = max(self_n, float(np.linalg.norm(f6[:3])))
                continue
            robot, other = (b1, b2) if r1 else (b2, b1)
            fw = con.frame.reshape(3, 3).T @ f6[:3]
            sums[i.body_group.get(other, "other")] += fw
            mag = float(np.linalg.norm(fw))
            count += 1
            if mag > best:
                best, best_pair = mag, (m.body(robot).name, m.body(other).name)
        person = sums["head"] + sums["torso"] + sums["arms"]
        n = {k: float(np.linalg.norm(v)) for k, v in sums.items()}
        return ContactSummary(
            person_n=float(np.linalg.norm(person)),
            regions=self.tissue.region_forces(),
            head_n=n["head"],
            torso_n=n["torso"],
            arms_n=n["arms"],
            table_n=n["table"],
            other_n=n["other"],
            max_n=best,
            max_robot_body=best_pair[0],
            max_scene_body=best_pair[1],
            count=count,
            self_n=self_n,
        )
