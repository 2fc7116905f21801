"""From request message to reply message: one pose or a path, success or an honest failure."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import load_config
from common.geometry import pose_errors, pose_to_se3
from common.messages import FkRequest, IkReply, IkRequest, decode_any
from common.model import RobotModel, build_robot_model
from services.ik.solver import IkSolver, SolverSettings, answer_fk, answer_ik
from tests.support import StepClock

HOME = np.array([-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0])
Q = np.array([-1.2, -1.4, 1.6, -1.7, -1.5, 0.3])


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return build_robot_model(load_config())


@pytest.fixture
def solver(robot: RobotModel) -> IkSolver:
    return IkSolver(robot, SolverSettings(), clock=StepClock())


def _ask(solver: IkSolver, request: IkRequest, seed: np.ndarray = HOME) -> IkReply:
    reply = answer_ik(solver, request, seed=seed, seed_used="explicit", deadline=solver.now() + 2.0)
    assert decode_any(reply.encode()) == reply  # every reply is a valid message
    return reply


def test_single_pose_reply(solver: IkSolver) -> None:
    """A reachable pose: ok, positions whose FK hits the target, one result, the seed echoed."""
    fk = answer_fk(solver, FkRequest(positions=tuple(Q)))
    reply = _ask(solver, IkRequest(position=fk.position, quaternion=fk.quaternion))
    assert reply.ok and reply.positions is not None
    assert reply.seed_used == "explicit"
    assert len(reply.results) == 1 and reply.results[0].positions == reply.positions
    dp, dr = pose_errors(solver.fk(reply.positions), pose_to_se3(fk.position, quaternion=fk.quaternion))
    assert dp <= 1e-4 and dr <= 1e-3
    assert reply.position_error_m == pytest.approx(dp, abs=1e-12)
    assert reply.message.startswith("solved 1 pose(s) in ")
    assert reply.max_joint_step_rad == 0.0 and reply.solve_time_s > 0


def test_fk_reply_matches_rpy_and_quaternion(solver: IkSolver) -> None:
    """The FK reply's rpy and quaternion describe the same pose, for either frame."""
    for frame in ("tool", "flange"):
        fk = answer_fk(solver, FkRequest(positions=tuple(Q), frame=frame))
        a = pose_to_se3(fk.position, rpy=fk.rpy)
        b = pose_to_se3(fk.position, quaternion=fk.quaternion)
        assert np.allclose(a.homogeneous, b.homogeneous)
        assert np.allclose(a.homogeneous, solver.fk(Q, frame).homogeneous)
        assert fk.within_limits and fk.frame == frame
    assert not answer_fk(solver, FkRequest(positions=(0.0, 0.0, 4.0, 0.0, 0.0, 0.0))).within_limits


def test_unreachable_reply_is_ok_false_with_reason(solver: IkSolver) -> None:
    """2 m away: ok false, no positions, the reason in message; never a wrong answer."""
    reply = _ask(solver, IkRequest(position=(2.0, 0.0, 0.3), rpy=(0.0, 0.0, 0.0)))
    assert not reply.ok and reply.positions is None
    assert reply.message.startswith("unreachable: the target is ")
    assert reply.results[0].message == reply.message


def test_path_reply(solver: IkSolver) -> None:
    """A 60-pose path: one reply, a result per pose, the last pose's positions, the largest step located."""
    start = solver.fk(Q)
    rpy = tuple(answer_fk(solver, FkRequest(positions=tuple(Q))).rpy)
    path = [{"position": list(start.translation + [0.0, 0.005 * i, 0.0]), "rpy": rpy} for i in range(60)]
    reply = _ask(solver, IkRequest(path=path), seed=Q)
    assert reply.ok and len(reply.results) == 60
    assert reply.positions == reply.results[-1].positions
    steps = [r.joint_step_rad for r in reply.results]
    assert reply.max_joint_step_rad == max(steps[1:]) and reply.max_joint_step_rad < 0.1
    assert steps[reply.max_joint_step_index] == reply.max_joint_step_rad
    assert reply.iterations == sum(r.iterations for r in reply.results)
    assert reply.message.startswith("solved 60 pose(s)")


def test_path_with_a_failed_pose(solver: IkSolver) -> None:
    """One unreachable pose in a path: ok false overall, that pose named, the others solved."""
    start = solver.fk(Q)
    rpy = tuple(answer_fk(solver, FkRequest(positions=tuple(Q))).rpy)
    path = [{"position": list(start.translation + [0.0, 0.01 * i, 0.0]), "rpy": rpy} for i in range(4)]
    path[1] = {"position": [0.0, 2.0, 0.0], "rpy": rpy}
    reply = _ask(solver, IkRequest(path=path), seed=Q)
    assert not reply.ok and reply.positions is None
    assert [r.ok for r in reply.results] == [True, False, True, True]
    assert reply.message.startswith("1 of 4 poses have no solution; first, pose 1: unreachable")
