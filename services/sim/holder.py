"""The spoon's force-limited holder in the physics: a preloaded slide behind a breakaway coupling.

The spoon (``common.scene.SPOON_TIP_BODY``) slides back along its axis on a preloaded spring
(``tool.compliance``, built by ``common.scene``). Two things let it go, as a magnetic coupling with a
ball detent would:

- along the spoon, the spring's force reaching ``release_n`` (the slide's deflection at that force);
- across the spoon, the contact force on it reaching ``lateral_release_n``.

A released spoon is off the flange: it takes no further part in contacts (its geoms leave MuJoCo's
collisions and the tissue springs) until it is re-seated. What that leaves out is the loose spoon's own
impact, at most v·sqrt(m·k) for its 20 g (docs/scene.md). The hall sensor's reading and the coupling's
switch are what robot/holder publishes (``reading``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

from common.config import Compliance
from common.scene import SPOON_MOUNT_JOINT, SPOON_TIP_BODY
from services.sim.tissue import Touch

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

SETTLED_M = 1e-4  # m: a slide this close to its stop, and
SETTLED_MPS = 0.01  # m/s this slow, is seated (the 2 ms step may carry it, locked)
LOCKED_ARMATURE = 100.0  # kg on the slide for a 2 ms step: 5000 times the spoon's 20 g, so it does not move


@dataclass(frozen=True, slots=True)
class Reading:
    """What the holder's sensors report: the slide's deflection (with noise), its force, the coupling's switch."""

    deflection: float  # m, pushed back from the stop
    force: float  # N, the spring law's load at that deflection (0 on the stop)
    released: bool


class Holder:
    """The holder's state in one MuJoCo world: its deflection, its release and re-seat."""

    def __init__(self, model: mujoco.MjModel, c: Compliance, rng: np.random.Generator) -> None:
        self.c = c
        self.rng = rng
        self.present = c.enabled
        self.released = False
        self.why = ""  # how it let go: "along" or "across", with the force
        if not self.present:
            return
        joint = model.joint(SPOON_MOUNT_JOINT)
        self.qadr = int(joint.qposadr[0])
        self.dofadr = int(joint.dofadr[0])
        self.body = model.body(SPOON_TIP_BODY).id
        self.geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] == self.body], dtype=np.int64)
        self._contype = model.geom_contype[self.geoms].copy()
        self._conaffinity = model.geom_conaffinity[self.geoms].copy()
        self._rgba = model.geom_rgba[self.geoms].copy()
        self.release_deflection = (c.release_n - c.preload_n) / c.stiffness
        self._f6 = np.zeros(6)
        self._armature = float(model.dof_armature[self.dofadr])
        self._held = 0.0  # m, where lock found the slide

    def deflection(self, data: mujoco.MjData) -> float:
        """m the spoon is pushed back from its stop (the slide's range is [-travel, 0])."""
        return max(0.0, -float(data.qpos[self.qadr])) if self.present else 0.0

    def lateral_force(self, model: mujoco.MjModel, data: mujoco.MjData, touches: list[Touch]) -> float:
        """N across the spoon's axis: the person's tissue forces and MuJoCo's contacts on the sliding spoon."""
        total = np.zeros(3)
        for t in touches:
            if t.robot_body == self.body:
                total -= t.force  # a touch's force is on the person
        for i in range(data.ncon):
            con = data.contact[i]
            if con.geom1 in self.geoms or con.geom2 in self.geoms:
                mujoco.mj_contactForce(model, data, i, self._f6)
                f = con.frame.reshape(3, 3).T @ self._f6[:3]  # on geom2, world frame
                total += f if con.geom2 in self.geoms else -f
        axis = data.xmat[self.body].reshape(3, 3)[:, 2]
        return float(np.linalg.norm(total - (total @ axis) * axis))

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, touches: list[Touch]) -> bool:
        """After a step: whether the coupling let go in it (True once, at that step)."""
        if not self.present or self.released:
            return False
        x = self.deflection(data)
        if x >= self.release_deflection:
            self.why = f"along the spoon at {self.c.preload_n + self.c.stiffness * x:.1f} N"
        else:
            lateral = self.lateral_force(model, data, touches) if touches or data.ncon else 0.0
            if lateral < self.c.lateral_release_n:
                return False
            self.why = f"across the spoon at {lateral:.1f} N"
        self.let_go(model, self.why)
        logger.warning("the spoon holder let go %s at sim time %.3f s", self.why, data.time)
        return True

    def let_go(self, model: mujoco.MjModel, why: str) -> None:
        """The coupling open: the spoon out of every contact until it is re-seated."""
        self.why = why
        self._set_released(model, True)

    def reseat(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """The caregiver puts the spoon back on its coupling: on its stop, at rest, in contact again."""
        if not self.present:
            return
        data.qpos[self.qadr] = 0.0
        data.qvel[self.dofadr] = 0.0
        self._set_released(model, False)
        self.why = ""

    def _set_released(self, model: mujoco.MjModel, released: bool) -> None:
        self.released = released
        model.geom_contype[self.geoms] = 0 if released else self._contype
        model.geom_conaffinity[self.geoms] = 0 if released else self._conaffinity
        rgba = self._rgba.copy()
        if released:
            rgba[:, 3] = 0.25  # drawn faint: off the flange
        model.geom_rgba[self.geoms] = rgba

    def settled(self, data: mujoco.MjData) -> bool:
        """Seated on its stop and still (or absent, or off the flange): what a 2 ms step may carry (:meth:`lock`)."""
        if not self.present or self.released:
            return True
        return self.deflection(data) < SETTLED_M and abs(float(data.qvel[self.dofadr])) < SETTLED_MPS

    def lock(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Before a 2 ms step with nothing touching: the seated spoon held where it sits on its stop, as one body with
        the flange (its slide made heavy, its armature), until :meth:`unlock`.

        The stop is stiff for the fine step (``common.scene``: its time constant is 4 ``sim.timestep``); stepped
        at 2 ms the preloaded slide chattered on it at 0.14 m/s (30 g at 0.5 ms), and the arm with it at 1.5 mrad/s.
        With no contact nothing can lift it: the 2 N preload holds its 20 g against 100 m/s² along the spoon, far
        beyond the arm's accelerations."""
        if self.present:
            self._held = float(data.qpos[self.qadr])
            model.dof_armature[self.dofadr] = LOCKED_ARMATURE

    def unlock(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """After that step: the slide where it was, at rest, its own mass again."""
        if self.present:
            model.dof_armature[self.dofadr] = self._armature
            data.qpos[self.qadr] = self._held
            data.qvel[self.dofadr] = 0.0

    def reading(self, data: mujoco.MjData) -> Reading:
        """The sensors: the hall sensor's deflection (noise, never below 0), its force, the coupling's switch."""
        if not self.present:
            return Reading(0.0, 0.0, False)
        x = self.deflection(data)
        noise = float(self.rng.normal(0.0, self.c.sensor_noise)) if self.c.sensor_noise else 0.0
        seen = max(0.0, x + noise)
        force = self.c.preload_n + self.c.stiffness * seen if seen > 3 * self.c.sensor_noise else 0.0
        return Reading(seen, force, self.released)
