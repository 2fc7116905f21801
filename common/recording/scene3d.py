"""The feeding scene as Foxglove typed messages: frame transforms and scene primitives.

One Foxglove frame per MuJoCo body (``world`` is the robot base frame). The
primitives are the scene's own MuJoCo geoms in their body frames: the robot's
collision capsules and cylinders, the spoon, the person (torso, head, arms),
the table, the plate, the chair, plus the safety sphere around the head. So
the 3D view in Foxglove is the sim's geometry, not a second model of it.

Pure apart from MuJoCo kinematics; used by ``feeding-viz`` (live) and by the
recorder (the same typed channels in the MCAP).
"""

from __future__ import annotations

from dataclasses import dataclass

import foxglove.messages as fm
import mujoco
import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig
from common.keys import Keys
from common.messages import JointState, Message
from common.recording.core import Derived
from common.scene import build_model, index_scene

TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
JOINTS_TOPIC = "/joint_states"
WORLD = "world"

_GEOM = mujoco.mjtGeom


def _color(rgba: npt.NDArray[np.float32]) -> fm.Color:
    return fm.Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _pose(pos: npt.ArrayLike, quat_wxyz: npt.ArrayLike) -> fm.Pose:
    p, q = np.asarray(pos, dtype=float), np.asarray(quat_wxyz, dtype=float)
    return fm.Pose(
        position=fm.Vector3(x=p[0], y=p[1], z=p[2]),
        orientation=fm.Quaternion(x=q[1], y=q[2], z=q[3], w=q[0]),
    )


def _stamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


@dataclass
class Scene3D:
    """Converts joint states into Foxglove messages for the feeding scene."""

    cfg: FeedingConfig

    def __post_init__(self) -> None:
        self.model = build_model(self.cfg)
        self.data = mujoco.MjData(self.model)
        self.idx = index_scene(self.model)
        m = self.model
        self.bodies = [b for b in range(1, m.nbody)]
        self.names = {b: m.body(b).name for b in self.bodies}

    def transforms(self, js: JointState) -> fm.FrameTransforms:
        """world -> every body at the measured joint positions (head at rest), stamped in sim time."""
        d = self.data
        d.qpos[self.idx.arm_qpos] = js.position
        mujoco.mj_kinematics(self.model, d)
        stamp = _stamp(js.stamp_ns)
        out = []
        for b in self.bodies:
            p, q = d.xpos[b], d.xquat[b]
            out.append(
                fm.FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=WORLD,
                    child_frame_id=self.names[b],
                    translation=fm.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                    rotation=fm.Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])),
                )
            )
        return fm.FrameTransforms(transforms=out)

    def joint_states(self, js: JointState) -> fm.JointStates:
        return fm.JointStates(
            timestamp=_stamp(js.stamp_ns),
            joints=[
                fm.JointState(name=n, position=p, velocity=v, effort=e)
                for n, p, v, e in zip(js.name, js.position, js.velocity, js.effort, strict=True)
            ],
        )

    def scene(self, stamp_ns: int = 0) -> fm.SceneUpdate:
        """Every body's primitives in its own frame, and the safety sphere on the head."""
        m = self.model
        entities = []
        for b in self.bodies:
            cubes, spheres, cylinders = [], [], []
            for g in range(m.ngeom):
                if m.geom_bodyid[g] != b or m.geom_group[g] in (4,):
                    continue
                is_robot = b in self.idx.robot_bodies
                if is_robot and m.geom_group[g] == 2:
                    continue  # the robot's visual meshes: draw its collision primitives instead
                t, size, rgba = m.geom_type[g], m.geom_size[g], m.geom_rgba[g].copy()
                if is_robot and m.geom_group[g] == 3:
                    rgba[:] = (0.55, 0.68, 0.8, 1.0)
                pose = _pose(m.geom_pos[g], m.geom_quat[g])
                col = _color(rgba)
                if t == _GEOM.mjGEOM_BOX:
                    cubes.append(
                        fm.CubePrimitive(
                            pose=pose, size=fm.Vector3(x=2 * size[0], y=2 * size[1], z=2 * size[2]), color=col
                        )
                    )
                elif t == _GEOM.mjGEOM_SPHERE:
                    d = 2 * size[0]
                    spheres.append(fm.SpherePrimitive(pose=pose, size=fm.Vector3(x=d, y=d, z=d), color=col))
                elif t == _GEOM.mjGEOM_ELLIPSOID:
                    spheres.append(
                        fm.SpherePrimitive(
                            pose=pose, size=fm.Vector3(x=2 * size[0], y=2 * size[1], z=2 * size[2]), color=col
                        )
                    )
                elif t in (_GEOM.mjGEOM_CYLINDER, _GEOM.mjGEOM_CAPSULE):
                    r, half = size[0], size[1]
                    cylinders.append(
                        fm.CylinderPrimitive(
                            pose=pose,
                            size=fm.Vector3(x=2 * r, y=2 * r, z=2 * half),
                            bottom_scale=1.0,
                            top_scale=1.0,
                            color=col,
                        )
                    )
                    if t == _GEOM.mjGEOM_CAPSULE:
                        rot = np.zeros(9)
                        mujoco.mju_quat2Mat(rot, m.geom_quat[g])
                        axis = rot.reshape(3, 3)[:, 2] * half
                        for sign in (1.0, -1.0):
                            spheres.append(
                                fm.SpherePrimitive(
                                    pose=_pose(m.geom_pos[g] + sign * axis, [1, 0, 0, 0]),
                                    size=fm.Vector3(x=2 * r, y=2 * r, z=2 * r),
                                    color=col,
                                )
                            )
            if cubes or spheres or cylinders:
                entities.append(
                    fm.SceneEntity(
                        timestamp=_stamp(stamp_ns),
                        frame_id=self.names[b],
                        id=self.names[b],
                        frame_locked=True,
                        cubes=cubes,
                        spheres=spheres,
                        cylinders=cylinders,
                    )
                )
        r = 2 * self.cfg.scene.person.safety_radius
        entities.append(
            fm.SceneEntity(
                timestamp=_stamp(stamp_ns),
                frame_id=self.names[self.idx.head_body],
                id="safety_sphere",
                frame_locked=True,
                spheres=[
                    fm.SpherePrimitive(
                        pose=_pose([0, 0, 0], [1, 0, 0, 0]),
                        size=fm.Vector3(x=r, y=r, z=r),
                        color=fm.Color(r=1.0, g=0.5, b=0.0, a=0.15),
                    )
                ],
            )
        )
        return fm.SceneUpdate(entities=entities)


class TypedRecording:
    """The recorder's derive hook: Foxglove typed channels beside the recorded messages.

    From each joint state (at most ``tf_rate_hz`` per sim second): ``/tf`` and
    ``/joint_states``; with the first one and then every ``scene_period_s`` of
    sim time: ``/scene``. Protobuf, with the SDK's schemas, so Foxglove replays
    the run in 3D.
    """

    def __init__(
        self, cfg: FeedingConfig, keys: Keys, *, tf_rate_hz: float = 50.0, scene_period_s: float = 10.0
    ) -> None:
        self.scene3d = Scene3D(cfg)
        self.key = keys.joint_states
        self.period_ns = int(1e9 / tf_rate_hz)
        self.scene_period_ns = int(scene_period_s * 1e9)
        self._last_tf = -(10**18)
        self._last_scene = -(10**18)

    @staticmethod
    def _derived(topic: str, msg: fm.FrameTransforms | fm.JointStates | fm.SceneUpdate) -> Derived:
        schema = type(msg).get_schema()
        return Derived(topic, schema.name, schema.encoding, bytes(schema.data), schema.encoding, bytes(msg.encode()))

    def __call__(self, key: str, msg: Message) -> list[Derived]:
        if key != self.key or not isinstance(msg, JointState):
            return []
        out = []
        if msg.stamp_ns - self._last_scene >= self.scene_period_ns:
            self._last_scene = msg.stamp_ns
            out.append(self._derived(SCENE_TOPIC, self.scene3d.scene(msg.stamp_ns)))
        if msg.stamp_ns - self._last_tf >= self.period_ns:
            self._last_tf = msg.stamp_ns
            out.append(self._derived(TF_TOPIC, self.scene3d.transforms(msg)))
            out.append(self._derived(JOINTS_TOPIC, self.scene3d.joint_states(msg)))
        return out
