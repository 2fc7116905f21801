"""Messages about the person: the sim's head pose, the perceived person, the scene commands that move them."""

from __future__ import annotations

import math
from typing import ClassVar

from common.errors import ValidationError
from common.messages.base import Message, f_bool, f_float, f_floats, f_int, f_str, message


@message
class HeadPose(Message):
    """Ground truth of the person on sim/truth/head: the sim's exact head, mouth and hand, and the wrist flange.

    For judging only (tests, benches, the recorder, reports, the viewer) and for the
    perception stand-in, which turns it into what a camera pipeline would report
    (``PersonPercept`` on perception/person). The safety service and the planner never read it.
    """

    TYPE: ClassVar[str] = "HeadPose"

    stamp_ns: int = f_int("sim time", unit="ns")
    center: tuple[float, ...] = f_floats("head sphere centre in the robot base frame", unit="m", length=3)
    offset: tuple[float, ...] = f_floats("displacement of the head from its rest position", unit="m", length=3)
    hand_center: tuple[float, ...] | None = f_floats(
        "centre of the person's hand when it is placed and visible to a camera (absent: parked, or hidden by the "
        "scene: a blind contact)",
        unit="m",
        length=3,
        optional=True,
    )
    quaternion: tuple[float, ...] = f_floats(
        "head orientation (w, x, y, z) in the robot base frame", length=4, default=(1.0, 0.0, 0.0, 0.0)
    )
    mouth: tuple[float, ...] | None = f_floats(
        "mouth point (lips) in the robot base frame (absent: not reported)", unit="m", length=3, optional=True
    )
    facing: tuple[float, ...] | None = f_floats(
        "unit direction the mouth faces, in the robot base frame (absent: not reported)", length=3, optional=True
    )
    flange: tuple[float, ...] | None = f_floats(
        "tool flange position (the wrist camera's mount), robot base frame (absent: not reported)",
        unit="m",
        length=3,
        optional=True,
    )
    tool_axis: tuple[float, ...] | None = f_floats(
        "unit direction from the flange to the spoon tip (the wrist camera's viewing axis)", length=3, optional=True
    )

    def check(self) -> None:
        for name in ("quaternion", "facing", "tool_axis"):
            v = getattr(self, name)
            if v is not None and abs(math.sqrt(sum(x * x for x in v)) - 1.0) > 1e-3:
                raise ValidationError(self.TYPE, name, "a unit vector (norm 1 within 1e-3)", v)


PERCEPT_LOSSES: tuple[str, ...] = ("", "too_close", "no_face")
"""Why a frame has no face: '' (it has one), too_close (camera nearer than its minimum range), no_face."""


@message
class PersonPercept(Message):
    """The perceived person on perception/person: one camera frame's head, mouth and hand, noisy and late.

    ``stamp_ns`` is the frame's capture time (sim time of the image), earlier than its
    arrival by the pipeline's latency; a reader predicts to its own time. With
    ``face_visible`` false the head fields are absent and ``lost`` says why.
    """

    TYPE: ClassVar[str] = "PersonPercept"

    stamp_ns: int = f_int("sim time the frame was captured (not published)", unit="ns")
    seq: int = f_int("frame counter of the camera (dropped frames leave gaps)")
    face_visible: bool = f_bool("the face was found in this frame (head fields present)")
    lost: str = f_str("why the face is missing ('' when visible)", choices=PERCEPT_LOSSES, default="")
    confidence: float = f_float("detection confidence of the face (0 when lost)", minimum=0.0, maximum=1.0)
    head_center: tuple[float, ...] | None = f_floats(
        "head centre in the robot base frame", unit="m", length=3, optional=True
    )
    head_quaternion: tuple[float, ...] | None = f_floats(
        "head orientation (w, x, y, z) in the robot base frame", length=4, optional=True
    )
    mouth: tuple[float, ...] | None = f_floats("mouth point in the robot base frame", unit="m", length=3, optional=True)
    facing: tuple[float, ...] | None = f_floats(
        "unit direction the mouth faces, robot base frame", length=3, optional=True
    )
    hand_center: tuple[float, ...] | None = f_floats(
        "centre of the person's hand in the robot base frame (absent: not seen)", unit="m", length=3, optional=True
    )
    camera_distance: float = f_float("camera to mouth point distance in this frame", unit="m", minimum=0.0, default=0.0)
    released_ns: int = f_int(
        "sim time the frame was published (capture plus the pipeline's latency); 0: not said", unit="ns", default=0
    )

    def check(self) -> None:
        head = (self.head_center, self.head_quaternion, self.mouth, self.facing)
        if self.face_visible:
            for name, v in zip(("head_center", "head_quaternion", "mouth", "facing"), head, strict=True):
                if v is None:
                    raise ValidationError(self.TYPE, name, "a value when face_visible", v)
            if self.lost:
                raise ValidationError(self.TYPE, "lost", "'' when face_visible", self.lost)
        else:
            if any(v is not None for v in head):
                raise ValidationError(self.TYPE, "head_center", "no head fields when the face is lost", head)
            if not self.lost:
                raise ValidationError(self.TYPE, "lost", "a reason when the face is lost", self.lost)


HEAD_MOTIONS: tuple[str, ...] = ("still", "drift", "nod", "turn_away", "lean_in", "cough")
"""Scripted head motions the sim can play (services/sim/head_motion.py, issue 13)."""

HAND_SPEED = 0.3
"""m/s, the default speed of a raised hand's mount: a deliberate reach."""


@message
class SceneCommand(Message):
    """A command on sim/scene: move the person's head, place or park the obstacle hand (test scenarios)."""

    TYPE: ClassVar[str] = "SceneCommand"

    head_offset: tuple[float, ...] | None = f_floats(
        "head displacement from rest to move to (absent: unchanged)", unit="m", length=3, optional=True
    )
    head_speed: float = f_float("speed of the head towards head_offset", unit="m/s", minimum=0.001, default=0.06)
    head_yaw: float | None = f_float(
        "turn the head to this angle about z (0: facing the robot; absent: unchanged)", unit="rad", optional=True
    )
    head_yaw_speed: float = f_float("speed of the head's turn", unit="rad/s", minimum=0.001, default=1.0)
    hand_center: tuple[float, ...] | None = f_floats(
        "raise the person's right hand to here: its centre (absent: unchanged)", unit="m", length=3, optional=True
    )
    hand_speed: float = f_float(
        "speed of the raised hand's mount towards hand_center", unit="m/s", minimum=0.001, default=HAND_SPEED
    )
    park_hand: bool = f_bool("put the hand back on the lap", default=False)
    head_motion: str = f_str(
        "play a scripted head motion from now ('' none; a head_offset or head_yaw stops a playing one)",
        choices=("", *HEAD_MOTIONS),
        default="",
    )
    head_motion_seed: int = f_int("seed of the head motion's drawn parameters", default=0)
    hand_untracked: bool = f_bool(
        "the placed hand is hidden from the camera (perception misses it: a blind contact)", default=False
    )
    reseat_spoon: bool = f_bool(
        "the caregiver puts a spoon that came off back on its holder (no-op while it is on)", default=False
    )
