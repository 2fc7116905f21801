"""The monitor's mirror of the commanded reference (services/safety/reference.py)."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import load_config
from common.messages import JOINT_NAMES, JointTrajectory, TrajectoryPoint
from common.model import build_robot_model
from common.trajectory import Limits, stop_plan
from services.safety.reference import ReferenceTracker

CFG = load_config()
ROBOT = build_robot_model(CFG)
LIMITS = Limits(
    lower=ROBOT.lower, upper=ROBOT.upper, velocity=np.full(6, 1e3), start_tolerance=0.05, samples_per_segment=1
)
Q0 = np.array(CFG.sim.initial_positions)


def _traj(ident: str, q: np.ndarray, duration: float) -> JointTrajectory:
    point = TrajectoryPoint(positions=tuple(q), velocities=(0.0,) * 6, time_from_start=duration)
    return JointTrajectory(id=ident, source="planner", phase="transport", joint_names=JOINT_NAMES, points=(point,))


def test_executing_status_plans_the_trajectory_from_the_state_at_its_stamp() -> None:
    """'executing' at t plans the trajectory of that id from the joint state at t; its goal is the last point."""
    ref = ReferenceTracker(LIMITS, Q0)
    ref.on_joint_state(1.0, Q0, np.zeros(6))
    goal = Q0 + 0.2
    ref.on_trajectory(_traj("a", goal, 2.0))
    ref.on_sim_status(1.0, "executing", "a", "")
    assert np.allclose(ref.goal(), goal) and np.allclose(ref.reference(1.0), Q0)
    assert np.allclose(ref.reference(3.0), goal)


def test_a_reused_id_whose_status_came_first_is_replanned_from_the_new_trajectory() -> None:
    """An id used again (a restarted planner): when the new trajectory arrives after the sim's status,
    the reference follows the new trajectory, not the old one of the same id."""
    ref = ReferenceTracker(LIMITS, Q0)
    ref.on_joint_state(1.0, Q0, np.zeros(6))
    ref.on_trajectory(_traj("cycle-0", Q0 + 0.3, 2.0))  # the first cycle's, long done
    ref.on_sim_status(5.0, "idle", "cycle-0", "")
    ref.on_joint_state(5.0, Q0, np.zeros(6))
    ref.on_sim_status(6.0, "executing", "cycle-0", "")  # the new one's status, before the trajectory
    new_goal = Q0 - 0.1
    ref.on_trajectory(_traj("cycle-0", new_goal, 1.0))
    assert np.allclose(ref.goal(), new_goal)
    assert np.allclose(ref.reference(7.0), new_goal)


def test_a_reused_id_arriving_before_its_status_is_planned_anew() -> None:
    """Normal order with a reused id: the new trajectory, then 'executing' for it, after the old one went idle."""
    ref = ReferenceTracker(LIMITS, Q0)
    ref.on_joint_state(1.0, Q0, np.zeros(6))
    ref.on_trajectory(_traj("cycle-0", Q0 + 0.3, 2.0))
    ref.on_sim_status(1.0, "executing", "cycle-0", "")
    ref.on_sim_status(3.0, "idle", "cycle-0", "")
    ref.on_joint_state(6.0, Q0 + 0.3, np.zeros(6))
    new_goal = Q0 - 0.1
    ref.on_trajectory(_traj("cycle-0", new_goal, 1.0))
    ref.on_sim_status(6.0, "executing", "cycle-0", "")
    assert np.allclose(ref.goal(), new_goal) and np.allclose(ref.reference(7.0), new_goal)


def test_the_mirror_and_the_sims_executor_draw_the_same_path_from_a_nearly_resting_arm() -> None:
    """The sim's true velocity 0.008 rad/s, the mirror's measured 0.006 (noise): both plan a 24 s goto from
    rest, so their references agree (planned from the two velocities as given, they were 0.018 rad apart)."""
    from services.sim.core import Executor

    goal = Q0 + np.array([0.5, -0.4, 0.3, 0.2, 0.3, 0.1])
    traj = _traj("goto", goal, 24.0)
    ex = Executor(LIMITS, Q0)
    assert ex.command(traj, 2.0, Q0, np.full(6, 0.008)).accepted
    ref = ReferenceTracker(LIMITS, Q0)
    ref.on_joint_state(2.0, Q0, np.full(6, 0.006))
    ref.on_trajectory(traj)
    ref.on_sim_status(2.0, "executing", "goto", "")
    for t in (2.0, 5.0, 8.0, 14.0, 26.0):
        assert np.abs(ref.reference(t) - ex.reference(t)[0]).max() < 1e-9


def test_a_repeated_executing_status_does_not_move_the_start() -> None:
    """The trajectory arrives after two 'executing' statuses (the first at the sim's start, the 20 Hz repeat):
    the reference starts at the first one's stamp, not the repeat's."""
    goal = Q0 + 0.2
    early = ReferenceTracker(LIMITS, Q0)  # the trajectory arrives before the repeat: the usual order
    early.on_joint_state(1.0, Q0, np.zeros(6))
    early.on_trajectory(_traj("a", goal, 2.0))
    early.on_sim_status(1.0, "executing", "a", "")
    late = ReferenceTracker(LIMITS, Q0)
    late.on_joint_state(1.0, Q0, np.zeros(6))
    late.on_sim_status(1.0, "executing", "a", "")  # the trajectory is not here yet
    late.on_sim_status(1.018, "executing", "a", "")  # the repeat, still before it
    late.on_trajectory(_traj("a", goal, 2.0))
    for t in (1.3, 1.7, 2.5, 3.0):
        assert np.allclose(late.reference(t), early.reference(t)), t
    also = ReferenceTracker(LIMITS, Q0)  # the repeat finds the trajectory, before anything resolved the wait
    also.on_joint_state(1.0, Q0, np.zeros(6))
    also.on_sim_status(1.0, "executing", "a", "")
    also.pending["a"] = _traj("a", goal, 2.0)  # arrived, not yet handed over (as if on another thread's turn)
    also.on_sim_status(1.018, "executing", "a", "")
    assert np.allclose(also.reference(1.7), early.reference(1.7))


def test_an_awaited_trajectory_is_forgotten_when_the_sim_moves_on() -> None:
    """A trajectory the sim executed and left before the mirror had it: a later run of the same id starts anew."""
    ref = ReferenceTracker(LIMITS, Q0)
    ref.on_joint_state(1.0, Q0, np.zeros(6))
    ref.on_sim_status(1.0, "executing", "a", "")  # never arrives here
    ref.on_sim_status(2.0, "holding", "hold-1", "")
    ref.on_joint_state(9.0, Q0, np.zeros(6))
    ref.on_trajectory(_traj("a", Q0 + 0.2, 2.0))
    ref.on_sim_status(9.0, "executing", "a", "")
    assert np.allclose(ref.reference(9.0), Q0) and np.allclose(ref.reference(11.0), Q0 + 0.2)


def test_a_controlled_stop_is_drawn_from_the_mirrors_reference_at_its_start() -> None:
    """A 'holding' status with stopping_s: the mirror slows from its own reference at the stop's start, as the sim
    does (common.trajectory.stop_plan over that duration); the 20 Hz repeats and a later hold's new name keep it."""
    ref = ReferenceTracker(LIMITS, Q0)
    ref.on_joint_state(1.0, Q0, np.zeros(6))
    ref.on_trajectory(_traj("a", Q0 + 0.5, 2.0))
    ref.on_sim_status(1.0, "executing", "a", "")
    q, v = ref.reference(2.0), ref.velocity(2.0)
    expected = stop_plan(q, v, 8.0)
    ref.on_sim_status(2.0, "holding", "stop:app", "", expected.duration)
    for dt in (0.0, 0.02, expected.duration, 1.0):
        assert np.allclose(ref.reference(2.0 + dt), expected.reference(dt)[0])
    ref.on_sim_status(2.0, "holding", "stop:app", "", expected.duration)  # a repeat
    ref.on_sim_status(2.0, "holding", "planner-hold-1", "", expected.duration)  # renamed by a later hold
    assert np.allclose(ref.reference(2.05), expected.reference(0.05)[0])
    assert np.allclose(ref.reference(3.0), q + v * expected.duration / 2)


def test_a_joint_state_from_before_a_hand_over_is_judged_on_the_motion_it_was_commanded_by() -> None:
    """The sim's status that motion b began at 1.0 s can reach the monitor before the joint states of the steps
    just before it (seen in lockstep: a grid's joint states and status arrive together, their callbacks in either
    order): the state at 0.992 s is judged on a, where the arm was commanded then, not on b's start (8 ms ahead:
    6 N on the tracking estimator at the spoon, a false trip)."""
    ref = ReferenceTracker(LIMITS, Q0)
    ref.on_joint_state(0.0, Q0, np.zeros(6))
    ref.on_trajectory(_traj("a", Q0 + 0.4, 2.0))
    ref.on_sim_status(0.0, "executing", "a", "")
    on_a = ref.reference(0.992).copy()
    handover = (ref.reference(1.0), ref.velocity(1.0))
    b = JointTrajectory(
        id="b",
        source="planner",
        phase="approach",
        joint_names=JOINT_NAMES,
        start_ns=1_000_000_000,
        points=(
            TrajectoryPoint(
                positions=tuple(handover[0]),
                velocities=tuple(handover[1]),
                accelerations=(0.0,) * 6,
                time_from_start=0.0,
            ),
            TrajectoryPoint(
                positions=tuple(Q0 + 0.5), velocities=(0.0,) * 6, accelerations=(0.0,) * 6, time_from_start=2.0
            ),
        ),
    )
    ref.on_trajectory(b)
    ref.on_joint_state(0.988, ref.reference(0.988), ref.velocity(0.988))
    ref.on_sim_status(1.0, "executing", "b", "")  # b's status first, then the joint state at 0.992 s
    assert ref.active_id == "b" and np.allclose(ref.goal(), Q0 + 0.5)
    assert np.allclose(ref.reference(0.992), on_a, atol=1e-12)
    assert np.allclose(ref.reference(1.0), handover[0], atol=1e-9)
    assert not np.allclose(ref.reference(1.5), Q0 + 0.4 * 0.75, atol=1e-3)  # on b from then on


def test_a_hold_the_sim_took_between_two_joint_states_is_where_the_arm_was_then() -> None:
    """The sim holds at once at the step it takes the hold (2 ms steps, joint states every 4 ms): the mirror's hold
    is the joint state before it moved on by its velocity, not the next one, where the arm had gone on (pushed, or
    decelerating), whichever arrives first."""
    v = np.array([0.2, -0.1, 0.15, 0.0, 0.1, 0.0])  # rad/s
    pushed = np.array([0.0, 0.0, 0.0006, 0.0, 0.0, 0.0])  # rad: what the arm went on by after the hold
    for status_first in (True, False):
        ref = ReferenceTracker(LIMITS, Q0)
        ref.on_joint_state(1.000, Q0, v)
        ref.on_joint_state(1.004, Q0 + v * 0.004, v)
        if not status_first:
            ref.on_joint_state(1.008, Q0 + v * 0.006 + pushed, np.zeros(6))
        ref.on_sim_status(1.006, "holding", "safety-hold-1", "")
        ref.on_joint_state(1.012, Q0 + v * 0.006 + pushed, np.zeros(6))
        assert np.allclose(ref.reference(1.5), Q0 + v * 0.006, atol=1e-12), status_first


def test_a_reference_evaluated_before_a_new_plan_is_not_reused_after_it() -> None:
    """The reference at a time is evaluated once per plan change: asked again after a plan begun before that time,
    it is the new plan's; what is returned cannot be changed by its caller (it is shared)."""
    ref = ReferenceTracker(LIMITS, Q0)
    ref.on_joint_state(1.0, Q0, np.zeros(6))
    ref.on_trajectory(_traj("a", Q0 + 0.2, 2.0))
    ref.on_sim_status(1.0, "executing", "a", "")
    before, version = ref.reference(2.0).copy(), ref.version
    assert np.array_equal(ref.reference(2.0), before) and ref.version == version  # asked again: the same
    ref.hold_now(1.5, Q0 + 0.05)  # a hold from 1.5 s: the reference at 2.0 s is the hold's from now on
    assert ref.version > version
    assert np.allclose(ref.reference(2.0), Q0 + 0.05) and not np.allclose(before, Q0 + 0.05)
    assert np.allclose(ref.velocity(2.0), 0.0)
    with pytest.raises(ValueError, match="read-only"):
        ref.reference(2.0)[0] = 9.0
