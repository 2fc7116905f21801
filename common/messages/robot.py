"""Messages of the robot and the sim: joint states, trajectories, contacts, the sim's status."""

from __future__ import annotations

from typing import ClassVar

from common.errors import ValidationError
from common.messages.base import N_JOINTS, Message, f_bool, f_float, f_floats, f_int, f_msgs, f_str, f_strs, message

# --------------------------------------------------------------------------- robot / sim


@message
class JointState(Message):
    """Measured joint state of the arm (sensor_msgs/JointState semantics)."""

    TYPE: ClassVar[str] = "JointState"

    stamp_ns: int = f_int("sim time of the measurement", unit="ns")
    seq: int = f_int("sequence number, +1 per message from one publisher")
    name: tuple[str, ...] = f_strs("joint names, in UR order", length=N_JOINTS)
    position: tuple[float, ...] = f_floats("joint positions", unit="rad", length=N_JOINTS)
    velocity: tuple[float, ...] = f_floats("joint velocities", unit="rad/s", length=N_JOINTS)
    effort: tuple[float, ...] = f_floats("joint torques applied by the actuators", unit="N·m", length=N_JOINTS)


@message
class TrajectoryPoint(Message):
    """One point of a joint trajectory (trajectory_msgs/JointTrajectoryPoint)."""

    TYPE: ClassVar[str] = "TrajectoryPoint"

    positions: tuple[float, ...] = f_floats("joint positions", unit="rad", length=N_JOINTS)
    velocities: tuple[float, ...] | None = f_floats(
        "joint velocities (optional; absent: derived by the interpolator)", unit="rad/s", length=N_JOINTS, optional=True
    )
    accelerations: tuple[float, ...] | None = f_floats(
        "joint accelerations (optional; given: quintic interpolation)", unit="rad/s²", length=N_JOINTS, optional=True
    )
    time_from_start: float = f_float("time of this point after the trajectory starts", unit="s", minimum=0.0)

    def check(self) -> None:
        if self.accelerations is not None and self.velocities is None:
            raise ValidationError(self.TYPE, "velocities", "velocities when accelerations are given", None)


PHASES: tuple[str, ...] = ("none", "transport", "approach", "contact", "retract", "hold")
"""Task phases of the paper's Table 1, plus ``none`` (unspecified) and ``hold``."""


@message
class JointTrajectory(Message):
    """A joint trajectory to execute (trajectory_msgs/JointTrajectory).

    A new trajectory replaces the active one from the current state. One point
    with zero velocity at the current position is a hold (the paper's ``stop()``).
    """

    TYPE: ClassVar[str] = "JointTrajectory"

    id: str = f_str("sender's id for this trajectory; echoed in sim/status", max_len=128)
    source: str = f_str("who sent it (planner, safety, test, ...)", max_len=64)
    phase: str = f_str("task phase the motion belongs to", choices=PHASES)
    waypoint: str = f_str("name of the waypoint this segment goes to", max_len=64, default="")
    stamp_ns: int = f_int("sender's sim time when sent (0 if unknown)", unit="ns", default=0)
    start_ns: int = f_int(
        "sim time its first point (time_from_start 0) applies at: it takes over then, from that state, "
        "checked against the commanded one (0: on arrival, from the current state)",
        unit="ns",
        default=0,
    )
    joint_names: tuple[str, ...] = f_strs("joint order of the points", length=N_JOINTS)
    points: tuple[TrajectoryPoint, ...] = f_msgs("points, strictly increasing in time", "TrajectoryPoint", min_len=1)

    def check(self) -> None:
        last = -1.0
        for i, p in enumerate(self.points):
            if p.time_from_start <= last and not (i == 0 and p.time_from_start == 0.0):
                raise ValidationError(
                    self.TYPE, f"points[{i}].time_from_start", f"strictly more than {last}", p.time_from_start
                )
            last = p.time_from_start

    @property
    def is_hold(self) -> bool:
        """One point, zero velocity: the paper's stop()."""
        if len(self.points) != 1:
            return False
        v = self.points[0].velocities
        return v is not None and all(x == 0.0 for x in v)


@message
class StopRequest(Message):
    """A request to hold the arm now, on robot/stop: the sim holds at its own current state, whatever its gate says.

    It carries no motion, so it cannot move the arm: the sim holds on any message on robot/stop, even one
    that does not decode (and says so on sim/errors). A person's stop button (the feeding app) uses it.
    """

    TYPE: ClassVar[str] = "StopRequest"

    source: str = f_str("who asks (app, test, ...)", max_len=64)
    reason: str = f_str("why, in words (shown in the sim's hold reason and log)", max_len=256, default="")
    stamp_ns: int = f_int("sender's latest sim time when sent (0 if unknown)", unit="ns", default=0)


HOLDER_RELEASED = "the spoon came off: re-seat it, then reset"
"""What the caregiver reads when the holder's breakaway coupling has let the spoon go (sim and monitor alike)."""


@message
class HolderState(Message):
    """The spoon holder's sensors, on robot/holder: the slide's hall sensor and the breakaway coupling's switch.

    What a real force-limited holder wired to the robot's tool I/O reports; the deflection carries the
    sensor's noise, the force is what the spring law makes of it.
    """

    TYPE: ClassVar[str] = "HolderState"

    stamp_ns: int = f_int("sim time of the reading", unit="ns")
    seq: int = f_int("sequence number, +1 per message from one publisher")
    deflection: float = f_float("how far the spoon is pushed back from its stop, as the hall sensor reads it", unit="m")
    force: float = f_float(
        "axial load the deflection implies (preload + stiffness x deflection once off the stop; 0 on it)",
        unit="N",
        minimum=0.0,
    )
    released: bool = f_bool("the breakaway coupling has let the spoon go (its switch open)")


@message
class Contacts(Message):
    """Ground-truth contact forces between the robot (arm, spoon) and the scene.

    Totals are the norm of the summed world-frame contact force vectors of each
    group; ``max_n`` is the largest single contact force magnitude.
    """

    TYPE: ClassVar[str] = "Contacts"

    stamp_ns: int = f_int("sim time", unit="ns")
    seq: int = f_int("sequence number")
    person_n: float = f_float("total force on the person (head, torso, arms)", unit="N", minimum=0.0)
    head_n: float = f_float("total force on the head and neck (face, skull, neck)", unit="N", minimum=0.0)
    torso_n: float = f_float("total force on the torso (chest)", unit="N", minimum=0.0)
    arms_n: float = f_float("total force on the arms and hands", unit="N", minimum=0.0)
    table_n: float = f_float("total force on the table and plate", unit="N", minimum=0.0)
    other_n: float = f_float("total force on anything else (chair, floor, pedestal)", unit="N", minimum=0.0)
    max_n: float = f_float("largest single contact force", unit="N", minimum=0.0)
    max_robot_body: str = f_str("robot body of the largest contact ('' if none)")
    max_scene_body: str = f_str("scene body of the largest contact ('' if none)")
    count: int = f_int("number of robot–scene contacts")
    region_names: tuple[str, ...] = f_strs(
        "the person's ISO/TS 15066 body regions (common/body.py), in order (absent: not reported)", default=()
    )
    region_n: tuple[float, ...] = f_floats(
        "total force on each body region, in the order of region_names", unit="N", default=()
    )
    self_n: float = f_float(
        "largest contact force of the arm with itself (a self-collision; not in count)",
        unit="N",
        minimum=0.0,
        default=0.0,
    )

    def check(self) -> None:
        if len(self.region_n) != len(self.region_names):
            raise ValidationError(
                self.TYPE, "region_n", f"{len(self.region_names)} numbers (one per region_names)", self.region_n
            )
        if any(f < 0.0 for f in self.region_n):
            raise ValidationError(self.TYPE, "region_n", "forces >= 0", self.region_n)

    def region(self, name: str) -> float:
        """Force on body region ``name``, N (0 if not reported)."""
        return self.region_n[self.region_names.index(name)] if name in self.region_names else 0.0


SIM_STATES: tuple[str, ...] = ("idle", "executing", "holding", "rejected")


@message
class SimStatus(Message):
    """State of the sim and of its trajectory execution."""

    TYPE: ClassVar[str] = "SimStatus"

    stamp_ns: int = f_int("sim time", unit="ns")
    real_time_factor: float = f_float("sim seconds per wall second over the last second", minimum=0.0)
    speed: float = f_float("requested real-time factor; 0 means as fast as possible", minimum=0.0)
    state: str = f_str("execution state", choices=SIM_STATES)
    trajectory_id: str = f_str("id of the active (or last) trajectory", max_len=128)
    phase: str = f_str("phase of the active trajectory", choices=PHASES)
    waypoint: str = f_str("waypoint of the active trajectory", max_len=64)
    progress: float = f_float("fraction of the active trajectory's duration elapsed", minimum=0.0, maximum=1.0)
    reason: str = f_str("why the last trajectory was rejected or the arm holds ('' if none)", max_len=1024)
    started_ns: int = f_int(
        "sim time at which the active trajectory or hold began (0: not reported): a mirror that missed the "
        "status of the change still starts the plan at the right time",
        unit="ns",
        default=0,
    )
    stopping_s: float = f_float(
        "holding: the duration of the controlled stop the hold began with (common.trajectory.stop_plan from the "
        "commanded reference at started_ns), 0: a hold at once",
        unit="s",
        minimum=0.0,
        default=0.0,
    )
    verdict_age_ms: float | None = f_float(
        "the oldest verdict of the trusted safety monitor that reached the gate since the previous sim/status: "
        "sim time at its arrival minus that of the joint state it judged (None: none arrived)",
        unit="ms",
        minimum=0.0,
        optional=True,
        default=None,
    )
