"""Collision check of planned joint paths against the feeding scene (the sim's own MuJoCo model).

Pure: MuJoCo kinematics and collision detection only (common.collision). The
IK service checks no collisions (docs/ik.md), so the planner does, like
MoveIt's planning scene (paper §2.7): a segment whose path puts the robot into
the table, the plate, the person or the chair, or the arm into itself, is refused before any motion.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from common import collision
from common.config import FeedingConfig
from services.planner.path import PlanningError

Array = npt.NDArray[np.float64]

SELF_CLEARANCE = 0.003
"""m between two links of the arm (the capsules and cylinders the UR5e model collides with, drawn around the
links): nearer is a self-collision. The nominal cycle keeps 20 mm (wrist 1 to wrist 3); a person leaning in
6 cm brought the mouth-frame retract into the upper arm with the wrist (seen in bench/delivery.py lean_in)."""


class SceneChecker(collision.SceneChecker):
    """The shared checker (common.collision), refusing a planned path that puts the robot into the scene."""

    def __init__(self, cfg: FeedingConfig) -> None:
        super().__init__(cfg, self_collision=True, self_margin=SELF_CLEARANCE)

    def path_contact(self, q: Array, *, person: bool = True, parts: int = 1) -> str:
        """Why the joint path through ``q`` (n, 6) is not clear (its first configuration that is not), or '' when it
        is: each step between consecutive configurations is checked at ``parts`` evenly spaced points."""
        if parts > 1 and len(q) > 1:
            steps = (q[1:] - q[:-1])[:, None, :] * (np.arange(parts) / parts)[None, :, None]
            q = np.vstack([(q[:-1, None, :] + steps).reshape(-1, q.shape[1]), q[-1:]])
        for k, qk in enumerate(q):
            hit = self.first_contact(qk, person=person)
            if hit is not None:
                robot, other, dist = hit
                where = f"{-dist * 1e3:.1f} mm into" if dist < 0 else f"within {dist * 1e3:.1f} mm of"
                return f"configuration {k} of {len(q)} puts {robot} {where} {other}"
        return ""

    def check_path(self, q: Array, what: str, *, parts: int = 1) -> None:
        """Raise PlanningError at the first configuration of the path through ``q`` (n, 6) in collision."""
        why = self.path_contact(q, parts=parts)
        if why:
            raise PlanningError(f"{what}: {why}; segment refused before any motion")
