"""The [ik] config table and the choice of seed for a request (paper §2.3, semantic seeding).

A request's seed is, in order: its explicit ``seed``; its ``seed_name`` looked
up in ``[ik.seeds]``; the latest ``robot/joint_states``; or, until one has
arrived, the configured ``default_seed``. The reply's ``seed_used`` says which.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from common.config import load_section
from common.errors import ConfigError, ValidationError
from common.messages import IK_MAX_TIMEOUT_MS, JOINT_NAMES, IkRequest, JointState
from services.ik.solver import SolverSettings

Vector = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class IkSeeds:
    """Named seeds, six joint positions each (rad); a new name is a new field here and in TOML."""

    home: tuple[float, ...]  # rad, folded start pose of the sim (paper §2.6 I)
    plate: tuple[float, ...]  # rad, spoon level above the plate, shoulder turned to the left (paper §2.3)
    mouth: tuple[float, ...]  # rad, spoon level in front of the mouth, wrist centred on the person (paper §2.3)

    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self))

    def get(self, name: str) -> tuple[float, ...]:
        if name not in self.names():
            raise KeyError(name)
        return tuple(getattr(self, name))


@dataclass(frozen=True, slots=True)
class IkConfig:
    """The service's [ik] table."""

    timeout_ms: float  # ms, solve budget of a request that gives none (paper §2.3: 2 s)
    default_seed: str  # name in [ik.seeds] used until a robot/joint_states has arrived
    solver: SolverSettings  # [ik.solver]: tolerances and numerical knobs
    seeds: IkSeeds  # [ik.seeds]
    realtime_priority: int = 0  # SCHED_FIFO priority where permitted (0: none), as the planner's that waits on it

    def check(self, lower: Vector, upper: Vector) -> None:
        """Raise ConfigError unless every value is usable with these joint limits (rad)."""
        if not 0 < self.timeout_ms <= IK_MAX_TIMEOUT_MS:
            raise ConfigError(f"ik.timeout_ms must be in (0, {IK_MAX_TIMEOUT_MS:g}] ms, got {self.timeout_ms}")
        if not 0 <= self.realtime_priority <= 99:
            raise ConfigError(f"ik.realtime_priority must be in [0, 99], got {self.realtime_priority}")
        if self.default_seed not in self.seeds.names():
            raise ConfigError(
                f"ik.default_seed {self.default_seed!r} is not one of the [ik.seeds] {list(self.seeds.names())}"
            )
        for name in self.seeds.names():
            q = np.asarray(self.seeds.get(name), dtype=np.float64)
            if q.shape != (len(JOINT_NAMES),):
                raise ConfigError(f"ik.seeds.{name} needs {len(JOINT_NAMES)} joint positions, got {q.size}")
            if np.any(q < lower) or np.any(q > upper):
                raise ConfigError(
                    f"ik.seeds.{name} = {list(q)} rad is outside the joint limits {list(lower)}..{list(upper)}"
                )


def load_ik_config(path: Path | str) -> IkConfig:
    """Read [ik], [ik.solver] and [ik.seeds] (unchecked against the model: see IkConfig.check)."""
    return load_section(path, "ik", IkConfig)


def choose_seed(
    request: IkRequest,
    *,
    latest: JointState | None,
    config: IkConfig,
    lower: Vector,
    upper: Vector,
) -> tuple[Vector, str]:
    """The seed (6,) rad for ``request`` and how it was chosen (the reply's ``seed_used``).

    Raises ValidationError for an explicit seed outside the joint limits or an
    unknown seed name: the request is wrong, not the robot. A measured joint
    state a hair outside the limits is clamped into them (not wrapped: the
    solution must stay near where the arm really is).
    """
    if request.seed is not None:
        q = np.asarray(request.seed, dtype=np.float64)
        for i, (v, lo, hi) in enumerate(zip(q, lower, upper, strict=True)):
            if not lo <= v <= hi:
                expected = f"{JOINT_NAMES[i]} within [{lo:g}, {hi:g}] rad"
                raise ValidationError(IkRequest.TYPE, f"seed[{i}]", expected, float(v))
        return q, "explicit"
    if request.seed_name:
        name = request.seed_name
        if name not in config.seeds.names():
            expected = f"one of {list(config.seeds.names())} or ''"
            raise ValidationError(IkRequest.TYPE, "seed_name", expected, name)
        return np.asarray(config.seeds.get(name), dtype=np.float64), f"named:{name}"
    if latest is not None:
        measured = np.asarray(latest.position, dtype=np.float64)
        return np.clip(measured, lower, upper), "joint_states"
    name = config.default_seed
    seed = np.asarray(config.seeds.get(name), dtype=np.float64)
    return seed, f"default:{name} (no robot/joint_states yet)"
