"""The scenarios, as small data: where the arm starts, what it is commanded, what the scene does.

The named joint configurations below (the paper's §2.6 sequence: [ik.seeds] plate and mouth, the
sim's home) are the scenarios' and bench/tracking.py's, checked against the scene by the scenario tests.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from common.messages import JointTrajectory

if TYPE_CHECKING:
    from services.sim.physics import SimWorld

# Named joint configurations used below (rad, UR order).
HOME = (-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)
ABOVE_PLATE = (-2.034, -0.978, 2.114, -1.136, -3.605, 1.571)
NEAR_PERSON = (-3.876, -2.064, 2.533, -0.470, -5.447, 1.571)
AT_MOUTH = (-3.7073, -1.8555, 2.4236, -0.568, -5.2781, 1.5708)
SAFE_HEIGHT = (-2.034, -1.25, 1.9, -0.65, -3.605, 1.571)
INTO_FACE = (-3.6048, -1.6957, 2.3054, -0.6103, -5.1758, 1.5705)  # tip at (0.60, 0, 0.26): 3 cm into the face


@dataclass(frozen=True, slots=True)
class Move:
    """One commanded segment: go to ``positions`` in ``duration`` s, in ``phase``."""

    name: str
    phase: str
    duration: float  # s
    positions: tuple[float, ...] = ()  # rad; empty: computed by the runner (``down_m``)
    down_m: float = 0.0  # m: instead of positions, move the tool straight down this far (scenario c)


class SceneScript(Protocol):
    """What the scene does, step by step (the person campaign's head and hand): called before every physics step."""

    def step(self, world: SimWorld, t: float) -> None:
        """Drive the scene at sim time ``t`` s (set_head_offset, set_head_yaw, set_hand) and measure it."""


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    doc: str
    start: tuple[float, ...]  # rad, the arm's initial configuration
    moves: tuple[Move, ...]
    contact_group: str  # person | table: which ground-truth force counts as "the collision"
    expect_contact: bool  # False: a no-contact trial (a trip there is a false trip); True: a real threat
    duration: float  # s of sim time to run
    head_lean: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, head displacement at the end of the lean
    head_lean_start: float = 0.0  # s of sim time the lean starts
    head_speed: float = 0.06  # m/s of the lean (field notes: 0.06 m/s)
    hand_at_fraction: float = -1.0  # place the hand on the commanded tool path at this fraction of move 0 (<0: none)
    hand_tracked: bool = True  # the camera (perception) sees the hand; False: a blind contact
    nominal: bool = False  # a nominal cycle: every trip is a false trip
    tags: tuple[str, ...] = field(default=())
    # Pre-planned trajectories (the planner's cycle), commanded one after the other after the moves,
    # each segment_gap s after the previous one's end (the planner's goal check); empty: none.
    segments: tuple[JointTrajectory, ...] = ()
    segment_start: float = -1.0  # s of sim time the first segment is commanded (<0: right after the moves)
    segment_gap: float = 0.2  # s between a segment's end and the next one's command
    script: SceneScript | None = None  # called before every physics step (None: the scene does nothing)


HAND_ACROSS = Scenario(
    name="hand_across",
    doc="(b) a hand across the plate-to-mouth line while the spoon travels it (seen by the tracker)",
    start=ABOVE_PLATE,
    moves=(Move("near_person", "approach", 6.0, NEAR_PERSON),),
    contact_group="person",
    expect_contact=True,
    duration=7.0,
    hand_at_fraction=0.55,
)

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="lean_in",
            doc="(a) the spoon waits at the mouth and the head leans into it at 0.06 m/s",
            start=AT_MOUTH,
            moves=(Move("at_mouth", "contact", 0.5, AT_MOUTH),),
            contact_group="person",
            expect_contact=True,
            duration=2.5,
            head_lean=(-0.04, 0.0, 0.0),
            head_lean_start=0.3,
        ),
        HAND_ACROSS,
        dataclasses.replace(
            HAND_ACROSS,
            name="hand_unseen",
            doc="(b') the same hand, missed by the tracker: only the contact estimators can act",
            hand_tracked=False,
        ),
        Scenario(
            name="table_hit",
            doc="(c) a waypoint edited 10 cm too low: the spoon is driven into the plate and table",
            start=ABOVE_PLATE,
            moves=(Move("edited_low", "transport", 2.0, down_m=0.10),),
            contact_group="table",
            expect_contact=True,
            duration=3.0,
        ),
        Scenario(
            name="too_fast_to_face",
            doc="(e) the approach edited 3 cm into the face, in 4 s: the spoon reaches the face at ~0.18 m/s",
            start=ABOVE_PLATE,
            moves=(Move("into_face", "approach", 4.0, INTO_FACE),),
            contact_group="person",
            expect_contact=True,
            duration=5.0,
        ),
        Scenario(
            name="large_initial_error",
            doc="(d) paper §3.3: a large reconfiguration from home straight to the person (no contact)",
            start=HOME,
            moves=(Move("near_person", "approach", 6.0, NEAR_PERSON),),
            contact_group="person",
            expect_contact=False,
            duration=7.0,
        ),
        Scenario(
            name="nominal",
            doc="a nominal feeding cycle (the demo's waypoints): every trip is a false trip",
            start=HOME,
            moves=(
                Move("above_plate", "transport", 6.0, ABOVE_PLATE),
                Move("near_person", "approach", 6.0, NEAR_PERSON),
                Move("at_mouth", "contact", 3.0, AT_MOUTH),
                Move("retract", "retract", 3.0, NEAR_PERSON),
                Move("safe_height", "transport", 5.0, SAFE_HEIGHT),
                Move("home", "transport", 5.0, HOME),
            ),
            contact_group="person",
            expect_contact=False,
            duration=28.5,
            nominal=True,
        ),
    )
}
