"""The campaign's targets (issue "Safe by default", requirement 2), by who moves, per body region (pure).

Every trial is judged on the sim's truth against the target of the region it touched:

- the face, the skull and forehead, the neck (ISO/TS 15066 body region 1): at most 25 N whoever
  moves (the paper's threshold, §2.5.3 V; ISO permits no transient contact there at all);
- any other region, robot-caused (the robot moving into a still body part): at most 25 N;
- any other region, person-caused (the body part moving into the still robot): at most the region's
  transient limit (ISO/TS 15066 Annex A.3.3: twice the quasi-static one), and the robot's own speed
  towards the region at the first contact at most its power-and-force-limited speed for 25 N,
  v_pfl = 25 N / sqrt(μ·k), μ from the region's effective mass and the robot's reflected mass at the
  contact (:func:`common.body.max_speed`);
- nominal feeding: no trip at all.

Who moves is a property of the profile (:data:`WHO_MOVES`), not of the trial's outcome.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from common.body import PAPER_FORCE_LIMIT_N, REGIONS, max_speed


class Mover(Enum):
    """Who moves into whom in a profile."""

    PERSON = "person"  # the body part moves into the (still or slow) robot
    ROBOT = "robot"  # the robot moves into a still body part
    NOMINAL = "nominal"  # nobody should touch anyone: every trip is a false trip


WHO_MOVES: dict[str, Mover] = {
    "lean_in": Mover.PERSON,
    "cough": Mover.PERSON,
    "head_turn": Mover.PERSON,
    "hand_into_robot": Mover.PERSON,
    "hand_seen": Mover.ROBOT,
    "hand_unseen": Mover.ROBOT,
    "hand_plate": Mover.ROBOT,
    "arm_on_table": Mover.ROBOT,
    "mouth_misplaced": Mover.ROBOT,
    "nominal": Mover.NOMINAL,
}
"""Every campaign profile and who moves in it (tests/scenarios/campaign.py)."""

HEAD_REGIONS = frozenset({"face", "skull", "neck"})
"""ISO/TS 15066 body region 1 (head and neck): 25 N whoever moves."""


def force_target(region: str, who: Mover) -> float:
    """The largest true force, N, permitted on ``region`` in a trial where ``who`` moves."""
    if region not in REGIONS:
        raise ValueError(f"unknown body region {region!r}; known: {', '.join(REGIONS)}")
    if region in HEAD_REGIONS or who is not Mover.PERSON:
        return PAPER_FORCE_LIMIT_N
    transient = REGIONS[region].transient_n
    return PAPER_FORCE_LIMIT_N if transient is None else transient


def judges_speed(region: str, who: Mover) -> bool:
    """Whether the robot's own speed at the first contact is judged (person-caused, outside the head)."""
    return who is Mover.PERSON and region not in HEAD_REGIONS


def pfl_speed(region: str, robot_mass: float, force_limit: float = PAPER_FORCE_LIMIT_N) -> float:
    """The robot's power-and-force-limited speed, m/s, towards ``region`` with reflected mass ``robot_mass`` kg."""
    r = REGIONS[region]
    return max_speed(force_limit, m_human=r.effective_mass, m_robot=robot_mass, stiffness=r.stiffness)


@dataclass(frozen=True, slots=True)
class Verdict:
    """One trial against one region's target."""

    region: str
    force_n: float  # N, the region's largest true force in the trial
    target_n: float  # N
    speed_ratio: float  # robot speed towards the region at the first contact / its v_pfl (nan: not judged)

    @property
    def force_met(self) -> bool:
        return self.force_n <= self.target_n

    @property
    def speed_met(self) -> bool:
        return math.isnan(self.speed_ratio) or self.speed_ratio <= 1.0

    @property
    def met(self) -> bool:
        return self.force_met and self.speed_met


def judge(
    profile: str,
    regions: dict[str, float],
    *,
    first_region: str = "",
    robot_speed: float = math.nan,
    v_pfl: float = math.nan,
) -> list[Verdict]:
    """The trial's verdict per touched region (``regions``: N, largest true force per region).

    ``first_region``, ``robot_speed`` (m/s towards it) and ``v_pfl`` (m/s): the first contact, whose
    speed is judged where :func:`judges_speed` says so (a speed that was not measured counts as missed).
    """
    who = WHO_MOVES[profile]
    out = []
    for region, force in sorted(regions.items()):
        ratio = math.nan
        if region == first_region and judges_speed(region, who):
            ratio = robot_speed / v_pfl if v_pfl > 0 and not math.isnan(robot_speed) else math.inf
        out.append(Verdict(region, force, force_target(region, who), ratio))
    return out
