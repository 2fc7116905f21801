"""The first true contact of a trial, read from the sim's truth: where, which region, who was moving how fast.

Judging only (the monitor and the planner never see it). At the first physics step whose
tissue spring pushes more than ``onset`` N on the person, the robot's deepest point in the
person and the push's direction give:

- ``robot_speed``: the speed of the robot's own point towards the person along that direction
  (MuJoCo's point Jacobian of the robot body times the joint velocities: the arm's, and the
  spoon's slide in the holder), m/s;
- ``person_speed``: the person's point's speed towards the robot, m/s.

:func:`pfl_at` then gives the robot's reflected mass along the push at the probe point of
common/impact.py nearest the contact (the planner's and the monitor's own rigid-arm model) and
the power-and-force-limited speed for 25 N it implies for the region touched.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

from common.config import load_config, with_rigid_spoon
from common.impact import ImpactModel, impact_model, load_speed_limits
from common.model import build_robot_model
from services.sim.physics import SimWorld
from tests.scenarios.targets import pfl_speed

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FirstContact:
    """The first true contact of a trial (sim truth)."""

    t: float  # s of sim time
    region: str  # the common.body region pushed hardest at that step
    robot_body: str  # the robot body that touched
    point: tuple[float, float, float]  # m, the robot's deepest point
    normal: tuple[float, float, float]  # unit, the push on the person (from the robot into the person)
    robot_speed: float  # m/s of the robot's point along ``normal`` (positive: into the person)
    person_speed: float  # m/s of the person's point against ``normal`` (positive: into the robot)
    q: tuple[float, ...]  # rad, the arm's joints


def first_contact(world: SimWorld, onset: float, *, moved: dict[int, Array] | None = None) -> FirstContact | None:
    """The contact of the world's last step if its largest tissue push exceeds ``onset`` N, else None.

    ``moved``: the velocity, m/s (3,), of person bodies the scene moves outside the joint velocities (the
    raised hand hangs from a mocap anchor, which MuJoCo's Jacobians do not see), by body id."""
    touches = [t for t in world.tissue.touches if float(np.linalg.norm(t.force)) > onset]
    if not touches:
        return None
    touch = max(touches, key=lambda t: float(np.linalg.norm(t.force)))
    m, d = world.model, world.data
    n = touch.force / float(np.linalg.norm(touch.force))
    fromto, best, p_robot, p_person = np.zeros(6), math.inf, d.xpos[touch.robot_body].copy(), d.xpos[touch.person_body]
    for g in world.tissue.robot:
        if int(m.geom_bodyid[g]) != touch.robot_body:
            continue
        for h in world.tissue.person:
            if int(m.geom_bodyid[h]) != touch.person_body:
                continue
            dist = mujoco.mj_geomDistance(m, d, int(g), int(h), 0.05, fromto)
            if dist < best:
                best, p_robot, p_person = dist, fromto[:3].copy(), fromto[3:].copy()
    jac = np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jac, None, p_robot, touch.robot_body)
    v_robot = jac @ d.qvel
    if moved is not None and touch.person_body in moved:
        v_person = moved[touch.person_body]
    else:
        mujoco.mj_jac(m, d, jac, None, p_person, touch.person_body)
        v_person = jac @ d.qvel
    return FirstContact(
        t=world.time,
        region=touch.region,
        robot_body=m.body(touch.robot_body).name,
        point=tuple(float(x) for x in p_robot),  # type: ignore[arg-type]
        normal=tuple(float(x) for x in n),  # type: ignore[arg-type]
        robot_speed=float(v_robot @ n),
        person_speed=float(-v_person @ n),
        q=tuple(float(x) for x in world.q()),
    )


@functools.cache
def _impact(rigid: bool) -> ImpactModel:
    cfg = load_config()
    cfg = with_rigid_spoon(cfg) if rigid else cfg
    return impact_model(cfg, build_robot_model(cfg), load_speed_limits(cfg.source))


def pfl_at(contact: FirstContact, *, rigid: bool) -> tuple[float, float]:
    """The reflected mass, kg, along the contact's push at the nearest probe point, and v_pfl, m/s, for 25 N.

    The arm as the planner and the monitor model it (common/impact.py: rigid, the spoon its payload),
    with either holder: behind the force-limited holder the spoon's own sliding mass is far lighter,
    so this is the conservative speed."""
    model = _impact(rigid)
    q = np.array(contact.q)
    points = model.evaluate(q).points
    probe = int(np.argmin(np.linalg.norm(points - np.array(contact.point), axis=1)))
    m_r = model.reflected_mass(q, probe, np.array(contact.normal))
    return m_r, pfl_speed(contact.region, m_r)
