"""The robot meets the person through the body model's tissue springs, not MuJoCo's soft contacts.

MuJoCo's soft contact is an acceleration-level constraint: its force scales with the
contact's effective mass and its static stiffness is not its impact stiffness, so no
single ``solref`` makes a face 75 N/mm both under a steady push and in an impact.
ISO/TS 15066's body model (Annex A) is a linear spring k between the robot and a free
body region of mass m_H. We build exactly that: the person's geoms take no part in
MuJoCo's contacts; every physics step, for each robot geom near a person geom,
``mj_geomDistance`` gives the penetration δ and the two surface points, and an equal
and opposite force

    F = k · δ · (1 + c · δ̇)   along the contact normal, never pulling (F ≥ 0),

is applied to the robot and the region's body (``qfrc_applied``), with k the region's
ISO spring constant and c a small Hunt–Crossley damping (``scene.tissue.damping``,
s/m; it is zero at first touch, so the impact peak stays the model's). The region's
mass is its body's (ISO effective mass) on a soft mount, so an impact at relative speed
v peaks at v·sqrt(μ·k). One penetration per robot–person geom pair (the deepest). The
head sphere is the face where its front (facing direction) is touched below the brow,
and the skull and forehead elsewhere. Frictionless.

Explicit in time: stable while the contact's period 2π·sqrt(μ/k) is well above the physics
step; the 20 g spoon on its holder against 150 N/mm is why the step is 0.4 ms (config refuses
the holder at 2 ms). The broad phase runs once a control period with a margin that covers what
the pairs can close in it (``look``); the springs act at every physics step.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

from common.body import REGIONS
from common.scene import FACE_BROW_SIN, FACE_FACING_COS, REGION_NAMES, SceneIndex

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Touch:
    """One robot–person contact of the last step."""

    region: str
    force: Array  # N (3,), on the person (world frame)
    robot_body: int
    person_body: int
    depth: float  # m, penetration


class TissueContacts:
    """Computes and applies the tissue-spring forces between the robot and the person, each step."""

    def __init__(self, model: mujoco.MjModel, idx: SceneIndex, *, damping: float) -> None:
        self.idx = idx
        self.damping = damping
        self.robot = idx.robot_geoms
        self._all_robot = idx.robot_geoms
        self.person = idx.person_geoms
        self.regions = idx.person_regions
        self.stiffness = np.array([REGIONS[r].stiffness for r in self.regions])
        self.rbound = model.geom_rbound
        self.touches: list[Touch] = []
        self._fromto = np.zeros(6)
        self._jac_r = np.zeros((3, model.nv))
        self._jac_p = np.zeros((3, model.nv))
        self._zero3 = np.zeros(3)
        self._pairs: list[tuple[int, int]] = []  # (robot geom, index into person) near enough to look at
        self.leave_out(())

    def leave_out(self, geoms: npt.ArrayLike) -> None:
        """Robot geoms that touch no one from now on (a spoon off its holder); ``()``: every one touches again."""
        self.robot = self._all_robot[~np.isin(self._all_robot, np.asarray(geoms, dtype=np.int64))]
        self._bounds = self.rbound[self.robot][:, None] + self.rbound[self.person][None, :]  # m, touching distance
        self._margin = -1.0  # the squared reach is made again for the next look's margin

    def look(self, data: mujoco.MjData, margin: float) -> bool:
        """The broad phase, once a control period: the robot–person geom pairs whose bounding spheres are within
        ``margin`` m of touching (what :meth:`apply` then looks at, every step); False, and no tissue force
        left applied, when there are none."""
        if margin != self._margin:
            self._reach2, self._margin = (self._bounds + margin) ** 2, margin
        xpos = data.geom_xpos
        diff = xpos[self.robot][:, None, :] - xpos[self.person][None, :, :]
        near = np.einsum("ijk,ijk->ij", diff, diff) < self._reach2
        if near.any():
            rows, cols = np.nonzero(near)
            self._pairs = [(int(self.robot[i]), int(j)) for i, j in zip(rows, cols, strict=True)]
            return True
        self._pairs = []
        if self.touches:
            data.qfrc_applied[:] = 0.0
            self.touches = []
        return False

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Set ``data.qfrc_applied`` to this step's tissue forces on the pairs :meth:`look` found (after
        ``mj_step1``, before ``mj_step2``)."""
        data.qfrc_applied[:] = 0.0
        self.touches = []
        for rgeom, j in self._pairs:
            self._touch(model, data, rgeom, j)

    def _touch(self, model: mujoco.MjModel, data: mujoco.MjData, rgeom: int, j: int) -> None:
        pgeom = int(self.person[j])
        dist = mujoco.mj_geomDistance(model, data, rgeom, pgeom, 0.001, self._fromto)
        if dist >= 0.0:
            return
        p_robot, p_person = self._fromto[:3].copy(), self._fromto[3:].copy()
        normal = p_person - p_robot  # from the robot's deepest point out of the person: the push on the robot
        norm = float(np.linalg.norm(normal))
        if norm < 1e-12:
            normal = data.geom_xpos[rgeom] - data.geom_xpos[pgeom]
            norm = float(np.linalg.norm(normal))
            if norm < 1e-12:
                return
        n = normal / norm
        depth = -dist
        rbody, pbody = int(model.geom_bodyid[rgeom]), int(model.geom_bodyid[pgeom])
        mujoco.mj_jac(model, data, self._jac_r, None, p_robot, rbody)
        mujoco.mj_jac(model, data, self._jac_p, None, p_person, pbody)
        v_rel = (self._jac_r - self._jac_p) @ data.qvel
        closing = -float(v_rel @ n)  # m/s, δ̇: the robot moving into the person
        region = self.regions[j]
        k = float(self.stiffness[j])
        if pgeom == self.idx.head_geom:
            region = self._head_region(data, p_person)
            k = REGIONS[region].stiffness
        f = max(k * depth * (1.0 + self.damping * closing), 0.0)
        if f == 0.0:
            return
        force_on_robot = f * n
        mujoco.mj_applyFT(model, data, force_on_robot, self._zero3, p_robot, rbody, data.qfrc_applied)
        mujoco.mj_applyFT(model, data, -force_on_robot, self._zero3, p_person, pbody, data.qfrc_applied)
        self.touches.append(Touch(region, -force_on_robot, rbody, pbody, depth))

    def _head_region(self, data: mujoco.MjData, point: Array) -> str:
        """Face or skull: the face is the front of the head (its -x axis) below the brow."""
        head = self.idx.head_body
        r = data.xmat[head].reshape(3, 3)
        local = r.T @ (point - data.xpos[head])
        n = local / max(float(np.linalg.norm(local)), 1e-12)
        return "face" if -n[0] >= FACE_FACING_COS and n[2] <= FACE_BROW_SIN else "skull"

    def region_forces(self) -> dict[str, float]:
        """|vector sum| of the last step's forces on each region, N (every region, 0 when untouched)."""
        sums = {r: np.zeros(3) for r in REGION_NAMES}
        for t in self.touches:
            sums[t.region] += t.force
        return {r: float(np.linalg.norm(v)) for r, v in sums.items()}
