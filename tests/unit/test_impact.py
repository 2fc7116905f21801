"""The body-model speed limits: reflected mass from the operational-space inertia, v_pfl, the SSM term, geometry."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from common.body import PAPER_FORCE_LIMIT_N, REGIONS, max_speed
from common.config import FeedingConfig, load_config
from common.errors import ConfigError
from common.impact import ImpactModel, impact_model, load_speed_limits
from common.model import RobotModel, build_robot_model
from common.scene import build_model

AT_MOUTH = np.array([-3.7073, -1.8555, 2.4236, -0.568, -5.2781, 1.5708])  # [demo] at_mouth: tip at (0.55, 0, 0.26)
ABOVE_PLATE = np.array([-2.034, -0.978, 2.114, -1.136, -3.605, 1.571])  # ik.seeds.plate: tip 7 cm over the plate top


@pytest.fixture(scope="module")
def feeding() -> FeedingConfig:
    return load_config()


@pytest.fixture(scope="module")
def robot(feeding: FeedingConfig) -> RobotModel:
    return build_robot_model(feeding)


@pytest.fixture(scope="module")
def impact(feeding: FeedingConfig, robot: RobotModel) -> ImpactModel:
    return impact_model(feeding, robot, load_speed_limits(feeding.source))


def test_reflected_mass_at_the_mouth_pose_matches_the_field_notes(impact: ImpactModel) -> None:
    """m_R at the spoon tip at the mouth pose: 6.8 kg along +x, 0.75 kg along y, 1.1 kg along z (field notes)."""
    masses = [impact.reflected_mass(AT_MOUTH, 0, u) for u in np.eye(3)]
    assert masses == pytest.approx([6.82, 0.75, 1.07], abs=0.02)


def test_reflected_mass_is_the_operational_space_inertia_with_armature(robot: RobotModel, impact: ImpactModel) -> None:
    """1/(uᵀJM⁻¹Jᵀu) from MuJoCo's own inertia (armature included) and Jacobian agrees with the Pinocchio figure."""
    feeding = load_config()
    m = build_model(feeding)
    d = mujoco.MjData(m)
    arm = [m.joint(n).id for n in ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")]
    arm += [m.joint(n).id for n in ("wrist_1_joint", "wrist_2_joint", "wrist_3_joint")]
    dofs = [m.jnt_dofadr[j] for j in arm]
    d.qpos[[m.jnt_qposadr[j] for j in arm]] = AT_MOUTH
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)  # MuJoCo 4 (field notes)
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, m.site("tool").id)
    mass = full[np.ix_(dofs, dofs)]
    jac = jacp[:, dofs]
    assert np.allclose(np.diag(mass) - np.diag(pin.crba(robot.model, robot.new_data(), AT_MOUTH)), 0.0, atol=1e-6)
    u = np.array([1.0, 0.0, 0.0])
    m_r = 1.0 / (u @ jac @ np.linalg.solve(mass, jac.T @ u))
    assert impact.reflected_mass(AT_MOUTH, 0, u) == pytest.approx(m_r, rel=1e-3)


def test_power_and_force_limit_is_the_body_relation(impact: ImpactModel) -> None:
    """v_pfl of every pair is common.body.max_speed at 25 N with that pair's region and m_R."""
    ev = impact.evaluate(AT_MOUTH)
    for i in range(len(impact.probes)):
        for j in range(len(impact.parts)):
            r = REGIONS[str(ev.regions[i, j])]
            want = max_speed(
                PAPER_FORCE_LIMIT_N, m_human=r.effective_mass, m_robot=ev.robot_mass[i, j], stiffness=r.stiffness
            )
            assert ev.v_pfl[i, j] == pytest.approx(want)
    assert ev.regions[0, 0] == "face"  # the spoon tip at the mouth meets the face, not the forehead


def test_separation_gives_room_but_never_less_than_the_contact_limit(impact: ImpactModel) -> None:
    """v_allowed = v_pfl up to C + v_pfl·(T_l + T_r), then grows linearly: the arm can slow to v_pfl in time."""
    c = impact.cfg
    v_pfl = 0.056
    knee = c.margin + v_pfl * (c.tracker_latency_s + c.reaction_s)
    assert impact.allowed_speed(0.0, v_pfl) == pytest.approx(v_pfl)
    assert impact.allowed_speed(knee, v_pfl) == pytest.approx(v_pfl)
    far = knee + 0.1
    v = float(impact.allowed_speed(far, v_pfl))
    assert v > v_pfl
    # At speed v the arm covers v·(T_l + T_r), then (v − v_pfl)·T_s while it slows: that plus C is the separation.
    assert v * (c.tracker_latency_s + c.reaction_s) + (v - v_pfl) * c.stop_time_s + c.margin == pytest.approx(far)


def test_geometry_follows_the_scene_and_the_perceived_head(feeding: FeedingConfig, impact: ImpactModel) -> None:
    """The person's parts sit where the sim's scene puts them; a head moved closer shrinks the tip's separation."""
    m = build_model(feeding)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for limb in impact.person.limbs:
        g = m.geom(limb.part).id
        assert np.allclose((limb.a + limb.b) / 2, d.geom_xpos[g], atol=1e-9), limb.part
        assert limb.radius == pytest.approx(m.geom_size[g][0])
    assert impact.person.neck_radius == pytest.approx(m.geom_size[m.geom("neck").id][0])
    assert np.allclose(impact.person.head_center, d.xpos[m.body("head").id])
    assert np.allclose((impact.person.torso_lo + impact.person.torso_hi) / 2, d.geom_xpos[m.geom("torso").id])
    rest = impact.evaluate(AT_MOUTH)
    closer = impact.evaluate(AT_MOUTH, head_center=impact.person.head_center + np.array([-0.01, 0.0, 0.0]))
    assert closer.separation[0, 0] == pytest.approx(rest.separation[0, 0] - 0.0096, abs=5e-4)
    away = impact.evaluate(AT_MOUTH, head_center=impact.person.head_center + np.array([0.1, 0.0, 0.0]))
    assert away.allowed[0, 0] > 2 * rest.allowed[0, 0]  # 10 cm more room: speed and separation allow more


def test_approach_speed_is_positive_towards_the_part(impact: ImpactModel) -> None:
    """Joint rates moving the tip towards the face read as a positive approach speed to the head, away as negative."""
    ev = impact.evaluate(AT_MOUTH)
    jac = ev.jacobians[0]
    qd = np.linalg.lstsq(jac, np.array([0.05, 0.0, 0.0]), rcond=None)[0]  # 5 cm/s of the tip along +x
    assert ev.approach(qd)[0, 0] > 0.04 and ev.approach(-qd)[0, 0] < -0.04
    worst = impact.worst(ev, ev.approach(qd))
    assert (worst.probe, worst.part, worst.region) == ("spoon_tip", "head", "face")


def test_config_errors_name_the_key(tmp_path: Path) -> None:
    """A negative latency in [speed_limits] is refused, naming the key."""
    feeding = load_config()
    text = Path(feeding.source).read_text(encoding="utf-8")
    text = text.replace("tracker_latency_s = 0.1 ", "tracker_latency_s = -1 ")
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match="speed_limits.tracker_latency_s must be >= 0"):
        load_speed_limits(path)
    assert dataclasses.is_dataclass(load_speed_limits(feeding.source))


def test_the_plate_is_a_hand_met_whichever_way_the_arm_moves(feeding: FeedingConfig, impact: ImpactModel) -> None:
    """Over the plate a hand can be unseen: its cylinder counts the point's whole speed, at the largest reflected
    mass of any direction, so v_pfl there is at most the hand's 25 N speed and at least its m_R = inf bound."""
    assert impact.parts[-1] == "plate_reach"
    ev = impact.evaluate(ABOVE_PLATE)  # the spoon tip 7 cm over the plate's top
    hand = REGIONS["hand"]
    floor = max_speed(PAPER_FORCE_LIMIT_N, m_human=hand.effective_mass, m_robot=np.inf, stiffness=hand.stiffness)
    tip = 0
    assert ev.separation[tip, -1] < 0 and ev.region(tip, len(impact.parts) - 1) == "hand"
    assert floor <= ev.v_pfl[tip, -1] and ev.allowed[tip, -1] == ev.v_pfl[tip, -1]
    # Its m_R is the largest of any direction: no axis of the tip reflects more.
    assert ev.robot_mass[tip, -1] >= max(impact.reflected_mass(ABOVE_PLATE, tip, u) for u in np.eye(3)) - 1e-9
    # The whole speed counts, not the part towards the plate: a sideways motion is as fast towards the hand.
    qd = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    whole = float(np.linalg.norm(ev.jacobians[tip] @ qd))
    assert ev.approach(qd)[tip, -1] == pytest.approx(whole)
    # The monitor's model (no reach zone) and a config without one have one part fewer.
    without = impact_model(feeding, impact.robot, impact.cfg, unseen_hands=False)
    assert without.parts == impact.parts[:-1]
    assert without.evaluate(ABOVE_PLATE).separation.shape[1] == len(impact.parts) - 1


def test_the_plate_reach_is_a_cylinder_from_the_plate_top(impact: ImpactModel) -> None:
    """Separation to the plate's cylinder: 0 inside, the vertical gap above it, the radial gap beside it."""
    zone = impact.reach
    assert zone is not None
    cx, cy = zone.center
    points = np.array([[cx, cy, zone.z_lo + 0.05], [cx, cy, zone.z_hi + 0.1], [cx + zone.radius + 0.2, cy, zone.z_lo]])
    dist, unit = zone.separation(points)
    assert dist == pytest.approx([0.0, 0.1, 0.2])
    assert np.allclose(unit[1], [0, 0, -1]) and np.allclose(unit[2], [-1, 0, 0]) and np.allclose(unit[0], 0.0)
