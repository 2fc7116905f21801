"""The sim's ground truth of the person, read from the world (``sim/truth/head``).

Truth is for judging (tests, benches, reports, the viewer) and for the perception
stand-in that turns it into camera frames; the safety service and the planner never
read it. Read from ``world.data`` here so the body model (services/sim/physics.py)
stays the world's own business.
"""

from __future__ import annotations

import math

import numpy as np

from common.messages import HeadPose
from services.sim.physics import SimWorld

FACE_FORWARD = np.array([-1.0, 0.0, 0.0])  # the face's outward direction in the head body's frame (the person faces -x)


def head_truth(world: SimWorld) -> HeadPose:
    """The person's exact pose now: head centre and orientation, mouth and its facing, hand, flange."""
    d, i = world.data, world.idx
    # 250 times a sim second: plain floats from each array at once (``tolist``), the few norms by hand.
    center = d.xpos[i.head_body]
    quat = d.xquat[i.head_body].tolist()
    sign = -1.0 if quat[0] < 0 else 1.0
    qn = sign / math.sqrt(sum(x * x for x in quat))
    facing = (d.xmat[i.head_body].reshape(3, 3) @ FACE_FORWARD).tolist()
    fn = 1.0 / math.sqrt(sum(x * x for x in facing))
    flange, tip = d.site_xpos[i.flange_site], d.site_xpos[i.tool_site]
    axis = (tip - flange).tolist()
    norm = math.sqrt(sum(x * x for x in axis))
    hand = world.tracked_hand()
    return HeadPose(
        stamp_ns=world.stamp_ns,
        center=tuple(center.tolist()),
        offset=tuple((center - world.head_rest).tolist()),
        hand_center=None if hand is None else tuple(hand.tolist()),
        quaternion=tuple(x * qn for x in quat),
        mouth=tuple(d.site_xpos[i.mouth_site].tolist()),
        facing=tuple(x * fn for x in facing),
        flange=tuple(flange.tolist()),
        tool_axis=tuple(x / norm for x in axis) if norm > 1e-9 else None,
    )
