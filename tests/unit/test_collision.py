"""The collision checker at joint configurations: the arm into itself, the person left out on request, the truth."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from common.collision import SceneChecker as SharedChecker
from common.config import FeedingConfig, load_config
from common.scene import SPOON_TIP_BODY
from services.planner.collision import SELF_CLEARANCE, SceneChecker
from services.planner.path import PlanningError
from services.sim.physics import SimWorld

# The arm in bench/delivery.py's lean_in trial (seed 0), 0.55 s into the retract planned in the frame of a mouth
# leant 5.7 cm towards the robot: the elbow folded to 2.66 rad and wrist 2 pressed into the upper arm.
FOLDED = np.array([-3.6818, -2.3779, 2.6596, -0.2823, -5.2519, 1.5708])
# 0.03 s earlier on the same retract: 0.6 mm apart (the links' collision capsules and cylinders).
ALMOST = np.array([-3.6908, -2.3752, 2.6588, -0.2838, -5.2608, 1.5708])
AT_MOUTH = np.array([-3.7132, -1.8494, 2.419, -0.5695, -5.2917, 1.5708])  # a still head's at_mouth, 2 cm from the lips
INTO_HEAD = np.array([-3.742, -1.841, 2.334, -0.595, -5.292, 1.571])  # the spoon 1.2 mm into the head at rest


@pytest.fixture(scope="module")
def cfg() -> FeedingConfig:
    return load_config()


@pytest.fixture(scope="module")
def planner_checker(cfg: FeedingConfig) -> SceneChecker:
    return SceneChecker(cfg)


def test_the_planner_refuses_the_arm_into_itself(cfg: FeedingConfig, planner_checker: SceneChecker) -> None:
    """The planner's checker counts the arm touching itself, and nearer than its clearance; the safety-free
    shared checker without self_collision does not."""
    hit = planner_checker.first_contact(FOLDED)
    assert hit is not None and {hit[0], hit[1]} == {"upper_arm_link", "wrist_2_link"}
    assert hit[2] < 0.0
    near = planner_checker.first_contact(ALMOST)
    assert near is not None and 0.0 < near[2] < SELF_CLEARANCE
    assert SharedChecker(cfg).first_contact(FOLDED) is None
    with pytest.raises(PlanningError, match="upper_arm_link|wrist_2_link"):
        planner_checker.check_path(np.vstack([np.array(cfg.sim.initial_positions), FOLDED]), "lin to retract")


def test_the_nominal_poses_are_clear(cfg: FeedingConfig, planner_checker: SceneChecker) -> None:
    assert planner_checker.path_contact(np.array([cfg.sim.initial_positions])) == ""


def test_the_person_is_in_the_scene_unless_left_out(cfg: FeedingConfig, planner_checker: SceneChecker) -> None:
    """The spoon pushed 1 mm into the head (at rest) is a contact with the head: the person's bodies take part in
    the checker's contacts (MuJoCo filters body pairs by their compiled bits first, so turning on only the geoms'
    let every person contact through unseen); left out, the person is not reported."""
    assert planner_checker.first_contact(AT_MOUTH) is None
    hit = planner_checker.first_contact(INTO_HEAD)
    assert hit is not None and hit[:2] == (SPOON_TIP_BODY, "head") and hit[2] < 0.0  # the holder's sliding spoon
    assert SharedChecker(cfg).first_contact(INTO_HEAD) is not None
    assert planner_checker.first_contact(INTO_HEAD, person=False) is None
    assert planner_checker.path_contact(np.vstack([AT_MOUTH, INTO_HEAD]), person=False) == ""
    assert "head" in planner_checker.path_contact(np.vstack([AT_MOUTH, INTO_HEAD]))


def test_the_sim_reports_the_arm_touching_itself(cfg: FeedingConfig) -> None:
    """The sim's truth gives a self-collision's force (self_n), apart from the person's and the furniture's."""
    w = SimWorld(cfg)
    w.reset(FOLDED)
    mujoco.mj_forward(w.model, w.data)
    c = w.contacts()
    assert c.self_n > 0.0
    assert c.person_n == 0.0 and c.count == 0
    w.reset(np.array(cfg.sim.initial_positions))
    mujoco.mj_forward(w.model, w.data)
    assert w.contacts().self_n == 0.0
