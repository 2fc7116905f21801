"""The [ik] config and the seeds: loaded and checked, sensible in the scene, chosen in the paper's order."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from common.config import DEFAULT_CONFIG, load_config
from common.errors import ConfigError, ValidationError
from common.geometry import pose_to_se3, se3_to_rpy
from common.messages import IK_SEED_NAMES, JOINT_NAMES, IkRequest, JointState
from common.model import RobotModel, build_robot_model
from common.scene import build_model, index_scene
from services.ik.seeds import IkConfig, choose_seed, load_ik_config
from services.ik.solver import IkSolver, SolverSettings

POSE = {"position": [0.5, 0.0, 0.3], "rpy": [0.0, 0.0, 0.0]}


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return build_robot_model(load_config())


@pytest.fixture(scope="module")
def config() -> IkConfig:
    return load_ik_config(DEFAULT_CONFIG)


def _state(position: list[float]) -> JointState:
    return JointState(stamp_ns=5, seq=1, name=JOINT_NAMES, position=position, velocity=[0.0] * 6, effort=[0.0] * 6)


def test_config_loads_and_checks(config: IkConfig, robot: RobotModel) -> None:
    """The shipped [ik] table loads with the paper's 2 s timeout and the issue's tolerances."""
    config.check(robot.lower, robot.upper)
    assert config.timeout_ms == 2000.0
    assert config.solver.position_tolerance == 1e-4 and config.solver.orientation_tolerance == 1e-3
    assert config.seeds.names() == IK_SEED_NAMES  # the names requests and waypoints may give
    assert config.seeds.home == load_config().sim.initial_positions
    assert config.solver == SolverSettings()  # the unit tests' defaults are the shipped values


def test_config_errors_name_the_key(config: IkConfig, robot: RobotModel, tmp_path: Path) -> None:
    """A bad default seed, a seed outside the limits or an unknown key is refused by name."""
    bad = dataclasses.replace(config, default_seed="lap")
    with pytest.raises(ConfigError, match=r"ik.default_seed 'lap' is not one of the \[ik.seeds\]"):
        bad.check(robot.lower, robot.upper)
    seeds = dataclasses.replace(config.seeds, plate=(0.0, 0.0, 4.0, 0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match=r"ik.seeds.plate = .* is outside the joint limits"):
        dataclasses.replace(config, seeds=seeds).check(robot.lower, robot.upper)
    text = DEFAULT_CONFIG.read_text().replace("max_step = 1.0 ", "max_stepp = 1.0 ")
    path = tmp_path / "feeding.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"ik.solver: unknown key\(s\) \['max_stepp'\]"):
        load_ik_config(path)


def test_named_seeds_put_the_spoon_where_their_names_say(config: IkConfig, robot: RobotModel) -> None:
    """By FK: plate holds the spoon level 6 cm over the plate, mouth level 7 cm before the mouth."""
    cfg = load_config()
    solver = IkSolver(robot, config.solver, clock=time.monotonic)
    plate = solver.fk(config.seeds.plate)
    px, py = cfg.scene.plate.center
    assert np.allclose(plate.translation, [px, py, 0.06], atol=1e-3)
    assert np.allclose(se3_to_rpy(plate), 0.0, atol=2e-3)  # level, pointing along +x
    mouth = solver.fk(config.seeds.mouth)
    head = np.array(cfg.scene.head_center)
    assert np.allclose(mouth.translation, [0.50, 0.0, 0.26], atol=1e-3)
    assert head[0] - cfg.scene.person.head_radius - mouth.translation[0] == pytest.approx(0.07, abs=2e-3)
    assert np.allclose(se3_to_rpy(mouth), 0.0, atol=2e-3)
    # paper §2.3: the plate seed has the shoulder turned positively from the centred mouth seed
    assert config.seeds.plate[0] > config.seeds.mouth[0]


def test_plate_to_mouth_is_one_branch(config: IkConfig, robot: RobotModel) -> None:
    """The level straight line from the plate seed's pose to the mouth seed's, in 1 cm steps, has no jump."""
    solver = IkSolver(robot, config.solver, clock=time.monotonic)
    a = solver.fk(config.seeds.plate).translation
    b = solver.fk(config.seeds.mouth).translation
    n = int(np.linalg.norm(b - a) / 0.01) + 1
    line = [pose_to_se3(a + (b - a) * t, rpy=(0.0, 0.0, 0.0)) for t in np.linspace(0.0, 1.0, n)]
    path = solver.solve_path(line, seed=config.seeds.plate, deadline=time.monotonic() + 2.0)
    assert path.ok and path.max_step < 0.1
    last = path.poses[-1].q
    assert last is not None and np.max(np.abs(last - np.array(config.seeds.mouth))) < 0.01


def test_named_seeds_are_collision_free_in_the_scene(config: IkConfig) -> None:
    """No named seed puts the arm or spoon in contact with the scene or itself."""
    model = build_model(load_config())
    data = mujoco.MjData(model)
    index = index_scene(model)
    for name in config.seeds.names():
        data.qpos[:] = 0.0
        data.qpos[index.arm_qpos] = config.seeds.get(name)
        mujoco.mj_forward(model, data)
        contacts = [
            (model.body(model.geom_bodyid[c.geom1]).name, model.body(model.geom_bodyid[c.geom2]).name)
            for c in data.contact[: data.ncon]
        ]
        assert contacts == [], (name, contacts)


def test_seed_order(config: IkConfig, robot: RobotModel) -> None:
    """Explicit seed, then seed_name, then the latest joint state, then the default, each named."""
    lo, hi = robot.lower, robot.upper
    q = [0.1, -1.0, 1.0, -1.0, -1.0, 0.0]
    seed, used = choose_seed(IkRequest(**POSE, seed=q), latest=_state([0.0] * 6), config=config, lower=lo, upper=hi)
    assert used == "explicit" and np.allclose(seed, q)
    seed, used = choose_seed(
        IkRequest(**POSE, seed_name="mouth"), latest=_state([0.0] * 6), config=config, lower=lo, upper=hi
    )
    assert used == "named:mouth" and np.allclose(seed, config.seeds.mouth)
    seed, used = choose_seed(IkRequest(**POSE), latest=_state(q), config=config, lower=lo, upper=hi)
    assert used == "joint_states" and np.allclose(seed, q)
    seed, used = choose_seed(IkRequest(**POSE), latest=None, config=config, lower=lo, upper=hi)
    assert used == "default:home (no robot/joint_states yet)" and np.allclose(seed, config.seeds.home)


def test_measured_state_outside_the_limits_is_clamped(config: IkConfig, robot: RobotModel) -> None:
    """A joint state a hair past a limit seeds from the limit, not from the wrapped angle."""
    q = [6.2833, -1.0, 1.0, -1.0, -1.0, 0.0]
    seed, _ = choose_seed(IkRequest(**POSE), latest=_state(q), config=config, lower=robot.lower, upper=robot.upper)
    assert seed[0] == robot.upper[0]


def test_bad_seeds_are_refused(config: IkConfig, robot: RobotModel) -> None:
    """An explicit seed outside the limits and an unknown seed name are validation errors."""
    lo, hi = robot.lower, robot.upper
    with pytest.raises(
        ValidationError, match=r"IkRequest.seed\[2\]: expected elbow_joint within \[-3.1415, 3.1415\] rad, got 3.5"
    ):
        choose_seed(IkRequest(**POSE, seed=[0, 0, 3.5, 0, 0, 0]), latest=None, config=config, lower=lo, upper=hi)
    with pytest.raises(ValidationError, match=r"IkRequest.seed_name: expected one of \['home', 'plate', 'mouth'\]"):
        choose_seed(IkRequest(**POSE, seed_name="lap"), latest=None, config=config, lower=lo, upper=hi)
