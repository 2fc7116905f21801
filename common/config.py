"""Configuration: TOML (stdlib ``tomllib``) into frozen dataclasses, checked on load.

Every field has a unit and a one-line comment; the TOML file carries the
paper's values with their section numbers. Overrides come from the CLI layer
only (``dataclasses.replace``), never from the environment.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from common.body import REGIONS
from common.errors import ConfigError
from common.messages import HEAD_MOTIONS

COMPLIANT_OMEGA_DT = 1.2
"""Largest ω·dt of the compliant spoon on the stiffest region (stable below 2; ~20 % over-shoot at 1.2)."""

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "config" / "feeding.toml"

T = TypeVar("T")

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Pedestal:
    half_size: Vec2  # m, x/y half extents of the column under the robot base


@dataclass(frozen=True, slots=True)
class Table:
    center: Vec2  # m, x/y of the top's centre
    half_size: Vec2  # m, x/y half extents of the top
    top_z: float  # m, height of the top surface
    thickness: float  # m


@dataclass(frozen=True, slots=True)
class Plate:
    center: Vec2  # m, x/y
    radius: float  # m
    height: float  # m


@dataclass(frozen=True, slots=True)
class Chair:
    seat_center: Vec2  # m
    seat_half_size: Vec2  # m
    seat_top_z: float  # m
    seat_thickness: float  # m
    backrest_x: float  # m, front face of the backrest
    backrest_thickness: float  # m
    backrest_height: float  # m above the seat top


@dataclass(frozen=True, slots=True)
class Person:
    distance: float  # m, torso/head centre x from the robot base (paper §2.1: 0.72)
    torso_size: Vec3  # m, depth, width, height (paper §2.7)
    head_radius: float  # m (paper §2.7: 0.15)
    neck_gap: float  # m, torso top to head sphere bottom
    arm_radius: float  # m
    upper_arm_length: float  # m
    forearm_length: float  # m
    safety_radius: float  # m, safety sphere around the head centre (paper §2.7: 0.22)


@dataclass(frozen=True, slots=True)
class Neck:
    stiffness: float  # N/m of each slide, at the face
    damping: float  # N·s/m
    range: float  # m, +- travel
    yaw_stiffness: float  # N·m/rad of the head's turn about z
    yaw_damping: float  # N·m·s/rad
    yaw_range: float  # rad, +- turn
    pitch_range: float = 0.5  # rad, +- nod (driven with the turn's stiffness and damping)


@dataclass(frozen=True, slots=True)
class Mount:
    """A body region's compliant mount: three sprung slides (the region's mass is ISO's, common.body)."""

    stiffness: float  # N/m of each slide
    damping_ratio: float  # dimensionless, of the slide's spring with the region's mass
    travel: float  # m, +- travel of each slide


@dataclass(frozen=True, slots=True)
class Mounts:
    torso: Mount  # the chest, against the backrest and the seat
    arm: Mount  # each upper arm and forearm
    hand: Mount  # each hand; the raised hand's mount hangs from its moving anchor


@dataclass(frozen=True, slots=True)
class Tissue:
    """The robot meets the person through linear tissue springs (ISO/TS 15066 Annex A, common.body)."""

    damping: float  # s/m, Hunt–Crossley damping: F = k·δ·(1 + damping·δ̇); 0 = the undamped ISO model


@dataclass(frozen=True, slots=True)
class Scene:
    floor_z: float  # m
    pedestal: Pedestal
    table: Table
    plate: Plate
    chair: Chair
    person: Person
    neck: Neck
    mounts: Mounts
    tissue: Tissue

    @property
    def torso_center(self) -> Vec3:
        """m, centre of the torso box."""
        p = self.person
        return (p.distance, 0.0, self.chair.seat_top_z + p.torso_size[2] / 2)

    @property
    def head_center(self) -> Vec3:
        """m, rest position of the head sphere's centre."""
        p = self.person
        z = self.chair.seat_top_z + p.torso_size[2] + p.neck_gap + p.head_radius
        return (p.distance, 0.0, z)


@dataclass(frozen=True, slots=True)
class Compliance:
    """The spoon's force-limited holder: a preloaded telescopic spring behind a breakaway coupling (docs/scene.md).

    The spoon slides back along its axis against the spring; past ``release_n`` along it, or
    ``lateral_release_n`` across it at the bowl, the coupling lets the spoon go. A hall sensor reads the
    slide's deflection and a switch the coupling (robot/holder); a release holds the arm.
    """

    enabled: bool = True  # false: the rigid spoon of the paper (CLI --rigid-spoon)
    moving_mass: float = 0.03  # kg, the spoon and its carriage that slide (part of tool.mass)
    stiffness: float = 500.0  # N/m, the holder's spring
    preload_n: float = 2.0  # N, the spring's force at rest on its stop: the spoon does not move below it
    damping_ratio: float = 0.5  # dimensionless, of the spring with the moving mass
    travel: float = 0.08  # m, how far the spoon can slide back
    release_n: float = 10.0  # N along the spoon: the breakaway coupling lets go (spring force at the release travel)
    lateral_release_n: float = 8.0  # N across the spoon at the bowl: the coupling's detent lets go
    sensor_noise: float = 0.00005  # m, std of the hall sensor's deflection reading
    rate_hz: float = 125.0  # Hz of sim time, robot/holder (deflection and the coupling's switch)


@dataclass(frozen=True, slots=True)
class Tool:
    holder_radius: float  # m
    holder_length: float  # m
    handle_radius: float  # m
    length: float  # m, flange to spoon tip along the flange z axis (the tool frame origin)
    bowl_half_size: Vec3  # m, bowl ellipsoid half axes: along, across, thickness
    mass: float  # kg, holder and spoon
    compliance: Compliance = Compliance()


@dataclass(frozen=True, slots=True)
class Imperfections:
    """Realistic differences between the sim and the safety service's model (issue #5); off by default."""

    enabled: bool = False  # apply them (CLI: feeding-sim --imperfect)
    effort_noise: float = 0.0  # N·m, std of white noise on the published joint efforts
    encoder_noise: float = 0.0  # rad, std of white noise on the published joint positions
    velocity_noise: float = 0.0  # rad/s, std of white noise on the published joint velocities
    friction: float = 0.0  # N·m, Coulomb friction (MuJoCo frictionloss) of every arm joint
    damping: float = 0.0  # N·m·s/rad, viscous friction of every arm joint
    payload_factor: float = 1.0  # the sim's spoon mass and inertia = this x the config's (the model keeps 1)
    seed: int = 0  # noise generator seed


@dataclass(frozen=True, slots=True)
class Lockstep:
    """Lockstep co-simulation (common/lockstep.py; feeding-sim --lockstep)."""

    period_s: float = (
        0.02  # s of sim time between two grid times (the safety heartbeat's period): a whole number of steps
    )
    timeout_s: float = 3.0  # s of wall time a consumer may take over one grid time before the sim holds the arm
    start_timeout_s: float = 60.0  # s of wall time the sim waits at start for the consumers it was told to expect


@dataclass(frozen=True, slots=True)
class Sim:
    timestep: float  # s, physics step
    publish_rate_hz: float  # Hz, robot/joint_states: a divisor of the physics rate 1/timestep
    status_rate_hz: float  # Hz, sim/status
    initial_positions: tuple[float, ...]  # rad, six joints
    velocity_limits: tuple[float, ...]  # rad/s, six joints
    position_margin: float  # rad kept inside the model's joint ranges
    start_tolerance: float  # rad, a first point at t=0 must be this close to the current state
    sample_checks_per_segment: int  # interpolated samples per segment checked against the limits
    feedforward: bool  # inverse-dynamics and velocity feed-forward on the servo
    safety_timeout_s: float = 0.2  # s of wall time without safety/status heartbeats before the sim holds
    require_safety: bool = True  # refuse motion until the trusted monitor says ok (CLI: --no-require-safety)
    nice: int = 0  # scheduling priority increment at start (negative: ahead of the other services), where permitted
    realtime_priority: int = 0  # SCHED_FIFO priority at 0 < --speed <= 1, where permitted; 0: nice only
    truth_rate_hz: float = 0.0  # Hz, sim/truth/* (contacts, head): a divisor of publish_rate_hz; 0: the same
    imperfections: Imperfections = Imperfections()
    head_motion: str = ""  # a scripted head motion played from the start (services/sim/head_motion.py; '' none)
    head_motion_seed: int = 0  # its parameters' seed
    lockstep: Lockstep = Lockstep()
    control_rate_hz: float = 500.0  # Hz, the controller: targets, commands once a period (divides 1/timestep)
    free_period_step: bool = True  # away from any contact a control period is one physics step (sim.timestep near one)
    stop_deceleration: float = 8.0  # rad/s², peak of a controlled stop (a person's stop, a planner's hold); 0: at once


@dataclass(frozen=True, slots=True)
class FeedingConfig:
    scene: Scene
    tool: Tool
    sim: Sim
    source: str = ""  # path it was loaded from


def _convert(tp: Any, value: Any, where: str) -> Any:  # noqa: C901
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return _build(tp, value, where)  # type: ignore[arg-type]
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _convert(members[0], value, where)
    raise ConfigError(f"{where}: unsupported config type {tp}")


def _build(cls: type[T], data: dict[str, Any], where: str) -> T:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            if f.default is dataclasses.MISSING:
                raise ConfigError(f"{where}: missing key {name!r}")
            continue
        kwargs[name] = _convert(hints[name], data[name], f"{where}.{name}" if where else name)
    return cls(**kwargs)


def _divides(rate: float, base: float) -> bool:
    """``base`` / ``rate`` is a whole number >= 1 (to 1e-6)."""
    n = base / rate
    return n >= 1 - 1e-9 and abs(n - round(n)) < 1e-6


def _check(cfg: FeedingConfig) -> None:
    s = cfg.sim
    if len(s.initial_positions) != 6 or len(s.velocity_limits) != 6:
        raise ConfigError("sim.initial_positions and sim.velocity_limits need 6 values each")
    if not 0.0001 <= s.timestep <= 0.01:
        raise ConfigError(f"sim.timestep {s.timestep} s is outside 0.1..10 ms")
    if s.publish_rate_hz <= 0 or s.publish_rate_hz > 1.0 / s.timestep:
        raise ConfigError(f"sim.publish_rate_hz must be in (0, {1.0 / s.timestep:g}] (one per physics step at most)")
    # The sim publishes on whole steps: a rate that does not divide the physics rate was rounded, silently, to
    # one that does (1000 Hz at 2 ms steps came out as 500 Hz).
    if not _divides(s.publish_rate_hz, 1.0 / s.timestep):
        raise ConfigError(
            f"sim.publish_rate_hz {s.publish_rate_hz:g} does not divide the physics rate {1.0 / s.timestep:g} Hz "
            "(1/timestep): the sim publishes every N steps; choose such a rate, or a smaller timestep"
        )
    if not _divides(s.control_rate_hz, 1.0 / s.timestep) or not _divides(s.publish_rate_hz, s.control_rate_hz):
        raise ConfigError(
            f"sim.control_rate_hz {s.control_rate_hz:g} must divide the physics rate {1.0 / s.timestep:g} Hz and be a "
            f"multiple of publish_rate_hz {s.publish_rate_hz:g} (the sim publishes at the end of a control period)"
        )
    if s.truth_rate_hz < 0 or (s.truth_rate_hz and not _divides(s.truth_rate_hz, s.publish_rate_hz)):
        raise ConfigError(
            f"sim.truth_rate_hz {s.truth_rate_hz:g} must divide publish_rate_hz {s.publish_rate_hz:g} "
            "(ground truth goes with every N-th joint state), or be 0 (with every one)"
        )
    if cfg.tool.compliance.enabled and not _divides(cfg.tool.compliance.rate_hz, s.publish_rate_hz):
        raise ConfigError(
            f"tool.compliance.rate_hz {cfg.tool.compliance.rate_hz:g} must divide sim.publish_rate_hz "
            f"{s.publish_rate_hz:g} (the holder's reading goes with every N-th joint state)"
        )
    if any(v <= 0 for v in s.velocity_limits):
        raise ConfigError("sim.velocity_limits must be positive")
    if s.stop_deceleration < 0:
        raise ConfigError(f"sim.stop_deceleration {s.stop_deceleration:g} must be >= 0 (0: every hold at once)")
    if not 0 <= s.realtime_priority <= 99:
        raise ConfigError(f"sim.realtime_priority {s.realtime_priority} must be in 0..99 (SCHED_FIFO; 0: none)")
    if s.safety_timeout_s <= 0 or s.imperfections.payload_factor <= 0:
        raise ConfigError("sim.safety_timeout_s and sim.imperfections.payload_factor must be positive")
    imp = s.imperfections
    if min(imp.effort_noise, imp.encoder_noise, imp.velocity_noise, imp.friction, imp.damping) < 0:
        raise ConfigError("sim.imperfections: noise, friction and damping must be >= 0")
    if s.start_tolerance <= 0 or s.sample_checks_per_segment < 1:
        raise ConfigError("sim.start_tolerance must be > 0 and sim.sample_checks_per_segment >= 1")
    ls = s.lockstep
    truth_period = 1.0 / (s.truth_rate_hz or s.publish_rate_hz)
    if ls.timeout_s <= 0 or ls.start_timeout_s <= 0 or not _divides(1.0 / ls.period_s, 1.0 / truth_period):
        raise ConfigError(
            f"sim.lockstep: period_s {ls.period_s:g} must be a whole number of ground-truth periods "
            f"({truth_period:g} s, so every grid time has a joint state and a truth), timeouts positive"
        )
    if s.head_motion and s.head_motion not in HEAD_MOTIONS:
        raise ConfigError(f"sim.head_motion must be '' or one of {list(HEAD_MOTIONS)}, got {s.head_motion!r}")
    for name in ("head_radius", "safety_radius", "arm_radius"):
        if getattr(cfg.scene.person, name) <= 0:
            raise ConfigError(f"scene.person.{name} must be positive")
    if cfg.scene.neck.stiffness <= 0:
        raise ConfigError("scene.neck.stiffness must be positive")
    for name in ("torso", "arm", "hand"):
        mount = getattr(cfg.scene.mounts, name)
        if mount.stiffness <= 0 or mount.damping_ratio < 0 or mount.travel <= 0:
            raise ConfigError(f"scene.mounts.{name}: stiffness and travel must be positive, damping_ratio >= 0")
    if cfg.scene.tissue.damping < 0:
        raise ConfigError("scene.tissue.damping must be >= 0")
    if cfg.tool.length <= cfg.tool.holder_length:
        raise ConfigError("tool.length must exceed tool.holder_length")
    c = cfg.tool.compliance
    if (
        min(c.moving_mass, c.stiffness, c.travel, c.rate_hz, c.lateral_release_n) <= 0
        or min(c.preload_n, c.damping_ratio, c.sensor_noise) < 0
    ):
        raise ConfigError(
            "tool.compliance: moving_mass, stiffness, travel, rate_hz and lateral_release_n must be "
            "positive, preload_n, damping_ratio and sensor_noise >= 0"
        )
    if not c.preload_n < c.release_n <= c.preload_n + c.stiffness * c.travel:
        raise ConfigError(
            f"tool.compliance.release_n must lie between the preload ({c.preload_n:g} N) and the spring's force at "
            f"full travel ({c.preload_n + c.stiffness * c.travel:g} N), got {c.release_n:g} N"
        )
    if c.moving_mass >= cfg.tool.mass:
        raise ConfigError("tool.compliance.moving_mass must be less than tool.mass (the holder stays on the flange)")
    if c.enabled:
        # The tissue springs are explicit in time: the light spoon on the stiffest region must stay
        # well inside the step's stability limit (omega*dt < 2; docs/scene.md).
        omega = math.sqrt(max(r.stiffness for r in REGIONS.values()) / c.moving_mass)
        if omega * s.timestep > COMPLIANT_OMEGA_DT:
            raise ConfigError(
                f"tool.compliance: a {c.moving_mass * 1000:.0f} g spoon on 150 N/mm needs sim.timestep <= "
                f"{COMPLIANT_OMEGA_DT / omega * 1000:.2f} ms (got {s.timestep * 1000:g} ms): lower sim.timestep, "
                "or use --rigid-spoon"
            )


def _read(path: Path | str) -> dict[str, Any]:
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ConfigError(f"config file {p} not found; pass --config PATH") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {p} is not valid TOML: {exc}") from exc


_SHARED_SECTIONS = ("scene", "tool", "sim")


def load_config(path: Path | str = DEFAULT_CONFIG) -> FeedingConfig:
    """Load and check the shared sections (scene, tool, sim); raises ConfigError naming the bad key.

    Service-specific sections (``[ik]``, ``[planner]``, ...) are read by their
    services with :func:`load_section`.
    """
    data = _read(path)
    shared = {k: data[k] for k in _SHARED_SECTIONS if k in data}
    cfg = _build(FeedingConfig, {**shared, "source": str(path)}, "")
    _check(cfg)
    return cfg


def load_section(path: Path | str, name: str, cls: type[T]) -> T:
    """Load the TOML table ``[name]`` into dataclass ``cls`` (checked like the shared ones)."""
    data = _read(path)
    if name not in data:
        raise ConfigError(f"config file {path} has no [{name}] section")
    return _build(cls, data[name], name)


def with_rigid_spoon(cfg: FeedingConfig) -> FeedingConfig:
    """``cfg`` with the paper's rigid spoon instead of the force-limited holder (CLI ``--rigid-spoon``).

    The physics step stays the default's, so the two holders compare on the same step.
    """
    c = dataclasses.replace(cfg.tool.compliance, enabled=False)
    out = dataclasses.replace(cfg, tool=dataclasses.replace(cfg.tool, compliance=c))
    _check(out)
    return out
