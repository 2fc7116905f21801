"""The [planner] config table: the feeding task (the paper's eight waypoints) and the motion limits.

Pure: dataclasses and checks, no Zenoh. ``load_planner_config`` reads the table
with the shared loader (:func:`common.config.load_section`) and checks every
value, so a bad config fails at start-up with the offending key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from common.config import Vec3, load_section
from common.errors import ConfigError
from common.messages import IK_SEED_NAMES, PHASES
from services.planner.mouth import MouthConfig

MODES: tuple[str, ...] = ("ptp", "lin")
"""Motion modes: ptp (joint space, paper §2.4.1) and lin (Cartesian line, paper §2.4.2)."""

STRATEGIES: tuple[str, ...] = ("hybrid", "joint", "cartesian")
"""Planning strategies compared in paper §3.4: the waypoints' own modes, all ptp, all lin."""

TASK_PHASES: tuple[str, ...] = ("transport", "approach", "contact", "retract")
"""The phases of the paper's Table 1 a waypoint may belong to."""


FRAMES: tuple[str, ...] = ("base", "mouth")
"""Where a waypoint is fixed: the robot's base frame, or the perceived mouth's (issue 13)."""


@dataclass(frozen=True, slots=True)
class Waypoint:
    """One waypoint of the feeding task (paper §2.6)."""

    name: str  # waypoint name, sent in every trajectory and status
    position: Vec3  # m, spoon tip in the robot base frame
    rpy: Vec3  # rad, tool roll, pitch, yaw (R = Rz·Ry·Rx); (0, 0, 0) = level, pointing at the person
    phase: str  # paper Table 1 phase: transport, approach, contact or retract
    mode: str  # ptp or lin (hybrid strategy)
    seed: str  # [ik.seeds] name for a ptp target (paper §2.3)
    frame: str = "base"  # base: fixed in the robot's frame; mouth: the pose for the person at rest, carried along
    # with the perceived mouth at run time (services/planner/mouth.py; issue 13)


@dataclass(frozen=True, slots=True)
class PhaseLimit:
    """Motion limits of one phase."""

    joint_velocity: float  # rad/s, every joint
    joint_acceleration: float  # rad/s², every joint
    tool_speed: float  # m/s, spoon tip speed
    joint_jerk: float = 0.0  # rad/s³, every joint: PTP segments timed time-optimally by Ruckig (0: one quintic)


@dataclass(frozen=True, slots=True)
class PhaseLimits:
    """Limits per phase of the paper's Table 1."""

    transport: PhaseLimit
    approach: PhaseLimit
    contact: PhaseLimit
    retract: PhaseLimit

    def of(self, phase: str) -> PhaseLimit:
        if phase not in TASK_PHASES:
            raise KeyError(phase)
        return getattr(self, phase)  # type: ignore[no-any-return]


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """The [planner] table."""

    strategy: str  # hybrid | joint | cartesian (paper §3.4); the CLI's --strategy overrides it
    max_step: float  # m, spacing of the tool poses on a LIN line (paper §2.4.2: 1 cm)
    max_rotation_step: float  # rad, largest orientation change between consecutive LIN poses
    jump_threshold: float  # rad, largest joint change allowed between consecutive LIN solutions
    ik_timeout: float  # s, solve budget per IK request (paper §2.3: 2 s)
    ik_reply_margin: float  # s, waited for a reply beyond ik_timeout before the IK service counts as gone
    goal_tolerance: float  # rad, every joint within this of the segment's last point counts as reached
    goal_time_tolerance: float  # s of sim time after a segment's end allowed to reach the goal
    stale_joint_states: float  # s of wall time without joint_states: the sim counts as dead
    fixed_duration: float  # s per segment, paper §3.1 (8-10 s); 0 = shortest within the limits
    min_duration: float  # s, shortest segment
    ptp_points: int  # trajectory points sent for a PTP segment
    time_margin: float  # dimensionless, durations are stretched by (1 + this) over the sampled limits
    abort_speed_scale: float  # dimensionless, the transport limits times this when returning home after an abort
    require_safety: bool  # refuse to start before a safety/status 'ok' was seen
    status_rate_hz: float  # Hz, planner/status heartbeat
    startup_timeout: float  # s of wall time --auto waits for joint_states and the IK service
    limits: PhaseLimits  # [planner.limits.<phase>]
    mouth: MouthConfig  # [planner.mouth]: following, waiting for and giving up on the perceived mouth
    waypoints: tuple[Waypoint, ...]  # [[planner.waypoints]], in order (paper §2.6)
    realtime_priority: int = 0  # SCHED_FIFO priority at start where permitted (common.cli.raise_priority); 0: none
    speed_scale_min: float = 0.5  # the slowest speed preference (planner/control set): limits times this..1
    mouth_distance_min: float = 0.01  # m, the nearest to the lips the person may ask the spoon to stop
    mouth_distance_max: float = 0.05  # m, the farthest

    def check(self) -> None:
        """Raise ConfigError naming the first bad value."""
        if self.strategy not in STRATEGIES:
            raise ConfigError(f"planner.strategy must be one of {list(STRATEGIES)}, got {self.strategy!r}")
        positive = (
            "max_step",
            "max_rotation_step",
            "jump_threshold",
            "ik_timeout",
            "ik_reply_margin",
            "goal_tolerance",
            "goal_time_tolerance",
            "stale_joint_states",
            "min_duration",
            "abort_speed_scale",
            "status_rate_hz",
            "startup_timeout",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"planner.{name} must be positive, got {getattr(self, name)!r}")
        if self.fixed_duration < 0 or self.time_margin < 0:
            raise ConfigError("planner.fixed_duration and planner.time_margin must be >= 0")
        if not 0 <= self.realtime_priority <= 99:
            raise ConfigError(f"planner.realtime_priority {self.realtime_priority} must be in 0..99 (0: none)")
        if not 0 < self.speed_scale_min <= 1:
            raise ConfigError(f"planner.speed_scale_min must be in (0, 1], got {self.speed_scale_min}")
        if not 0 < self.mouth_distance_min <= self.mouth_distance_max:
            raise ConfigError("planner.mouth_distance_min must be positive and at most planner.mouth_distance_max")
        if self.ptp_points < 2:
            raise ConfigError(f"planner.ptp_points must be at least 2, got {self.ptp_points}")
        if self.ik_timeout > 10.0:
            raise ConfigError(f"planner.ik_timeout must be at most 10 s (the IK service's cap), got {self.ik_timeout}")
        for phase in TASK_PHASES:
            lim = self.limits.of(phase)
            for f in dataclasses.fields(lim):
                if f.name == "joint_jerk" and lim.joint_jerk == 0:
                    continue  # the quintic
                if not getattr(lim, f.name) > 0:
                    raise ConfigError(f"planner.limits.{phase}.{f.name} must be positive")
            if lim.joint_velocity > math.pi:
                raise ConfigError(f"planner.limits.{phase}.joint_velocity exceeds the sim's 3.14 rad/s")
        if len(self.waypoints) < 2:
            raise ConfigError("planner.waypoints needs at least two waypoints")
        names = [w.name for w in self.waypoints]
        if len(set(names)) != len(names):
            raise ConfigError(f"planner.waypoints names must be unique, got {names}")
        for i, w in enumerate(self.waypoints):
            where = f"planner.waypoints[{i}] ({w.name})"
            if not w.name:
                raise ConfigError(f"planner.waypoints[{i}].name must not be empty")
            if w.phase not in TASK_PHASES or w.phase not in PHASES:
                raise ConfigError(f"{where}.phase must be one of {list(TASK_PHASES)}, got {w.phase!r}")
            if w.mode not in MODES:
                raise ConfigError(f"{where}.mode must be one of {list(MODES)}, got {w.mode!r}")
            if w.seed not in IK_SEED_NAMES:
                raise ConfigError(f"{where}.seed must be one of {list(IK_SEED_NAMES)}, got {w.seed!r}")
            if w.frame not in FRAMES:
                raise ConfigError(f"{where}.frame must be one of {list(FRAMES)}, got {w.frame!r}")
            if w.frame == "mouth" and w.mode != "lin":
                raise ConfigError(f"{where}: a waypoint in the mouth frame is reached along a line (mode lin)")
        for problem in self.mouth.check():
            raise ConfigError(f"planner.mouth.{problem}")

    def follows_mouth(self, index: int) -> bool:
        """Waypoint ``index`` moves with the perceived mouth: in the mouth frame, reached along a line (not the joint
        strategy), and not in the paper's fixed-duration setup, where it stays where it is for the person at rest."""
        return self.waypoints[index].frame == "mouth" and self.fixed_duration == 0.0 and self.mode_of(index) == "lin"

    def mode_of(self, index: int, strategy: str | None = None) -> str:
        """Motion mode of waypoint ``index`` under ``strategy`` (default: the configured one)."""
        s = strategy or self.strategy
        if s == "joint":
            return "ptp"
        if s == "cartesian":
            return "lin"
        return self.waypoints[index].mode

    def index_of(self, name: str) -> int:
        for i, w in enumerate(self.waypoints):
            if w.name == name:
                return i
        raise KeyError(name)


def load_planner_config(path: Path | str, *, strategy: str | None = None) -> PlannerConfig:
    """Read and check [planner]; ``strategy`` (from the CLI) overrides the configured one."""
    cfg = load_section(path, "planner", PlannerConfig)
    if strategy is not None:
        cfg = dataclasses.replace(cfg, strategy=strategy)
    cfg.check()
    return cfg
