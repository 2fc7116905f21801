"""Robot–scene collision at joint configurations, in the sim's own scene model (pure: kinematics only).

Nothing is stepped: MuJoCo's collision detection on the feeding scene at a given arm
configuration. The person's geoms take no part in the sim's contacts (the robot meets them
through the body model's tissue springs, services/sim/tissue.py), so this checker's copy of
the model turns them back on. ``margin`` m reports anything nearer than that (a clearance),
``self_collision`` the arm touching itself too (nearer than ``self_margin`` m). Used by the planner
(every planned path, the mouth follower's motions too) and the safety monitor (the way back of a retract).
"""

from __future__ import annotations

import mujoco
import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig
from common.scene import SCENE_CONAFFINITY, SCENE_CONTYPE, build_model, index_scene

Array = npt.NDArray[np.float64]


class SceneChecker:
    """Robot–scene (and optionally robot–robot) contact at joint configurations (rad), in the sim's scene."""

    def __init__(
        self, cfg: FeedingConfig, *, margin: float = 0.0, self_collision: bool = False, self_margin: float = 0.0
    ) -> None:
        self.model = build_model(cfg)
        self.data = mujoco.MjData(self.model)
        self.idx = index_scene(self.model)
        m, i = self.model, self.idx
        m.geom_contype[i.person_geoms] = SCENE_CONTYPE
        m.geom_conaffinity[i.person_geoms] = SCENE_CONAFFINITY
        # MuJoCo's broad phase filters body pairs by each body's compiled OR of its geoms' bits first: without these
        # the person's bodies keep the zeros they were compiled with and no geom of theirs ever meets the robot.
        self.person_bodies = frozenset(int(b) for b in m.geom_bodyid[i.person_geoms])
        people = sorted(self.person_bodies)
        m.body_contype[people] |= SCENE_CONTYPE
        m.body_conaffinity[people] |= SCENE_CONAFFINITY
        self.margin = margin
        if margin > 0.0:
            scene = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) not in i.robot_bodies]
            m.geom_margin[scene] = margin
        self.self_collision, self.self_margin = self_collision, self_margin
        if self_collision and self_margin > 0.0:
            # MuJoCo makes a contact within the larger of two geoms' margins; robot–scene pairs still count
            # only within ``margin`` (below), robot–robot ones within ``self_margin``.
            arm = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in i.robot_bodies]
            m.geom_margin[arm] = np.maximum(m.geom_margin[arm], self_margin)
        names = {"base", "shoulder_link"}
        self.mounted = frozenset(b for b in i.robot_bodies if m.body(b).name in names)

    def first_contact(self, q: Array, *, person: bool = True) -> tuple[str, str, float] | None:
        """(robot body, other body, distance m: negative inside) of the nearest contact within the margin, or None.

        ``person`` False: the person's geoms (at rest, in this model) are left out, for a path planned to a
        person who has moved (the mouth follower), whose clearance from the face the body-model speed limit
        and the safety monitor keep."""
        m, d, i = self.model, self.data, self.idx
        d.qpos[i.arm_qpos] = q
        mujoco.mj_fwdPosition(m, d)
        worst: tuple[str, str, float] | None = None
        for c in range(d.ncon):
            con = d.contact[c]
            b1, b2 = int(m.geom_bodyid[con.geom1]), int(m.geom_bodyid[con.geom2])
            r1, r2 = b1 in i.robot_bodies, b2 in i.robot_bodies
            if (r1 and r2 and not self.self_collision) or not (r1 or r2):
                continue
            limit = self.margin if r1 != r2 else self.self_margin
            if con.dist >= limit:
                continue
            robot, other = (b1, b2) if r1 else (b2, b1)
            if not person and other in self.person_bodies:
                continue
            if m.body(other).name == "pedestal" and robot in self.mounted:
                continue  # the base and shoulder sit on the pedestal by construction
            if worst is None or con.dist < worst[2]:
                worst = (m.body(robot).name, m.body(other).name, float(con.dist))
        return worst

    def path_clear(self, q0: Array, q1: Array, *, samples: int = 8) -> bool:
        """No contact within the margin at ``samples`` configurations along the joint line q0 → q1 (q0 excluded)."""
        return all(self.first_contact(q0 + (q1 - q0) * s) is None for s in np.linspace(0.0, 1.0, samples + 1)[1:])
