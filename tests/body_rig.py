"""A probe rig for the sim's body model (tests/unit/test_body_model.py, bench/body.py).

A probe sphere on a slide along a region's inward normal touches the person through the same
tissue springs the robot does (services.sim.tissue.TissueContacts), stepped as the sim steps.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from common.body import REGIONS, reduced_mass
from common.config import FeedingConfig
from common.scene import HAND_RADIUS, build_spec, index_scene
from services.sim.tissue import TissueContacts

PROBE_RADIUS = 0.01  # m


def surface(cfg: FeedingConfig, region: str) -> tuple[np.ndarray, np.ndarray]:
    """A point on the region's surface at rest and its outward normal (m, world)."""
    s, p = cfg.scene, cfg.scene.person
    head = np.array(s.head_center)
    if region == "face":
        n = np.array([-1.0, 0.0, -0.3])
        n /= np.linalg.norm(n)
        return head + p.head_radius * n, n
    if region == "skull":
        return head + np.array([0.0, 0.0, p.head_radius]), np.array([0.0, 0.0, 1.0])
    if region == "neck":
        z = head[2] - p.head_radius - p.neck_gap / 2
        return np.array([head[0], 0.05, z]), np.array([0.0, 1.0, 0.0])
    if region == "chest":
        tc = np.array(s.torso_center)
        return tc + np.array([-p.torso_size[0] / 2, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    model = build_spec(cfg).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = {"upper_arm": "upper_arm_right", "lower_arm": "forearm_right", "hand": "hand_left"}[region]
    c = data.geom_xpos[model.geom(geom).id]
    # The upper arm from the side, outwards; the forearm and the hand from above.
    n = np.array([0.0, np.sign(c[1]), 0.0]) if region == "upper_arm" else np.array([0.0, 0.0, 1.0])
    if region == "hand":  # towards the hand's outer end, clear of the forearm it rests against
        return c + np.array([0.0, 0.06 * np.sign(c[1]), 0.0]) + n * HAND_RADIUS, n
    return c + n * p.arm_radius, n


def rig(cfg: FeedingConfig, region: str, probe_mass: float) -> tuple[mujoco.MjModel, mujoco.MjData, TissueContacts]:
    """The scene plus a probe sphere on a slide along the region's inward normal, 5 mm off the surface."""
    point, n = surface(cfg, region)
    spec = build_spec(cfg)
    spec.option.gravity = [0.0, 0.0, 0.0]
    probe = spec.worldbody.add_body(name="probe", pos=list(point + n * (PROBE_RADIUS + 0.005)))
    probe.add_joint(name="probe", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(-n))
    probe.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[PROBE_RADIUS, 0, 0], mass=probe_mass)
    model = spec.compile()
    idx = index_scene(model)
    probe_geom = np.array([model.geom("probe").id])
    tissue = TissueContacts(model, dataclasses.replace(idx, robot_geoms=probe_geom), damping=0.0)
    return model, mujoco.MjData(model), tissue


def step(model: mujoco.MjModel, data: mujoco.MjData, tissue: TissueContacts, probe_force: float = 0.0) -> float:
    """One physics step as the sim takes it; returns the tissue force on the person, N."""
    mujoco.mj_step1(model, data)
    tissue.look(data, 0.0)
    tissue.apply(model, data)
    data.qfrc_applied[model.joint("probe").dofadr[0]] += probe_force
    mujoco.mj_step2(model, data)
    return float(sum(np.linalg.norm(t.force) for t in tissue.touches))


def push(cfg: FeedingConfig, region: str, *, force: float) -> float:
    """The region's static stiffness, N/m: ``force`` over the penetration the probe settles at."""
    model, data, tissue = rig(cfg, region, probe_mass=1.0)
    dof = model.joint("probe").dofadr[0]
    data.qvel[dof] = 0.02  # ease into contact
    for _ in range(3000):  # 6 s: the region's mount takes up the push and settles
        data.qvel[dof] *= 0.995  # a damped probe, so it settles
        step(model, data, tissue, force)
    regions = [t.region for t in tissue.touches]
    if regions != [region]:
        raise AssertionError(f"the probe for {region} touches {regions}")
    return force / tissue.touches[0].depth


@dataclasses.dataclass(frozen=True, slots=True)
class Impact:
    peak_n: float  # N, the tissue force's peak
    model_n: float  # N, v·sqrt(μ·k) of the ISO model for this probe
    mass: float  # kg, the region's mass read from its momentum gain up to the peak


def impact(cfg: FeedingConfig, region: str, *, speed: float, probe_factor: float = 3.0) -> Impact:
    """A probe of ``probe_factor`` × the region's mass hits it at ``speed`` m/s."""
    r = REGIONS[region]
    probe_mass = probe_factor * r.effective_mass
    model, data, tissue = rig(cfg, region, probe_mass=probe_mass)
    data.qvel[model.joint("probe").dofadr[0]] = speed
    _, n = surface(cfg, region)
    peak = impulse = mass = 0.0
    for _ in range(500):
        f = step(model, data, tissue)
        if tissue.touches:
            if tissue.touches[0].region != region:
                raise AssertionError(f"the probe for {region} touches {tissue.touches[0].region}")
        elif peak > 0.0:
            break  # the probe has bounced off: the impact is over
        impulse += f * model.opt.timestep
        if f > peak:  # rising: the mount has barely moved, so the tissue force alone accelerates the region
            peak = f
            body = tissue.touches[0].person_body
            slide = mujoco.mjtJoint.mjJNT_SLIDE
            dofs = [
                model.jnt_dofadr[j]
                for j in range(model.njnt)
                if model.jnt_bodyid[j] == body and model.jnt_type[j] == slide
            ]
            mass = impulse / float(-data.qvel[dofs] @ n)  # the mount's slides run along x, y, z
    model_n = speed * float(np.sqrt(reduced_mass(r.effective_mass, probe_mass) * r.stiffness))
    return Impact(peak, model_n, mass)
