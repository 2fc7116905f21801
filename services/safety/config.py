"""The ``[safety]`` configuration: estimators, thresholds, fail-safe timings (see config/feeding.toml)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from common.config import load_config, load_section
from common.errors import ConfigError

ESTIMATORS: tuple[str, ...] = ("paper", "tracking", "momentum")
REACTIONS: tuple[str, ...] = ("hold", "retract")


@dataclass(frozen=True, slots=True)
class PhaseGains:
    """Dimensionless stiffness scale per task phase (paper §2.5.2, Table 1)."""

    none: float  # phase not given
    transport: float  # paper Table 1: Home/Transport 0.3
    approach: float  # paper Table 1: 0.8
    contact: float  # paper Table 1: 0.5 (also inside the safety sphere, paper §2.7)
    retract: float  # paper Table 1: 0.6
    hold: float  # the arm is held

    def for_phase(self, phase: str) -> float:
        return float(getattr(self, phase))


@dataclass(frozen=True, slots=True)
class PaperEstimatorConfig:
    stiffness: tuple[float, float, float]  # N/m, diagonal of K (paper §2.5.1: 100, 100, 100)
    gains: PhaseGains
    rate_hz: float  # Hz, sampling rate on sim time (paper §2.5.3: 10 Hz); 0 = every joint_states
    window: int  # samples of the rolling mean (paper §2.5.3: 8)
    threshold_n: float  # N (paper §2.5.3: 25 N)


@dataclass(frozen=True, slots=True)
class TrackingEstimatorConfig:
    stiffness: float  # N/m, isotropic, the arm's effective Cartesian stiffness at the spoon
    reference_slack_s: (
        float  # s: the nearest of x_ref(t - slack), x_ref(t), x_ref(t + slack) is the target (one-step timing)
    )
    gains: PhaseGains
    rate_hz: float  # Hz on sim time; 0 = every joint_states
    window: int  # samples of the rolling mean
    threshold_n: float  # N


@dataclass(frozen=True, slots=True)
class MomentumEstimatorConfig:
    observer_gain: float  # 1/s, K_O of the residual (time constant 1/K_O)
    gains: PhaseGains
    window: int  # samples of the rolling mean of the tool force
    threshold_n: float  # N
    startup_s: float  # s of sim time after (re)start the residual is not compared (transient)
    max_gap_s: float  # s of sim time between joint_states beyond which the observer restarts
    damping: float  # dimensionless damping of the Jacobian pseudo-inverse (tool force mapping)


@dataclass(frozen=True, slots=True)
class RetractConfig:
    """The reaction near the face (services/safety/reaction.py, docs/safety.md "The reaction")."""

    distance: float  # m of one retract, away from the head
    contact_speed: float  # m/s, least pace of a retract after a contact near the face
    head_speed: float  # m/s, least pace of a retract from a head closing in (it must not catch the spoon)
    max_speed: float  # m/s, the cap of any retract's pace
    max_acceleration: float  # m/s², the tip's peak acceleration in a retract (the sim's cubic from rest: 6·d/T²)
    outpace: float  # the pace is this multiple of the head's closing speed
    max_total: float  # m: no retract takes the spoon further than this from where the reaction began
    blocked_n: float  # N of estimated contact force against the retract's motion that stops it (it hit something)
    pushed_n: float  # N of contact force along the retract's motion (the head pushing the spoon) that speeds it up
    clearance: float  # m the retract line keeps from the table, the plate, the chair and the person's body


@dataclass(frozen=True, slots=True)
class ProximityConfig:
    """The person guard (services/safety/proximity.py): act on the tracked head and hand before contact."""

    enabled: bool  # False: contact estimators only (the paper's static-head assumption)
    closing_speed: float  # m/s: slower closing is not a threat (tracker noise, breathing)
    head_horizon_s: float  # s: react when the head would reach the spoon within this time
    head_margin: float  # m added to the head's reach
    stop_time_s: float  # s, T_r + T_s of ISO/TS 15066 SSM: monitor period + transport + stopping
    hand_margin: float  # m, C of ISO/TS 15066 SSM (intrusion distance and tracker uncertainty)
    filter_alpha: float  # alpha-beta filter position gain per frame (dimensionless, 0..1)
    filter_beta: float  # alpha-beta filter velocity gain per frame (dimensionless, 0..2)
    settle_frames: int  # samples a (re)started track takes before its velocity counts (before: read as still)
    latency_s: float  # s, the perception latency assumed (capture to arrival); the track's age allows for it
    frame_rate_hz: float  # Hz, the perception frame rate assumed
    lost_after_frames: int  # frames missed in a row (beyond the latency) after which a track is lost
    reach: float  # m from the perceived head centre to the spoon within which the arm is within reach of the person
    silent_after_frames: int  # frames missed in a row after which a moving arm within reach holds (perception silent)

    @property
    def track_timeout_s(self) -> float:
        """s of sim time from a track's newest capture: older, it is lost (inside the safety sphere: a trip).

        The assumed latency, ``lost_after_frames`` frame periods, and half a period of slack for the
        capture times' jitter on the sim's steps."""
        return self.latency_s + (self.lost_after_frames + 0.5) / self.frame_rate_hz

    @property
    def silence_timeout_s(self) -> float:
        """s of sim time from the head track's newest capture: older, an arm moving within ``reach`` of the person
        holds (perception silent). The latency, ``silent_after_frames`` frame periods and half a period of slack,
        as :attr:`track_timeout_s`."""
        return self.latency_s + (self.silent_after_frames + 0.5) / self.frame_rate_hz


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    estimators: tuple[str, ...]  # active estimators; trip if any trips
    reaction: str  # hold | retract (retract only inside the safety sphere)
    stale_after_s: float  # s of wall time: joint_states older than this -> hold + fault
    hang_gap_s: float  # s of wall time: a heartbeat timer gap this long means we were stopped -> fault
    heartbeat_hz: float  # Hz of wall time of safety/status
    startup_s: float  # s of wall time reported as fault after start, so the sim sees fault -> ok
    still_velocity: float  # rad/s: reset needs every joint slower than this
    reset_fraction: float  # reset needs every filtered estimate below this fraction of its threshold
    nice: int  # scheduling priority increment at start (negative: ahead of the other services), where permitted
    realtime_priority: int  # SCHED_FIFO priority at start where permitted (common.cli.raise_priority); 0: nice only
    speed_check: bool  # judge approach speeds against the body-model limit ([speed_limits], services/safety/speed.py)
    paper: PaperEstimatorConfig
    tracking: TrackingEstimatorConfig
    momentum: MomentumEstimatorConfig
    retract: RetractConfig
    proximity: ProximityConfig
    safety_radius: float = (
        0.0  # m, the safety sphere around the head centre: [scene.person] safety_radius (load_safety_config)
    )
    holder_stale_s: float = 0.1  # s of sim time: a spoon holder signal older than this -> hold + fault
    holder_trip_n: float = 2.5  # N, the holder's sensed push on the spoon (past its 2 N preload) that is a contact


def check_safety_config(cfg: SafetyConfig) -> SafetyConfig:
    if not cfg.estimators:
        raise ConfigError("safety.estimators must name at least one of " + ", ".join(ESTIMATORS))
    for e in cfg.estimators:
        if e not in ESTIMATORS:
            raise ConfigError(f"safety.estimators: unknown {e!r}; known: {', '.join(ESTIMATORS)}")
    if cfg.reaction not in REACTIONS:
        raise ConfigError(f"safety.reaction must be one of {', '.join(REACTIONS)}, not {cfg.reaction!r}")
    if cfg.heartbeat_hz < 20.0:
        raise ConfigError(f"safety.heartbeat_hz {cfg.heartbeat_hz} must be >= 20 (the sim's watchdog needs it)")
    if min(cfg.stale_after_s, cfg.hang_gap_s, cfg.holder_stale_s, cfg.holder_trip_n) <= 0:
        raise ConfigError("safety.stale_after_s, hang_gap_s, holder_stale_s and holder_trip_n must be positive")
    if not 0 <= cfg.realtime_priority <= 99:
        raise ConfigError(f"safety.realtime_priority {cfg.realtime_priority} must be in 0..99 (SCHED_FIFO; 0: none)")
    for name in ("paper", "tracking", "momentum"):
        sub = getattr(cfg, name)
        if sub.window < 1 or sub.threshold_n <= 0:
            raise ConfigError(f"safety.{name}: window must be >= 1 and threshold_n > 0")
    if cfg.momentum.observer_gain <= 0:
        raise ConfigError("safety.momentum.observer_gain must be positive")
    r = cfg.retract
    if r.distance < 0 or min(r.contact_speed, r.head_speed) <= 0 or r.max_speed < max(r.contact_speed, r.head_speed):
        raise ConfigError("safety.retract: distance >= 0, speeds > 0 and max_speed >= contact_speed, head_speed")
    if min(r.max_acceleration, r.outpace, r.blocked_n, r.pushed_n) <= 0 or r.max_total < r.distance or r.clearance < 0:
        raise ConfigError(
            "safety.retract: max_acceleration, outpace, blocked_n, pushed_n > 0; max_total >= distance; clearance >= 0"
        )
    px = cfg.proximity
    if min(px.closing_speed, px.head_horizon_s, px.head_margin, px.stop_time_s, px.hand_margin) < 0:
        raise ConfigError("safety.proximity: speeds, times and margins must be >= 0")
    if not (0.0 < px.filter_alpha <= 1.0 and 0.0 < px.filter_beta < 4.0 - 2.0 * px.filter_alpha):
        raise ConfigError(
            f"safety.proximity: filter_alpha {px.filter_alpha} must be in (0, 1] and filter_beta {px.filter_beta} "
            "in (0, 4 - 2·alpha) (a stable alpha-beta filter)"
        )
    if px.latency_s < 0 or px.frame_rate_hz <= 0 or px.lost_after_frames < 1 or px.settle_frames < 1:
        raise ConfigError(
            "safety.proximity: latency_s >= 0, frame_rate_hz > 0, lost_after_frames >= 1 and settle_frames >= 1"
        )
    if px.reach < cfg.safety_radius or px.silent_after_frames < 1:
        raise ConfigError(
            f"safety.proximity: reach {px.reach} m must be >= the safety sphere's {cfg.safety_radius} m and "
            f"silent_after_frames {px.silent_after_frames} >= 1"
        )
    return cfg


def without_person_guard(cfg: SafetyConfig) -> SafetyConfig:
    """The configuration with the person guard off: contact estimators only (``--no-person-guard``)."""
    return dataclasses.replace(cfg, proximity=dataclasses.replace(cfg.proximity, enabled=False))


def paper_monitor(cfg: SafetyConfig) -> SafetyConfig:
    """The paper's monitor exactly (§2.5, ``--paper``): its estimator alone, hold, static head, no speed check, no
    trip on the holder's sensed push (a released spoon still holds: that is the robot's own safety input)."""
    return dataclasses.replace(
        without_person_guard(cfg), estimators=("paper",), reaction="hold", speed_check=False, holder_trip_n=math.inf
    )


def load_safety_config(path: Path | str) -> SafetyConfig:
    """The [safety] table, with the safety sphere of the scene's person ([scene.person] safety_radius: one place)."""
    cfg = load_section(path, "safety", SafetyConfig)
    return check_safety_config(dataclasses.replace(cfg, safety_radius=load_config(path).scene.person.safety_radius))
