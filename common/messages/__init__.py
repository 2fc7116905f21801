"""The message contract: every payload on the bus is one of the classes re-exported here.

Each class is a frozen, slotted, keyword-only dataclass whose fields carry their
kind, length and unit in ``dataclasses.field`` metadata. One generic validator
reads that metadata at construction, so a message that exists is a valid one.
On the wire a message is a msgpack map ``{"type": NAME, "v": VERSION, "data":
{...}}``; a reader refuses a type or version it does not know.

Units: positions in rad (joints) or m (Cartesian), velocities in rad/s or m/s,
efforts in N·m, forces in N, stamps in integer nanoseconds of *sim time*
(like ROS ``use_sim_time``), durations in seconds (float).

The same metadata yields the JSON schema the recorder stores for Foxglove and
the field tables of ``docs/interfaces.md`` (``python -m common.docs``).

Modules: ``base`` (the framework, the joint order, ErrorReport) and one per domain: ``robot``, ``ik``,
``safety``, ``person``, ``planner``, ``recorder``, ``lockstep``. Import from ``common.messages``.
"""

from __future__ import annotations

from common.messages.base import (
    ERROR_KEY_MAX,
    ERROR_REASON_MAX,
    JOINT_NAMES,
    MAX_PAYLOAD_BYTES,
    N_JOINTS,
    ErrorReport,
    Message,
    decode_any,
    f_bool,
    f_float,
    f_floats,
    f_int,
    f_msgs,
    f_str,
    f_strs,
    message,
    message_types,
)
from common.messages.ik import (
    IK_FRAMES,
    IK_MAX_PATH_POSES,
    IK_MAX_TIMEOUT_MS,
    IK_QUATERNION_NORM_TOLERANCE,
    IK_SEED_NAMES,
    FkReply,
    FkRequest,
    IkPose,
    IkReply,
    IkRequest,
    IkResult,
    IkStatus,
)
from common.messages.lockstep import (
    LockstepAck,
    LockstepSent,
)
from common.messages.person import (
    HAND_SPEED,
    HEAD_MOTIONS,
    PERCEPT_LOSSES,
    HeadPose,
    PersonPercept,
    SceneCommand,
)
from common.messages.planner import (
    PLANNER_COMMANDS,
    PLANNER_MODES,
    PLANNER_STATES,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
)
from common.messages.recorder import (
    RecorderStatus,
)
from common.messages.robot import (
    HOLDER_RELEASED,
    PHASES,
    SIM_STATES,
    Contacts,
    HolderState,
    JointState,
    JointTrajectory,
    SimStatus,
    StopRequest,
    TrajectoryPoint,
)
from common.messages.safety import (
    SAFETY_STATES,
    SafetyResetReply,
    SafetyStatus,
)

__all__ = [
    "IK_SEED_NAMES",
    "ERROR_KEY_MAX",
    "ERROR_REASON_MAX",
    "Contacts",
    "HolderState",
    "HOLDER_RELEASED",
    "ErrorReport",
    "FkReply",
    "FkRequest",
    "HAND_SPEED",
    "HEAD_MOTIONS",
    "HeadPose",
    "IK_FRAMES",
    "IK_MAX_PATH_POSES",
    "IK_MAX_TIMEOUT_MS",
    "IK_QUATERNION_NORM_TOLERANCE",
    "IkPose",
    "IkReply",
    "IkRequest",
    "IkResult",
    "IkStatus",
    "JOINT_NAMES",
    "JointState",
    "JointTrajectory",
    "LockstepAck",
    "LockstepSent",
    "MAX_PAYLOAD_BYTES",
    "Message",
    "N_JOINTS",
    "PERCEPT_LOSSES",
    "PHASES",
    "PLANNER_COMMANDS",
    "PLANNER_MODES",
    "PLANNER_STATES",
    "PersonPercept",
    "PlannerCommand",
    "PlannerReply",
    "PlannerStatus",
    "RecorderStatus",
    "SAFETY_STATES",
    "SIM_STATES",
    "SafetyResetReply",
    "SafetyStatus",
    "SceneCommand",
    "SimStatus",
    "StopRequest",
    "TrajectoryPoint",
    "decode_any",
    "f_bool",
    "f_float",
    "f_floats",
    "f_int",
    "f_msgs",
    "f_str",
    "f_strs",
    "message",
    "message_types",
]
