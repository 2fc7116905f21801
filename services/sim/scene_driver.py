"""The person as the sim drives them (the loop thread only): scene commands, and the head's motion each step.

The head follows a scripted motion while one plays (services/sim/head_motion.py, started from
config, the CLI or sim/scene), else moves towards the commanded offset and turn at the commanded
speeds; a commanded pose replaces a playing motion. The hand is placed, moved or parked by
command (SimWorld.set_hand).
"""

from __future__ import annotations

import logging
import queue

import numpy as np

from common.config import Neck
from common.messages import SceneCommand
from common.rejects import Rejects
from services.sim.head_motion import HeadMotion, draw
from services.sim.physics import SimWorld
from services.sim.scene_command import scene_command_problem

logger = logging.getLogger(__name__)


class SceneDriver:
    def __init__(self, world: SimWorld, neck: Neck, motion: HeadMotion | None = None) -> None:
        self.world, self.neck = world, neck
        self.offset = np.zeros(3)  # m, the head's offset from rest, and where it is moving to
        self.target = np.zeros(3)
        self.speed = 0.06  # m/s
        self.yaw = self.yaw_target = 0.0  # rad, the head's turn and where it is turning to
        self.yaw_speed = 1.0  # rad/s
        self.motion: HeadMotion | None = None  # a scripted head motion playing since motion_start (sim s)
        self.motion_start = 0.0
        if motion is not None:
            self.play(motion)

    def take(self, inbox: queue.SimpleQueue[tuple[str, bytes]], rejects: Rejects) -> None:
        """Carry out every scene command waiting in ``inbox`` (key, payload); each bad one reported, none applied."""
        while True:
            try:
                key, payload = inbox.get_nowait()
            except queue.Empty:
                return
            cmd = rejects.decoded(SceneCommand, payload, key, "malformed scene command ignored")
            why = None if cmd is None else self.problem(cmd)
            if why is not None:
                rejects.report(key, f"scene command refused, nothing changed: {why}", len(payload))
            elif cmd is not None and (refused := self.command(cmd)):
                rejects.report(key, refused, len(payload))

    def problem(self, cmd: SceneCommand) -> str | None:
        """Why ``cmd`` cannot be carried out (None: it can)."""
        return scene_command_problem(cmd, neck_range=self.neck.range, yaw_range=self.neck.yaw_range)

    def command(self, cmd: SceneCommand) -> str:
        """Carry out ``cmd`` (checked by :meth:`problem` first); '' or what of it the physics refused."""
        refused = ""
        if cmd.head_offset is not None or cmd.head_yaw is not None:
            self._stop_motion()
        if cmd.head_offset is not None:
            self.target = np.array(cmd.head_offset)
            self.speed = cmd.head_speed
        if cmd.head_yaw is not None:
            self.yaw_target = float(cmd.head_yaw)
            self.yaw_speed = cmd.head_yaw_speed
        if cmd.head_motion:
            self.play(draw(cmd.head_motion, cmd.head_motion_seed))
        if cmd.reseat_spoon:
            refused = self.world.reseat_spoon()
        if cmd.park_hand:
            self.world.set_hand(None)
        elif cmd.hand_center is not None:
            self.world.set_hand(np.array(cmd.hand_center), tracked=not cmd.hand_untracked, speed=cmd.hand_speed)
        logger.info("scene command: %s", cmd)
        return refused

    def step(self, dt: float) -> None:
        """One step of the head: the scripted motion playing, or towards the commanded pose at its speed."""
        w, neck = self.world, self.neck
        if self.motion is not None:
            target = self.motion.target(w.time - self.motion_start)
            self.offset = self.target = np.clip(target.offset, -neck.range, neck.range)
            self.yaw = self.yaw_target = float(np.clip(target.yaw, -neck.yaw_range, neck.yaw_range))
            w.set_head_offset(self.offset)
            w.set_head_yaw(self.yaw)
            w.set_head_pitch(float(np.clip(target.pitch, -neck.pitch_range, neck.pitch_range)))
            return
        turn = self.yaw_target - self.yaw
        if turn != 0.0:
            self.yaw += float(np.clip(turn, -self.yaw_speed * dt, self.yaw_speed * dt))
            w.set_head_yaw(self.yaw)
        delta = self.target - self.offset
        dist = float(np.linalg.norm(delta))
        if dist > 0:
            step = min(dist, self.speed * dt)
            self.offset = self.offset + delta * (step / dist)
            w.set_head_offset(self.offset)

    def play(self, motion: HeadMotion) -> None:
        self.motion, self.motion_start = motion, self.world.time
        logger.info(
            "head motion %s (seed %d) from sim time %.3f s: %s",
            motion.profile,
            motion.seed,
            self.motion_start,
            ", ".join(f"{k} {v:.4g}" for k, v in motion.params),
        )

    def _stop_motion(self) -> None:
        """A commanded head pose replaces a playing motion, from where the head is driven now."""
        if self.motion is not None:
            self.motion = None
            self.world.set_head_pitch(0.0)
