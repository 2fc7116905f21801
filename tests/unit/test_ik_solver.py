"""The LM solver on the shared model: right, within limits, near the seed, honest about failure."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
import ur_analytic_ik

from common.config import load_config
from common.geometry import pose_errors, pose_to_se3, se3_to_quaternion, se3_to_rpy
from common.model import RobotModel, build_robot_model
from services.ik.solver import IkSolver, SolverSettings, into_limits, nearest_equivalent
from tests.support import StepClock

HOME = np.array([-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0])
TOL_P, TOL_R = 1e-4, 1e-3


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return build_robot_model(load_config())


@pytest.fixture
def solver(robot: RobotModel) -> IkSolver:
    return IkSolver(robot, SolverSettings(), clock=StepClock())


def _random_configs(robot: RobotModel, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, size=(n, 6))


def _check_solution(robot: RobotModel, q: np.ndarray, target: pin.SE3, frame: int | None = None) -> None:
    """FK by the model itself, not by the solver, is within tolerance; q is inside the limits."""
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper), q
    dp, dr = pose_errors(robot.frame_pose(robot.new_data(), q, frame), target)
    assert dp <= TOL_P and dr <= TOL_R, (dp, dr)


def test_1000_random_reachable_poses(robot: RobotModel, solver: IkSolver) -> None:
    """FK of 1000 random in-limit configurations: >= 99.5 % solved from home, every solution within tolerance."""
    solved = 0
    for q in _random_configs(robot, 1000, seed=1):
        target = solver.fk(q)
        sol = solver.solve(target, seed=HOME, deadline=solver.now() + 2.0)
        if sol.ok:
            assert sol.q is not None
            _check_solution(robot, sol.q, target)
            assert sol.position_error <= TOL_P and sol.orientation_error <= TOL_R
            solved += 1
        else:
            assert sol.q is None and sol.message
    assert solved >= 995, f"{solved} of 1000 solved"


def test_flange_frame_from_quaternions(robot: RobotModel, solver: IkSolver) -> None:
    """Flange-frame targets given as quaternions are solved as well as tool-frame rpy ones."""
    for q in _random_configs(robot, 100, seed=2):
        pose = solver.fk(q, "flange")
        target = pose_to_se3(pose.translation, quaternion=se3_to_quaternion(pose))
        sol = solver.solve(target, seed=HOME, frame="flange", deadline=solver.now() + 2.0)
        assert sol.ok and sol.q is not None
        _check_solution(robot, sol.q, target, robot.flange_frame)


def test_rpy_and_quaternion_give_the_same_pose() -> None:
    """rpy (ROS R = Rz·Ry·Rx) and the matching quaternion describe one rotation; rpy 0 is identity."""
    rpy = (0.3, -0.4, 1.2)
    a = pose_to_se3((0.1, 0.2, 0.3), rpy=rpy)
    b = pose_to_se3((0.1, 0.2, 0.3), quaternion=se3_to_quaternion(a))
    assert np.allclose(a.rotation, b.rotation) and np.allclose(se3_to_rpy(a), rpy)
    expected = pin.utils.rotate("z", 1.2) @ pin.utils.rotate("y", -0.4) @ pin.utils.rotate("x", 0.3)
    assert np.allclose(a.rotation, expected)
    assert np.allclose(pose_to_se3((0, 0, 0), rpy=(0, 0, 0)).rotation, np.eye(3))
    unnormalised = pose_to_se3((0, 0, 0), quaternion=(2.0, 0.0, 0.0, 0.0))
    assert np.allclose(unnormalised.rotation, np.eye(3))


def test_near_seed_gives_the_nearby_solution(robot: RobotModel, solver: IkSolver) -> None:
    """Seeded 0.05 rad from a configuration, the solver returns it (same branch), mostly at once.

    Near a singularity a pose within 0.1 mm / 1 mrad allows joints a few centiradians off, hence 0.1 rad.
    "At once" is Newton from the seed itself; where its steps are too large (near a singularity) the
    nearest analytic branch (2 attempts), and where the DH arm's branches and the model's part, the
    search from the seed after both analytic starts (4).
    """
    rng = np.random.default_rng(3)
    attempts = []
    for q in _random_configs(robot, 200, seed=3):
        seed = np.clip(q + rng.normal(0.0, 0.05, 6), robot.lower, robot.upper)
        sol = solver.solve(solver.fk(q), seed=seed, deadline=solver.now() + 2.0)
        assert sol.ok and sol.q is not None
        assert np.max(np.abs(sol.q - q)) < 0.1, (q, sol.q)
        attempts.append(sol.attempts)
    assert sum(a == 1 for a in attempts) >= 180 and sum(a <= 2 for a in attempts) >= 194, attempts
    assert max(attempts) <= 4, attempts


def test_wrap_around_picks_the_equivalent_angle_nearest_the_seed(robot: RobotModel, solver: IkSolver) -> None:
    """A ±2π joint is returned as the 2π-equivalent angle nearest the seed, inside the limits."""
    q = np.array([-1.0, -1.2, 1.3, -1.4, -1.5, -0.2])
    seed = q.copy()
    seed[5] = -0.2 + 2 * math.pi - 0.01  # the same wrist_3 angle, one turn up
    seed[0] = -1.0 + 2 * math.pi - 0.02
    sol = solver.solve(solver.fk(q), seed=seed, deadline=solver.now() + 2.0)
    assert sol.ok and sol.q is not None
    assert sol.q[5] == pytest.approx(-0.2 + 2 * math.pi, abs=1e-3)
    assert sol.q[0] == pytest.approx(-1.0 + 2 * math.pi, abs=1e-3)


def test_nearest_equivalent_and_into_limits() -> None:
    """Equivalents stay inside the limits; into_limits wraps where a turn fits and clamps otherwise."""
    lower = np.array([-6.28, -6.28, -3.14, -6.28, -6.28, -6.28])
    upper = -lower
    q = np.array([3.0, -3.0, 3.0, 0.0, 6.0, -6.0])
    ref = np.array([-3.0, 3.0, -3.0, 0.1, -0.5, 0.5])
    out = nearest_equivalent(q, ref, lower, upper)
    assert np.allclose(out, [3.0 - 2 * math.pi, -3.0 + 2 * math.pi, 3.0, 0.0, 6.0 - 2 * math.pi, -6.0 + 2 * math.pi])
    far = nearest_equivalent(np.array([6.0, 0, 0, 0, 0, 0]), np.array([30.0, 0, 0, 0, 0, 0]), lower, upper)
    assert far[0] == 6.0  # 6 + 2π would be nearer but is outside the range
    inside = into_limits(np.array([7.0, -7.0, 3.5, 0.0, 0.0, -12.9]), lower, upper)
    assert np.allclose(
        inside, [7.0 - 2 * math.pi, -7.0 + 2 * math.pi, 3.5 - 2 * math.pi, 0.0, 0.0, -12.9 + 4 * math.pi]
    )
    narrow = into_limits(np.array([0.0, 0, 0, 0, 0, 2.0]), np.full(6, -1.0), np.full(6, 1.0))
    assert narrow[5] == 1.0  # 2 - 2π is below the range too: clamped


def test_unreachable_pose_fails_at_once_with_a_reason(solver: IkSolver) -> None:
    """A target 2 m away is refused without an attempt, ok false, no positions, the reason given."""
    sol = solver.solve(pose_to_se3((2.0, 0.0, 0.3), rpy=(0, 0, 0)), seed=HOME, deadline=solver.now() + 2.0)
    assert not sol.ok and sol.q is None and sol.attempts == 0
    assert sol.message.startswith("unreachable: the target is 2.0")
    assert "beyond the arm's reach of 1.502 m for the tool frame" in sol.message


def test_failure_inside_the_reach_bound_stops_at_the_deadline(robot: RobotModel) -> None:
    """A pose past the true workspace but inside the coarse bound fails when the deadline passes."""
    clock = StepClock(dt=1e-3)
    solver = IkSolver(robot, SolverSettings(), clock=clock)
    target = pose_to_se3((1.3, 0.0, 0.163), rpy=(0, 0, 0))
    start = clock.t
    sol = solver.solve(target, seed=HOME, deadline=start + 0.05)
    assert not sol.ok and sol.q is None
    assert 1 <= sol.attempts <= 51  # the numerical attempts the deadline allows, after Newton from the seed
    assert sol.message.startswith(f"no solution within 0.1 mm / 1 mrad after {sol.attempts} attempts")
    assert sol.position_error > 0.1


def test_max_attempts_caps_a_frozen_clock(robot: RobotModel) -> None:
    """With a clock that never advances, max_attempts still ends the search."""
    solver = IkSolver(robot, SolverSettings(max_attempts=7), clock=lambda: 0.0)
    sol = solver.solve(pose_to_se3((1.3, 0.0, 0.163), rpy=(0, 0, 0)), seed=HOME, deadline=1.0)
    assert not sol.ok and sol.attempts == 7


def test_first_attempt_always_runs(robot: RobotModel) -> None:
    """A deadline already past still gets one attempt from the seed."""
    solver = IkSolver(robot, SolverSettings(), clock=StepClock())
    q = HOME + 0.1
    sol = solver.solve(solver.fk(q), seed=HOME, deadline=-1.0)
    assert sol.ok and sol.attempts == 1


def test_restarts_are_reproducible(robot: RobotModel) -> None:
    """Two solvers with the same rng_seed give the same answers for the same queries."""
    a = IkSolver(robot, SolverSettings(rng_seed=4), clock=StepClock())
    b = IkSolver(robot, SolverSettings(rng_seed=4), clock=StepClock())
    for q in _random_configs(robot, 30, seed=5):
        sa = a.solve(a.fk(q), seed=HOME, deadline=a.now() + 2.0)
        sb = b.solve(b.fk(q), seed=HOME, deadline=b.now() + 2.0)
        assert sa.ok == sb.ok and np.array_equal(sa.q, sb.q)


def _line(solver: IkSolver, start: np.ndarray, delta: np.ndarray, n: int) -> list[pin.SE3]:
    """n poses from the tool pose at ``start`` moving by ``delta`` (m) per pose, orientation fixed."""
    pose = solver.fk(start)
    return [pin.SE3(pose.rotation, pose.translation + i * delta) for i in range(n)]


def test_path_of_60_poses_is_continuous(robot: RobotModel, solver: IkSolver) -> None:
    """A 60-pose, 1 cm-step straight line is solved pose by pose with small joint steps."""
    start = np.array([-2.034, -0.978, 2.114, -1.136, -3.605, 1.571])  # the plate seed
    targets = _line(solver, start, np.array([0.004, -0.007, 0.002]), 60)
    path = solver.solve_path(targets, seed=start, deadline=solver.now() + 2.0)
    assert path.ok and len(path.poses) == 60
    for sol, target in zip(path.poses, targets, strict=True):
        assert sol.q is not None
        _check_solution(robot, sol.q, target)
    assert path.steps[0] < 1e-3  # the first pose is the seed's own pose
    assert 0 < path.max_step < 0.1
    assert path.max_step == pytest.approx(max(path.steps[1:]))
    assert path.steps[path.max_step_index] == path.max_step


def test_path_reports_a_failed_pose_and_goes_on(robot: RobotModel, solver: IkSolver) -> None:
    """An unreachable pose in a path fails alone; the next pose is seeded by the last solution."""
    start = HOME.copy()
    targets = _line(solver, start, np.array([0.0, 0.01, 0.0]), 5)
    targets[2] = pose_to_se3((2.0, 0.0, 0.0), rpy=(0, 0, 0))
    path = solver.solve_path(targets, seed=start, deadline=solver.now() + 2.0)
    assert [p.ok for p in path.poses] == [True, True, False, True, True]
    assert not path.ok
    assert path.steps[2] == 0.0
    assert path.steps[3] < 0.1  # seeded by pose 1's solution, 2 cm away


def test_a_jump_in_the_path_is_reported(robot: RobotModel, solver: IkSolver) -> None:
    """Two consecutive poses on different branches give a large max step at the second one."""
    a = np.array([-1.0, -1.2, 1.3, -1.4, -1.5, -0.2])
    targets = [solver.fk(a), solver.fk(a), pin.SE3(solver.fk(a).rotation, solver.fk(a).translation)]
    path = solver.solve_path(targets, seed=a, deadline=solver.now() + 2.0)
    assert path.max_step < 1e-3
    # Same position, wrist turned by 2 rad about the spoon: wrist_3 must move about 2 rad.
    turned = solver.fk(a) * pin.SE3(pin.utils.rotate("x", 2.0), np.zeros(3))
    path = solver.solve_path([solver.fk(a), turned], seed=a, deadline=solver.now() + 2.0)
    assert path.ok and path.max_step_index == 1 and path.max_step > 1.9


def test_solutions_agree_with_the_analytic_ur5e_ik(robot: RobotModel, solver: IkSolver) -> None:
    """Away from singularities, ur-analytic-ik's solution set holds a configuration within 0.03 rad of ours.

    ur-analytic-ik uses UR's DH parameters, which differ from the Menagerie model by about 1 mm at the
    flange; near a singularity that small difference moves the joints a lot, so only solutions whose
    flange Jacobian has a smallest singular value >= 0.05 are compared (about two thirds of them).
    """
    data = robot.new_data()
    compared = 0
    for q in _random_configs(robot, 300, seed=6):
        sol = solver.solve(solver.fk(q), seed=HOME, deadline=solver.now() + 2.0)
        assert sol.ok and sol.q is not None
        jac = pin.computeFrameJacobian(robot.model, data, sol.q, robot.flange_frame, pin.LOCAL_WORLD_ALIGNED)
        if np.linalg.svd(jac, compute_uv=False)[-1] < 0.05:
            continue
        compared += 1
        flange = np.ascontiguousarray(solver.fk(q, "flange").homogeneous)
        analytic = ur_analytic_ik.ur5e.inverse_kinematics(flange)
        assert analytic, "the analytic solver found no solution for a well-conditioned pose"
        gaps = [np.max(np.abs((sol.q - a + math.pi) % (2 * math.pi) - math.pi)) for a in analytic]
        assert min(gaps) < 0.03, (sol.q, analytic)
        # and the two models' flange poses differ by the DH difference only
        dh = ur_analytic_ik.ur5e.forward_kinematics(*sol.q)
        assert np.linalg.norm(dh[:3, 3] - solver.fk(sol.q, "flange").translation) < 2e-3
    assert compared >= 150


def test_reach_bounds_the_workspace(robot: RobotModel, solver: IkSolver) -> None:
    """No random configuration puts the tool beyond the reach bound the fast failure uses."""
    origin = np.array(robot.model.jointPlacements[1].translation)
    for q in _random_configs(robot, 2000, seed=7):
        assert np.linalg.norm(solver.fk(q).translation - origin) <= solver.reach("tool")
        assert np.linalg.norm(solver.fk(q, "flange").translation - origin) <= solver.reach("flange")


def test_settings_are_checked() -> None:
    """Out-of-range solver settings are refused with the key named."""
    from common.errors import ConfigError

    with pytest.raises(ConfigError, match="ik.solver.position_tolerance must be positive"):
        SolverSettings(position_tolerance=0.0)
    with pytest.raises(ConfigError, match=r"ik.solver.stall_ratio must be in \(0, 1\]"):
        SolverSettings(stall_ratio=1.5)
