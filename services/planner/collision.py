"""Collision check of planned joint paths against the feeding scene (the sim's own MuJoCo model).

Pure: MuJoCo kinematics and collision detection only, nothing is stepped. The
IK service checks no collisions (docs/ik.md), so the planner does, like
MoveIt's planning scene (paper §2.7): a segment whose path puts the robot into
the table, the plate, the person or the chair is refused before any motion.
"""

from __future__ import annotations

import mujoco
import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig
from common.scene import build_model, index_scene
from services.planner.path import PlanningError

Array = npt.NDArray[np.float64]


class SceneChecker:
    """Robot–scene contact at joint configurations (rad), in the sim's scene."""

    def __init__(self, cfg: FeedingConfig) -> None:
        self.model = build_model(cfg)
        self.data = mujoco.MjData(self.model)
        self.idx = index_scene(self.model)
        names = {"base", "shoulder_link"}
        self.mounted = frozenset(b for b in self.idx.robot_bodies if self.model.body(b).name in names)

    def first_contact(self, q: Array) -> tuple[str, str, float] | None:
        """(robot body, scene body, penetration distance m, negative) of the deepest robot–scene contact, or None."""
        m, d, i = self.model, self.data, self.idx
        d.qpos[i.arm_qpos] = q
        mujoco.mj_fwdPosition(m, d)
        worst: tuple[str, str, float] | None = None
        for c in range(d.ncon):
            con = d.contact[c]
            b1, b2 = int(m.geom_bodyid[con.geom1]), int(m.geom_bodyid[con.geom2])
            r1, r2 = b1 in i.robot_bodies, b2 in i.robot_bodies
            if r1 == r2 or con.dist >= 0.0:
                continue
            robot, other = (b1, b2) if r1 else (b2, b1)
            if m.body(other).name == "pedestal" and robot in self.mounted:
                continue  # the base and shoulder sit on the pedestal by construction
            if worst is None or con.dist < worst[2]:
                worst = (m.body(robot).name, m.body(other).name, float(con.dist))
        return worst

    def check_path(self, q: Array, what: str) -> None:
        """Raise PlanningError at the first configuration of ``q`` (n, 6) in collision."""
        for k, qk in enumerate(q):
            hit = self.first_contact(qk)
            if hit is not None:
                raise PlanningError(
                    f"{what}: configuration {k} of {len(q)} puts {hit[0]} {-hit[2] * 1e3:.1f} mm into {hit[1]}; "
                    "segment refused before any motion"
                )
