"""The [planner] task: loaded and checked; every waypoint reachable, level where it feeds; the cycle in the sim."""

from __future__ import annotations

import dataclasses
import re
import time
from pathlib import Path

import numpy as np
import pytest

from common.config import DEFAULT_CONFIG, FeedingConfig, load_config
from common.errors import ConfigError
from common.impact import impact_model, load_speed_limits
from common.model import RobotModel, build_robot_model
from services.ik.seeds import load_ik_config
from services.ik.solver import IkSolver
from services.planner.path import tilt, waypoint_errors
from services.planner.segments import plan_segment, waypoint_pose
from services.planner.task import PhaseLimit, PlannerConfig, load_planner_config
from tools.local_ik import LocalIk
from tools.offline import simulate_cycle

PAPER_WAYPOINTS = ["home", "safe_height", "at_plate", "pre_person", "near_person", "at_mouth", "retract", "return_home"]


@pytest.fixture(scope="module")
def feeding() -> FeedingConfig:
    return load_config()


@pytest.fixture(scope="module")
def robot(feeding: FeedingConfig) -> RobotModel:
    return build_robot_model(feeding)


@pytest.fixture(scope="module")
def planner() -> PlannerConfig:
    return load_planner_config(DEFAULT_CONFIG)


@pytest.fixture(scope="module")
def ik(robot: RobotModel) -> LocalIk:
    cfg = load_ik_config(DEFAULT_CONFIG)
    return LocalIk(IkSolver(robot, cfg.solver, clock=time.monotonic), cfg)


def test_task_is_the_papers_eight_waypoints(planner: PlannerConfig) -> None:
    """Eight waypoints in the paper's order (§2.6); PTP only for transport, LIN for the feeding segment."""
    assert [w.name for w in planner.waypoints] == PAPER_WAYPOINTS
    assert {w.phase for w in planner.waypoints} == {"transport", "approach", "contact", "retract"}
    for w in planner.waypoints:
        assert (w.mode == "ptp") == (w.phase == "transport"), w.name
    assert planner.max_step == 0.01  # paper §2.4.2
    assert planner.ik_timeout == 2.0  # paper §2.3
    assert planner.limits.contact.tool_speed <= 0.25  # ISO 10218-1 reduced speed; the body model governs below


def test_no_start_without_a_safety_monitor_unless_asked(planner: PlannerConfig) -> None:
    """require_safety is on by default; only --no-require-safety (a bare test stack) turns it off."""
    from services.planner.__main__ import build_parser

    assert planner.require_safety
    parse = build_parser().parse_args
    assert parse([]).require_safety is None  # the config decides
    assert parse(["--no-require-safety"]).require_safety is False
    assert parse(["--require-safety"]).require_safety is True


def test_strategies_choose_the_modes(planner: PlannerConfig) -> None:
    """hybrid uses each waypoint's mode, joint is all PTP, cartesian all LIN (paper §3.4)."""
    n = len(planner.waypoints)
    assert [planner.mode_of(i, "joint") for i in range(n)] == ["ptp"] * n
    assert [planner.mode_of(i, "cartesian") for i in range(n)] == ["lin"] * n
    assert [planner.mode_of(i) for i in range(n)] == [w.mode for w in planner.waypoints]


def test_config_errors_name_the_key(tmp_path: Path) -> None:
    """A bad value fails at load with the key and what is expected."""
    text = DEFAULT_CONFIG.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('strategy = "hybrid"', 'strategy = "fast"', 1))
    with pytest.raises(ConfigError, match=r"planner.strategy must be one of \['hybrid', 'joint', 'cartesian'\]"):
        load_planner_config(bad)
    bad.write_text(text.replace('phase = "contact", mode = "lin"', 'phase = "contact", mode = "spline"', 1))
    with pytest.raises(ConfigError, match=r"planner.waypoints\[5\] \(at_mouth\).mode must be one of"):
        load_planner_config(bad)
    bad.write_text(text.replace("max_step = 0.01 ", "max_step = 0.0 ", 1))
    with pytest.raises(ConfigError, match="planner.max_step must be positive"):
        load_planner_config(bad)
    bad.write_text(text.replace("max_refused_handovers = 5 ", "max_refused_handovers = 0 ", 1))
    with pytest.raises(ConfigError, match="planner.mouth.max_refused_handovers must be at least 1, got 0"):
        load_planner_config(bad)
    cfg = load_planner_config(DEFAULT_CONFIG)
    assert cfg.mouth.max_refused_handovers == 5  # [planner.mouth], a handful in a row
    with pytest.raises(ConfigError, match="names must be unique"):
        dataclasses.replace(cfg, waypoints=(cfg.waypoints[0], cfg.waypoints[0])).check()


def test_every_waypoint_is_reachable_and_feeding_ones_are_level(
    planner: PlannerConfig, robot: RobotModel, ik: LocalIk
) -> None:
    """IK from each waypoint's seed solves it (FK within 0.1 mm / 1 mrad); the feeding poses keep the spoon level."""
    data = robot.new_data()
    for w in planner.waypoints:
        q = ik.solve_pose(waypoint_pose(w), seed_name=w.seed)
        perr, rerr = waypoint_errors(robot.frame_pose(data, q), waypoint_pose(w))
        assert perr < 1e-4 and rerr < 1e-3, w.name
        if w.mode == "lin":
            assert tilt(waypoint_pose(w).rotation) < 1e-6, w.name
    home = np.array(load_config().sim.initial_positions)
    assert np.allclose(ik.solve_pose(waypoint_pose(planner.waypoints[0]), seed_name="home"), home, atol=1e-3)


def test_nominal_hybrid_cycle_in_the_sim(
    feeding: FeedingConfig, planner: PlannerConfig, robot: RobotModel, ik: LocalIk
) -> None:
    """The hybrid cycle in the sim's code: waypoints within 5 mm / 1°, level LIN, no contact, body limit kept."""
    result = simulate_cycle(feeding, planner, robot, ik.config, strategy="hybrid")
    assert result.refused == ""
    assert [m.waypoint for m in result.segments] == PAPER_WAYPOINTS
    for w, m in zip(planner.waypoints, result.segments, strict=True):
        assert m.position_error < 0.005 and np.degrees(m.orientation_error) < 1.0, w.name
        assert m.max_contact == 0.0, w.name
        assert m.peak_velocity <= planner.limits.of(w.phase).joint_velocity * 1.02, w.name
        assert m.planned_approach_use <= 1.0 / (1.0 + planner.time_margin) + 1e-9, w.name  # common/impact.py
        assert m.peak_approach_use < 1.0, w.name  # the simulated arm, too
        if w.mode == "lin":
            assert np.degrees(m.max_tilt) < 2.0, w.name
            assert m.deviation < 0.002, w.name
    assert sum(m.duration for m in result.segments) < 82.51  # faster than the paper's run (§3.2.1)


def test_cartesian_from_home_is_refused(
    feeding: FeedingConfig, planner: PlannerConfig, robot: RobotModel, ik: LocalIk
) -> None:
    """Pure Cartesian from the folded home ends on a flipped-wrist branch whose path into the plate is refused: the
    forearm folds into wrist 3 on the way (a self-collision, checked since the lean-in retract hit one), and the
    wrist would go on into the table."""
    result = simulate_cycle(feeding, planner, robot, ik.config, strategy="cartesian")
    assert [m.waypoint for m in result.segments] == ["home", "safe_height"]
    assert re.match(
        r"at_plate \(lin\): lin to at_plate: configuration \d+ of \d+ puts (forearm|wrist_\d)_link "
        r"([\d.]+ mm into|within [\d.]+ mm of) (wrist_\d_link|table)",
        result.refused,
    )
    assert "refused before any motion" in result.refused


def test_joint_strategy_reaches_everything_off_the_line(
    feeding: FeedingConfig, planner: PlannerConfig, robot: RobotModel, ik: LocalIk
) -> None:
    """Pure joint space reaches every waypoint, its feeding paths curve (paper §3.4), the hybrid's do not."""
    joint = simulate_cycle(feeding, planner, robot, ik.config, strategy="joint")
    hybrid = simulate_cycle(feeding, planner, robot, ik.config, strategy="hybrid")
    assert joint.refused == "" and all(m.position_error < 0.005 for m in joint.segments)
    feeding_segments = [i for i, w in enumerate(planner.waypoints) if w.mode == "lin"]
    worst = {name: max(r.segments[i].deviation for i in feeding_segments) for name, r in (("j", joint), ("h", hybrid))}
    assert worst["j"] > worst["h"] + 0.005


def test_the_body_model_limit_times_the_feeding_move_when_nothing_else_binds(
    feeding: FeedingConfig, planner: PlannerConfig, robot: RobotModel, ik: LocalIk
) -> None:
    """near_person -> at_mouth with loose joint limits: the body model sets T; the tip meets the face at <= v_pfl."""
    impact = impact_model(feeding, robot, load_speed_limits(feeding.source))
    q_near = ik.solve_pose(waypoint_pose(planner.waypoints[planner.index_of("near_person")]), seed_name="mouth")
    loose = PhaseLimit(joint_velocity=3.0, joint_acceleration=50.0, tool_speed=10.0)
    i = planner.index_of("at_mouth")
    seg = plan_segment(planner, robot, ik, index=i, mode="lin", q_now=q_near, limit=loose, impact=impact)
    assert seg.path.timing.limited_by == "body_model"
    assert seg.path.timing.peak_approach_use == pytest.approx(1.0 / (1.0 + planner.time_margin), rel=1e-6)
    free = plan_segment(planner, robot, ik, index=i, mode="lin", q_now=q_near, limit=loose, impact=None)
    assert seg.path.timing.duration > 2 * free.path.timing.duration  # without it: far faster into the face
    last = impact.evaluate(seg.path.positions[-1])
    speed_at_end = last.approach(seg.path.velocities[-2])[0, 0]  # the tip towards the head, near the end
    assert speed_at_end <= last.v_pfl[0, 0]


def test_the_way_down_to_the_plate_is_timed_for_an_unseen_hand(
    feeding: FeedingConfig, planner: PlannerConfig, robot: RobotModel, ik: LocalIk
) -> None:
    """safe_height -> at_plate with loose joint limits: inside the plate's reach every probe point moves at most at
    the hand's v_pfl there (with the time margin); without the reach zone the same line is faster than that."""
    slc = load_speed_limits(feeding.source)
    impact = impact_model(feeding, robot, slc)
    q_high = ik.solve_pose(waypoint_pose(planner.waypoints[planner.index_of("safe_height")]), seed_name="plate")
    loose = PhaseLimit(joint_velocity=3.0, joint_acceleration=50.0, tool_speed=10.0)
    i = planner.index_of("at_plate")
    seg = plan_segment(planner, robot, ik, index=i, mode="lin", q_now=q_high, limit=loose, impact=impact)
    blind = impact_model(feeding, robot, slc, unseen_hands=False)
    fast = plan_segment(planner, robot, ik, index=i, mode="lin", q_now=q_high, limit=loose, impact=blind)

    def worst_in_reach(path_q: np.ndarray, path_qd: np.ndarray) -> float:
        use = 0.0
        for q, qd in zip(path_q, path_qd, strict=True):
            ev = impact.evaluate(q)
            inside = ev.separation[:, -1] <= 0.0
            if inside.any():
                use = max(use, float(np.max(ev.approach(qd)[inside, -1] / ev.v_pfl[inside, -1])))
        return use

    assert worst_in_reach(seg.path.positions, seg.path.velocities) <= 1.0
    assert worst_in_reach(fast.path.positions, fast.path.velocities) > 1.0
    assert seg.path.timing.limited_by == "body_model"
