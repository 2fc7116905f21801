"""The scene's contents and the agreement of MuJoCo and Pinocchio kinematics."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from common.config import FeedingConfig, load_config
from common.messages import JOINT_NAMES
from common.model import build_robot_model
from common.scene import R_FLANGE_TOOL, build_model, index_scene


@pytest.fixture(scope="module")
def cfg() -> FeedingConfig:
    return load_config()


@pytest.fixture(scope="module")
def model(cfg: FeedingConfig) -> mujoco.MjModel:
    return build_model(cfg)


def test_scene_has_the_paper_objects(model: mujoco.MjModel, cfg: FeedingConfig) -> None:
    """Arm, spoon, table, plate, chair, torso, head and arms are all in the model, sized as configured."""
    bodies = ("base", "wrist_3_link", "spoon", "table", "plate", "chair", "torso", "head", "hand", "hand_left")
    for body in (*bodies, "upper_arm_left", "upper_arm_right", "forearm_left", "forearm_right"):
        assert model.body(body).id > 0, body
    assert [model.joint(i).name for i in range(6)] == list(JOINT_NAMES)
    head = model.geom("head")
    assert head.size[0] == pytest.approx(0.15)
    assert model.geom("torso").size[:3] == pytest.approx([0.08, 0.15, 0.19])
    assert model.opt.timestep == pytest.approx(cfg.sim.timestep)
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    head_pos = d.xpos[model.body("head").id]
    assert np.hypot(head_pos[0], head_pos[1]) == pytest.approx(cfg.scene.person.distance)


def test_initial_scene_has_no_contacts(model: mujoco.MjModel, cfg: FeedingConfig) -> None:
    """At the folded home pose nothing touches anything (no robot–scene or scene–scene contact)."""
    idx = index_scene(model)
    d = mujoco.MjData(model)
    d.qpos[idx.arm_qpos] = cfg.sim.initial_positions
    mujoco.mj_forward(model, d)
    pairs = [(model.geom(d.contact[i].geom1).name, model.geom(d.contact[i].geom2).name) for i in range(d.ncon)]
    assert pairs == []


def test_neck_is_driven_and_compliant(model: mujoco.MjModel, cfg: FeedingConfig) -> None:
    """A force on the head moves it back by about force / neck stiffness."""
    idx = index_scene(model)
    d = mujoco.MjData(model)
    d.qpos[idx.arm_qpos] = cfg.sim.initial_positions
    d.ctrl[idx.arm_actuators] = cfg.sim.initial_positions
    head = idx.head_body
    for _ in range(1500):  # 3 s to settle
        d.xfrc_applied[head, :3] = [10.0, 0.0, 0.0]  # 10 N pushing the face back (+x)
        mujoco.mj_step(model, d)
    x = d.qpos[model.joint("neck_x").qposadr[0]]
    assert x == pytest.approx(10.0 / cfg.scene.neck.stiffness, rel=0.05)


def test_tool_frame_convention() -> None:
    """Tool x runs along the spoon (flange z) and tool z is the bowl normal; a proper rotation."""
    assert R_FLANGE_TOOL[:, 0] == pytest.approx([0, 0, 1])
    assert np.linalg.det(R_FLANGE_TOOL) == pytest.approx(1.0)


def test_fk_agreement_mujoco_pinocchio(model: mujoco.MjModel, cfg: FeedingConfig) -> None:
    """Tool and flange poses agree to 1e-9 m and 1e-9 rad over 1000 random in-limit configurations."""
    idx = index_scene(model)
    d = mujoco.MjData(model)
    robot = build_robot_model(cfg)
    pdata = robot.new_data()
    rng = np.random.default_rng(20261213)
    worst_p = worst_r = 0.0
    for _ in range(1000):
        q = rng.uniform(robot.lower, robot.upper)
        d.qpos[idx.arm_qpos] = q
        mujoco.mj_kinematics(model, d)
        for frame, site in ((robot.tool_frame, idx.tool_site), (robot.flange_frame, idx.flange_site)):
            pose = robot.frame_pose(pdata, q, frame)
            worst_p = max(worst_p, float(np.linalg.norm(pose.translation - d.site_xpos[site])))
            rot = d.site_xmat[site].reshape(3, 3)
            worst_r = max(worst_r, float(np.linalg.norm(pin.log3(pose.rotation.T @ rot))))
    assert worst_p < 1e-9
    assert worst_r < 1e-9


def test_dynamics_agreement(model: mujoco.MjModel, cfg: FeedingConfig) -> None:
    """Mass matrix and gravity torques agree, so the spoon's inertia is in both models."""
    idx = index_scene(model)
    d = mujoco.MjData(model)
    robot = build_robot_model(cfg)
    pdata = robot.new_data()
    q = np.array([3.0, -1.2, 1.5, -1.9, -1.57, 0.3])
    d.qpos[idx.arm_qpos] = q
    mujoco.mj_forward(model, d)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, full)
    assert pin.crba(robot.model, pdata, q) == pytest.approx(full[:6, :6], abs=1e-9)
    g = pin.computeGeneralizedGravity(robot.model, pdata, q)
    assert g == pytest.approx(d.qfrc_bias[:6], abs=1e-9)
