"""The perception stand-in's core (pure): ground truth in, late, noisy, sometimes missing camera frames out.

A wrist camera (on the flange, looking along the spoon, as on ada_feeding) captures a
frame every ``1/rate_hz`` s of sim time; each frame is published ``latency_s`` later,
stamped with its capture time. Positions get Gaussian noise, the head's orientation
(and with it the facing direction) a small random rotation; frames are lost at random
(singly, or in bursts); the face is lost when the camera is nearer the mouth than
``min_range``. Time is the truth's own stamp (sim time): nothing here reads a clock.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.messages import HeadPose, PersonPercept
from services.perception.config import PerceptionConfig

Array = npt.NDArray[np.float64]

_EPS_S = 1e-9  # s: stamps are integer ns, so comparisons get a ns of slack


def quat_from_rotvec(r: Array) -> Array:
    """Unit quaternion (w, x, y, z) of the rotation vector ``r`` (rad, (3,))."""
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = r / angle
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product a·b of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_rotate(q: Array, v: Array) -> Array:
    """``v`` (3,) rotated by the unit quaternion ``q`` (w, x, y, z)."""
    u, w = q[1:], q[0]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def quat_angle(a: Array, b: Array) -> float:
    """Angle between two orientations, rad."""
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(a, b)))))


@dataclass(frozen=True, slots=True)
class Counts:
    """What the stand-in did so far (frames of its camera)."""

    captured: int = 0  # frames captured
    dropped: int = 0  # of them, lost (never published)
    faceless: int = 0  # of them, published without a face (too close, or no face in the truth)
    published: int = 0  # frames published


class Perception:
    """Turns the sim's truth (HeadPose, every few ms) into PersonPercept frames on the camera's schedule."""

    def __init__(self, cfg: PerceptionConfig) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.pending: deque[tuple[float, PersonPercept]] = deque()  # (release time s, frame), in capture order
        self.next_capture: float | None = None
        self.last_t: float | None = None
        self.seq = 0
        self.burst_left = 0
        self.counts = Counts()

    def on_truth(self, truth: HeadPose) -> list[PersonPercept]:
        """Take the truth at its stamp; return the frames due for publication at that sim time, oldest first."""
        t = truth.stamp_ns * 1e-9
        if self.last_t is not None and t < self.last_t - 1.0:  # time went back (a restarted sim): start over
            self.pending.clear()
            self.next_capture = None
        self.last_t = t if self.last_t is None else max(self.last_t, t)
        period = self.cfg.period_s
        if self.next_capture is None:
            self.next_capture = math.ceil(t / period - _EPS_S) * period
        if t + _EPS_S >= self.next_capture:
            self._capture(truth, t)
            # The next tick of the frame grid after t (a gap in the truth skips the frames it hid).
            self.next_capture = (math.floor(t / period + _EPS_S) + 1) * period
        out: list[PersonPercept] = []
        while self.pending and self.pending[0][0] <= t + _EPS_S:
            out.append(dataclasses.replace(self.pending.popleft()[1], released_ns=truth.stamp_ns))
        if out:
            self._count(published=len(out))
        return out

    def quiet_until_ns(self) -> int:
        """Lockstep lookahead: no frame released from now on has ``released_ns`` before this (ns; 0: none known).

        A frame is released at the first truth stamped at or after its capture plus the latency, and the next
        capture is at ``next_capture`` or later: the earliest release is the oldest pending frame's, else the next
        capture's plus the latency (less the comparisons' slack, and a ns for rounding)."""
        if self.next_capture is None:
            return 0
        due = self.pending[0][0] if self.pending else self.next_capture + self.cfg.latency_s
        return max(0, math.floor((due - _EPS_S) * 1e9) - 1)

    def camera_position(self, truth: HeadPose) -> Array | None:
        """The wrist camera's position at this truth, m (3,); None when the truth carries no flange."""
        if truth.flange is None or truth.tool_axis is None:
            return None
        return np.array(truth.flange) + self.cfg.camera_offset * np.array(truth.tool_axis)

    def _count(self, **inc: int) -> None:
        c = self.counts
        self.counts = Counts(**{k: getattr(c, k) + inc.get(k, 0) for k in Counts.__dataclass_fields__})

    def _capture(self, truth: HeadPose, t: float) -> None:
        cfg, rng = self.cfg, self.rng
        seq = self.seq
        self.seq += 1
        self._count(captured=1)
        # The same draws every frame, whatever is kept, so one seed gives one sequence of frames.
        u_burst, u_drop = rng.random(2)
        noise = rng.normal(0.0, 1.0, (3, 3)) * cfg.position_noise  # head centre, mouth, hand
        rot = rng.normal(0.0, 1.0, 3) * math.radians(cfg.orientation_noise_deg)
        if self.burst_left > 0:
            self.burst_left -= 1
            dropped = True
        elif cfg.burst_frames > 0 and u_burst < cfg.burst_probability:
            self.burst_left = cfg.burst_frames - 1
            dropped = True
        else:
            dropped = bool(u_drop < cfg.dropout)
        if dropped:
            self._count(dropped=1)
            return
        hand = None if truth.hand_center is None else tuple(np.array(truth.hand_center) + noise[2])
        camera = self.camera_position(truth)
        if camera is None or truth.mouth is None or truth.facing is None:
            frame = PersonPercept(
                stamp_ns=truth.stamp_ns, seq=seq, face_visible=False, lost="no_face", confidence=0.0, hand_center=hand
            )
        else:
            mouth = np.array(truth.mouth)
            distance = float(np.linalg.norm(mouth - camera))
            if distance < cfg.min_range:
                frame = PersonPercept(
                    stamp_ns=truth.stamp_ns,
                    seq=seq,
                    face_visible=False,
                    lost="too_close",
                    confidence=0.0,
                    hand_center=hand,
                    camera_distance=distance,
                )
            else:
                dq = quat_from_rotvec(rot)
                quat = quat_mul(dq, np.array(truth.quaternion))
                quat = quat / np.linalg.norm(quat) * (1.0 if quat[0] >= 0 else -1.0)
                facing = quat_rotate(dq, np.array(truth.facing))
                frame = PersonPercept(
                    stamp_ns=truth.stamp_ns,
                    seq=seq,
                    face_visible=True,
                    confidence=self.confidence(distance),
                    head_center=tuple(np.array(truth.center) + noise[0]),
                    head_quaternion=tuple(quat),
                    mouth=tuple(mouth + noise[1]),
                    facing=tuple(facing / np.linalg.norm(facing)),
                    hand_center=hand,
                    camera_distance=distance,
                )
        if not frame.face_visible:
            self._count(faceless=1)
        self.pending.append((t + cfg.latency_s, frame))

    def confidence(self, distance: float) -> float:
        """Face confidence at ``distance`` m: 1 beyond twice the minimum range, falling to 0.5 at it."""
        r = self.cfg.min_range
        if r <= 0:
            return 1.0
        return float(np.clip(0.5 + 0.5 * (distance - r) / r, 0.5, 1.0))
