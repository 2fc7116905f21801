"""The person-safety campaign (issue "Safe by default", requirements 2 and 6): seeded randomised trials per
profile, in process.

Each trial is data (a :class:`Trial`: which planned segments run, what the person's head and
hand do and when, the parameters drawn), generated from ``numpy.random.default_rng(seed)``
and run through :func:`tests.scenarios.runner.run` with the sim's imperfections on (each
trial its own noise seed, for the sim and for the camera stand-in). The arm executes the
paper's feeding cycle as the planner plans it (planned once per process, cached); the person is
scripted with the same commands ``sim/scene`` takes (:class:`SceneEvent`), so a trial can be
replayed over the bus. The monitor sees the person only through the perception stand-in
(services/perception: 30 Hz, 60 ms late, noisy, with dropouts); the sim's truth (forces per
body region, the first contact: tests/scenarios/first_contact.py) is for judging only, against
the targets of tests/scenarios/targets.py by who moves.

Profiles (the issue's ranges; speeds of the head are the *actual* peak head speed, see
:func:`commanded_head_speed`), person-caused:

- ``lean_in``: the spoon comes to the mouth and waits; the head leans 4-8 cm into it at 0.02-0.3 m/s.
- ``cough``: the same spoon; the head jerks 2-10 cm forward at 0.2-0.5 m/s and back (a 1 N/mm neck
  cannot move 2-3 cm at 0.5 m/s: the reached speed is measured and shown).
- ``head_turn``: the head turns 46-80° away during the approach (no contact expected).
- ``hand_into_robot``: the arm holds still at a random point of the cycle (any segment, where the
  hand can reach the spoon) and the right hand moves into the spoon at 0.2-0.5 m/s, tracked or not.

Robot-caused (the robot moving into a still body part):

- ``hand_seen`` / ``hand_unseen``: the right hand raised onto the planned path at a random point
  of a segment of each phase in turn (transport, approach, contact, retract), tracked or not. Every
  still hand goes to its place and settles (0.3-1.0 s) while the arm waits clear of it and of its way
  there (a segment earlier where the spoon would wait in it: at_mouth), then the arm moves into it.
- ``hand_plate``: the hand held over the plate (tracked or not) while the spoon goes down to scoop.
- ``arm_on_table``: the person's arm resting on the table where the spoon goes down to the plate and
  rises off it (tracked or not). The sim's only movable limb is the right hand (a 0.6 kg capsule
  with the wrist, r 4.5 cm, 27 cm long, along y): it is laid on the table or the plate top as the
  resting forearm; its region is therefore ``hand``. Person geoms have no MuJoCo contact, so the
  table does not clamp it: it yields on its 300 N/m mount.
- ``mouth_misplaced``: the at_mouth waypoint planned 3 cm further into the face (+x); the seated
  head sits up to 1 cm off its rest.

And ``nominal``: the whole cycle, the head up to 1 cm off its rest: every trip is a false trip.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig, load_config, with_rigid_spoon
from common.impact import impact_model, load_speed_limits
from common.messages import JointTrajectory, SceneCommand
from common.model import build_robot_model
from common.scene import HAND_HALF_LENGTH, HAND_RADIUS, hand_rest
from services.ik.seeds import load_ik_config
from services.ik.solver import IkSolver
from services.perception.config import load_perception_config
from services.planner.collision import SceneChecker
from services.planner.path import PlanningError
from services.planner.segments import plan_segment, to_trajectory
from services.planner.task import PlannerConfig, load_planner_config
from services.safety.estimators import Kinematics
from services.safety.proximity import closest_points
from services.sim.outputs import Every
from services.sim.physics import SimWorld
from tests.scenarios.definitions import Move, Scenario
from tests.scenarios.first_contact import FirstContact, first_contact, pfl_at
from tests.scenarios.runner import CONTACT_ONSET_N, run
from tests.scenarios.targets import WHO_MOVES
from tools.local_ik import LocalIk

Array = npt.NDArray[np.float64]

PROFILES: tuple[str, ...] = (
    "lean_in",
    "cough",
    "hand_seen",
    "hand_unseen",
    "hand_plate",
    "head_turn",
    "mouth_misplaced",
    "nominal",
    "arm_on_table",
    "hand_into_robot",
)
THREATS = frozenset(PROFILES) - {"head_turn", "nominal"}  # a contact is possible without a stop
PHASES: tuple[str, ...] = ("transport", "approach", "contact", "retract")
MOUTH_SHIFT_M = 0.03  # m, mouth_misplaced: the at_mouth waypoint this much further into the face (+x)
SETTLE_S = 0.5  # s of sim time before the first segment (the seated posture settles)
TAIL_S = 1.0  # s of sim time run after the last thing that happens
HAND_REACH_CENTRE = (0.62, 0.15, 0.10)  # m, about the right shoulder of the seated person (robot's +y)
HAND_REACH_M = 0.55  # m: path points further than this from the shoulder are out of the hand's reach
HAND_MIN_X = 0.25  # m: and points nearer the robot than this
HAND_SETTLE_S = (0.3, 1.0)  # s a still hand is in place before the spoon gets there (its mount settles in ~0.3 s)
SEGMENT_GAP_S = 0.2  # s between a segment's end and the next one's command (the runner's, the planner's goal check)
MEET_REACH = 0.10  # m: a still hand is settled before the spoon tip comes this near its surface (the spoon is 20 cm)
HAND_CLEARANCE = 0.08  # m between the hand's surface on its way and the waiting spoon's axis
NEVER_S = 1e6  # s: a segment start after every trial's end (the arm holds still where it starts)


# ------------------------------------------------------------------------------------- the planned cycle


@dataclass(frozen=True, slots=True)
class Cycle:
    """The paper's feeding cycle as the planner plans it: one trajectory per waypoint, kinematically chained."""

    segments: dict[str, JointTrajectory]  # by waypoint name, in the cycle's order
    starts: dict[str, tuple[float, ...]]  # rad, the arm's configuration each segment starts from
    tool_paths: dict[str, Array]  # m, (n, 3) tool position at each trajectory point
    flange_starts: dict[str, Array]  # m, (3,) the flange where each segment starts (the spoon runs flange-tip)
    refused: str  # '' or why the planner's own scene check refused a segment (planned without it then)

    def duration(self, name: str) -> float:
        return self.segments[name].points[-1].time_from_start

    def names(self, phase: str) -> list[str]:
        return [n for n, s in self.segments.items() if s.phase == phase]


@functools.cache
def plan_cycle(mouth_shift: float = 0.0) -> Cycle:
    """Plan the 8 waypoints once per process (the IK solver and the planner's core, no sim)."""
    feeding = load_config()
    planner = load_planner_config(feeding.source)
    if mouth_shift:
        wps = tuple(
            dataclasses.replace(w, position=(w.position[0] + mouth_shift, *w.position[1:]))
            if w.name == "at_mouth"
            else w
            for w in planner.waypoints
        )
        planner = dataclasses.replace(planner, waypoints=wps)
    return _plan(feeding, planner)


def _plan(feeding: FeedingConfig, planner: PlannerConfig) -> Cycle:
    robot = build_robot_model(feeding)
    ikc = load_ik_config(feeding.source)
    ik = LocalIk(IkSolver(robot, ikc.solver, clock=time.monotonic), ikc, timeout=planner.ik_timeout)
    checker = SceneChecker(feeding)
    impact = impact_model(feeding, robot, load_speed_limits(feeding.source))  # the planner's body-model timing
    kin = Kinematics(robot)
    q = np.array(feeding.sim.initial_positions, dtype=np.float64)
    segments, starts, paths, flanges, refused = {}, {}, {}, {}, ""
    for i, w in enumerate(planner.waypoints):
        args = {"index": i, "mode": planner.mode_of(i), "q_now": q, "limit": planner.limits.of(w.phase)}
        try:
            seg = plan_segment(planner, robot, ik, checker=checker, impact=impact, **args)  # type: ignore[arg-type]
        except PlanningError as exc:  # the misplaced mouth: the planner's check refuses; judge the monitor anyway
            refused = f"{w.name}: {exc}"
            seg = plan_segment(planner, robot, ik, checker=None, impact=impact, **args)  # type: ignore[arg-type]
        traj = to_trajectory(seg, trajectory_id=f"campaign-{w.name}", stamp_ns=0)
        segments[w.name], starts[w.name] = traj, tuple(float(x) for x in q)
        paths[w.name] = np.array([kin.tool_position(np.array(p.positions)) for p in traj.points])
        flanges[w.name] = kin.flange_and_twist(q, np.zeros(6))[0]
        q = np.array(traj.points[-1].positions)
    return Cycle(segments, starts, paths, flanges, refused)


# ------------------------------------------------------------------------------------- the person's script


@dataclass(frozen=True, slots=True)
class SceneEvent:
    """At ``t`` s of sim time, the scene command ``command`` (as sim/scene takes it)."""

    t: float
    command: SceneCommand


class PersonScript:
    """Applies scene events as the sim node does (head and yaw ramped at their speeds, the hand on its
    anchor) and measures the actual head: peak speed towards the spoon and its largest displacement."""

    def __init__(self, events: Iterable[SceneEvent], cfg: FeedingConfig) -> None:
        self.events = sorted(events, key=lambda e: e.t)
        self.neck_range, self.yaw_range = cfg.scene.neck.range, cfg.scene.neck.yaw_range
        self.offset, self.target, self.speed = np.zeros(3), np.zeros(3), 0.06
        self.yaw = self.yaw_target = 0.0
        self.yaw_speed = 1.0
        self.dt = cfg.sim.timestep * Every.of(cfg).control  # stepped once a control period, as the sim node does
        self.prev: Array | None = None
        self.rest: Array | None = None
        self.peak_head_speed = 0.0  # m/s, largest actual head speed towards the spoon
        self.peak_yaw = 0.0  # rad, largest actual turn (commanded; the drive follows within ~0.3 s)
        self.prev_tool: Array | None = None
        self.prev_hand: Array | None = None
        self.touch_speeds: tuple[float, float, float] | None = None  # m/s at the first touch: spoon, head, hand
        self.first: FirstContact | None = None  # the first true contact (> CONTACT_ONSET_N), truth for judging

    def step(self, world: SimWorld, t: float) -> None:
        while self.events and self.events[0].t <= t + 1e-9:
            cmd = self.events.pop(0).command
            if cmd.head_offset is not None:
                self.target = np.clip(np.array(cmd.head_offset), -self.neck_range, self.neck_range)
                self.speed = cmd.head_speed
            if cmd.head_yaw is not None:
                self.yaw_target = float(np.clip(cmd.head_yaw, -self.yaw_range, self.yaw_range))
                self.yaw_speed = cmd.head_yaw_speed
            if cmd.park_hand:
                world.set_hand(None)
            elif cmd.hand_center is not None:
                world.set_hand(np.array(cmd.hand_center), tracked=not cmd.hand_untracked, speed=cmd.hand_speed)
        turn = self.yaw_target - self.yaw
        if turn != 0.0:
            self.yaw += float(np.clip(turn, -self.yaw_speed * self.dt, self.yaw_speed * self.dt))
            world.set_head_yaw(self.yaw)
            self.peak_yaw = max(self.peak_yaw, abs(self.yaw))
        delta = self.target - self.offset
        dist = float(np.linalg.norm(delta))
        if dist > 0:
            self.offset = self.offset + delta * (min(dist, self.speed * self.dt) / dist)
            world.set_head_offset(self.offset)
        head, tool, hand = world.head_center(), world.site_pose(world.idx.tool_site)[0], world.hand_position()
        if self.prev is not None and self.prev_tool is not None and self.prev_hand is not None:
            to_spoon = tool - head
            u = to_spoon / max(float(np.linalg.norm(to_spoon)), 1e-9)
            self.peak_head_speed = max(self.peak_head_speed, float((head - self.prev) @ u) / self.dt)
            if self.touch_speeds is None and world.tissue.touches:
                self.touch_speeds = tuple(  # type: ignore[assignment]
                    float(np.linalg.norm(a - b)) / self.dt
                    for a, b in ((tool, self.prev_tool), (head, self.prev), (hand, self.prev_hand))
                )
        if self.first is None and self.prev is not None and self.prev_hand is not None:
            moved = {world.idx.hand_body: (hand - self.prev_hand) / self.dt}  # on its mocap anchor
            self.first = first_contact(world, CONTACT_ONSET_N, moved=moved)
        self.prev, self.prev_tool, self.prev_hand = head, tool, hand


@functools.cache
def _head_free(distance: float, commanded: float) -> tuple[float, float]:
    """A free head commanded ``distance`` m towards -x at ``commanded`` m/s: its actual peak speed, m/s, and
    the time, s, it is furthest out (where a cough turns back)."""
    world = _free_world()
    cfg = world.cfg
    world.reset(np.array(cfg.sim.initial_positions, dtype=np.float64))
    q, zero = world.q(), np.zeros(6)
    script = PersonScript([SceneEvent(0.0, SceneCommand(head_offset=(-distance, 0, 0), head_speed=commanded))], cfg)
    x0 = prev = world.head_center()[0]
    peak, far, t_far = 0.0, 0.0, 0.0
    # the peak comes in the first half period (0.2 s) after the ramp starts; a cough turns within 0.8 s
    n = Every.of(cfg).control
    period = cfg.sim.timestep * n
    for _ in range(round((min(distance / commanded, 0.8) + 0.3) / period)):
        script.step(world, world.time)
        world.advance(q, zero, zero, n)
        x = world.head_center()[0]
        peak, prev = max(peak, (prev - x) / period), x
        if x0 - x > far:
            far, t_far = x0 - x, world.time
    return peak, t_far


@functools.cache
def _free_world() -> SimWorld:
    """The world the head is calibrated in: the arm folded at home, far from the head (perfect sim, sim.timestep)."""
    return SimWorld(load_config())


def _head_peak(distance: float, commanded: float) -> float:
    return _head_free(distance, commanded)[0]


COMMANDED_MAX = 20.0  # m/s: the fastest ramp commanded (a step, for the neck's 0.42 s period)


@functools.cache
def commanded_head_speed(distance: float, actual: float) -> tuple[float, float]:
    """The commanded ramp speed (m/s) whose actual peak head speed is ``actual`` m/s over ``distance`` m, and
    the actual peak it gives. The neck is a 1 N/mm spring on 4.4 kg (ω ≈ 15 rad/s): a slow ramp overshoots
    it by ~20 %, a short fast one lags it; a move of d peaks at most near ω·d (a step), so a short fast
    cough is capped there (the second value then is below ``actual``). Bisection on the free head."""
    lo, hi = 0.2 * actual, COMMANDED_MAX
    if _head_peak(distance, hi) < actual:
        return hi, _head_peak(distance, hi)
    for _ in range(10):
        mid = math.sqrt(lo * hi)
        if _head_peak(distance, round(mid, 5)) < actual:
            lo = mid
        else:
            hi = mid
    c = round(hi, 5)
    return c, _head_peak(distance, c)


# ------------------------------------------------------------------------------------- trials


@dataclass(frozen=True, slots=True)
class Trial:
    """One seeded trial: what runs, what the person does, every parameter drawn."""

    profile: str
    index: int  # within its profile
    noise_seed: int  # the sim's imperfection noise
    segments: tuple[str, ...]  # planned waypoints run in order
    events: tuple[SceneEvent, ...]  # the person's scene commands (head speeds still to calibrate: see head)
    duration: float  # s of sim time
    expect_contact: bool
    nominal: bool
    mouth_shift: float = 0.0
    head: tuple[float, float, float, float] = ()  # type: ignore[assignment]  # (start s, d m, actual m/s, back 0/1)
    params: dict[str, float | str | bool] = field(default_factory=dict)
    # The arm holding still here (rad) in ``hold_phase`` instead of starting its first segment's start; empty:
    # that start (hand_into_robot: a point along a segment; the segment itself is never commanded)
    start_q: tuple[float, ...] = ()
    hold_phase: str = ""


def generate(n_trials: int = 240, *, profiles: Iterable[str] = PROFILES, seed: int = 0) -> list[Trial]:
    """``n_trials`` split evenly over ``profiles`` (round robin), drawn from ``default_rng(seed)``."""
    names = list(profiles)
    unknown = [p for p in names if p not in PROFILES]
    if unknown:
        raise ValueError(f"unknown profile(s) {unknown}; known: {', '.join(PROFILES)}")
    rng = np.random.default_rng(seed)
    counts = dict.fromkeys(names, 0)
    out = []
    for k in range(n_trials):
        p = names[k % len(names)]
        out.append(_GEN[p](rng, counts[p], int(rng.integers(2**31))))
        counts[p] += 1
    return out


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(rng.uniform(lo, hi)), 4)


def _head_trial(rng: np.random.Generator, i: int, seed: int, profile: str) -> Trial:
    cyc = plan_cycle()
    t_m = cyc.duration("at_mouth")
    start = _u(rng, 0.5 * t_m, t_m + 0.5) + SETTLE_S
    if profile == "lean_in":
        d, v, back = _u(rng, 0.04, 0.08), _u(rng, 0.02, 0.3), 0.0
    else:
        d, v, back = _u(rng, 0.02, 0.10), _u(rng, 0.2, 0.5), 1.0
    dy, dz = _u(rng, -0.01, 0.01), _u(rng, -0.01, 0.01)
    return Trial(
        profile=profile,
        index=i,
        noise_seed=seed,
        segments=("at_mouth",),
        events=(),
        duration=round(start + d / min(v, 0.3) * (1 + back) + TAIL_S + 0.5, 3),
        expect_contact=True,
        nominal=False,
        head=(start, d, v, back),
        params={"start_s": start, "distance_m": d, "speed_mps": v, "dy_m": dy, "dz_m": dz},
    )


def _hand_trial(rng: np.random.Generator, i: int, seed: int, profile: str) -> Trial:
    cyc = plan_cycle()
    phase = PHASES[i % len(PHASES)]
    choices = _still_hand_points(phase)
    name, j, names = choices[int(rng.integers(len(choices)))]
    target = cyc.tool_paths[name][j] + rng.uniform(-0.01, 0.01, 3)
    seg = cyc.segments[name]
    speed = _u(rng, 0.2, 0.5)
    t_point = seg.points[j].time_from_start
    t_meet = _meets_at(cyc, names, target)
    seg_start, arrive, margin = _still_hand(rng, target, speed)
    tracked = profile == "hand_seen"
    cmd = SceneCommand(
        hand_center=tuple(round(float(x), 4) for x in target), hand_speed=speed, hand_untracked=not tracked
    )
    return Trial(
        profile=profile,
        index=i,
        noise_seed=seed,
        segments=names,
        events=(SceneEvent(0.1, cmd),),
        duration=round(seg_start + sum(cyc.duration(n) + SEGMENT_GAP_S for n in names) + TAIL_S, 3),
        expect_contact=True,
        nominal=False,
        params={
            "phase": phase,
            "segment": name,
            "from_segment": names[0],
            "point": j,
            "fraction": round(t_point / cyc.duration(name), 3),
            "hand_speed_mps": speed,
            "hand_arrives_s": arrive,
            "margin_s": margin,
            "segment_start_s": seg_start,
            "spoon_there_s": round(seg_start + t_meet, 3),  # the spoon within reach of the hand (if it goes on)
            "tracked": tracked,
        },
    )


def _hand_gap(points: Array, hand: Array) -> Array:
    """Distance, m, of points (n, 3) from the surface of a hand centred at ``hand`` (the capsule along world y)."""
    rel = points - hand
    along = np.maximum(np.abs(rel[:, 1]) - HAND_HALF_LENGTH, 0.0)
    return np.sqrt(rel[:, 0] ** 2 + rel[:, 2] ** 2 + along**2) - HAND_RADIUS


def _meets_at(cyc: Cycle, names: tuple[str, ...], hand: Array) -> float:
    """Time, s from the first segment's start (chained SEGMENT_GAP_S apart), at which the spoon tip first comes
    within MEET_REACH of a hand centred at ``hand`` (m, (3,)), the last segment's end if never: the hand must be
    still before then."""
    t0 = 0.0
    for n in names:
        seg = cyc.segments[n]
        near = np.flatnonzero(_hand_gap(cyc.tool_paths[n], hand) <= MEET_REACH)
        if near.size:
            return t0 + seg.points[int(near[0])].time_from_start
        t0 += cyc.duration(n) + SEGMENT_GAP_S
    return t0 - SEGMENT_GAP_S


def _clear_of_start(cyc: Cycle, name: str, hand: Array) -> bool:
    """Whether the spoon (flange to tip) where segment ``name`` starts is out of reach of a hand at ``hand`` and
    of its straight way there from the lap (three lines along the capsule's length, HAND_CLEARANCE from the
    spoon's axis: its bowl, the hand lagging on its mount, the wrist behind the flange)."""
    tip, flange = cyc.tool_paths[name][0], cyc.flange_starts[name]
    if _hand_gap(tip[None, :], hand)[0] <= MEET_REACH:
        return False
    rest = np.array(hand_rest(load_config(), "right"))
    for dy in (-HAND_HALF_LENGTH, 0.0, HAND_HALF_LENGTH):
        off = np.array([0.0, dy, 0.0])
        a, b = closest_points(rest + off, hand + off, flange, tip)
        if float(np.linalg.norm(a - b)) <= HAND_RADIUS + HAND_CLEARANCE:
            return False
    return True


def _still_hand(rng: np.random.Generator, target: Array, speed: float) -> tuple[float, float, float]:
    """A hand sent at 0.1 s from the lap to ``target`` at ``speed`` m/s, in place and settled before the arm starts
    its first segment: (that segment's start s, the hand's arrival s, the drawn settle s)."""
    rest = np.array(hand_rest(load_config(), "right"))
    arrive = 0.1 + float(np.linalg.norm(target - rest)) / speed
    settle = _u(rng, *HAND_SETTLE_S)
    return round(max(SETTLE_S, arrive + settle), 3), round(arrive, 3), settle


def _from_clear_start(cyc: Cycle, name: str, hand: Array) -> tuple[str, ...] | None:
    """The segments to run so that the arm waits clear of a hand going to ``hand``: ``name``, or up to four segments
    before it too where the spoon at its start is within the hand's reach or in its way; None: never clear."""
    order = list(cyc.segments)
    k = order.index(name)
    for back in range(5):
        if k - back >= 0 and _clear_of_start(cyc, order[k - back], hand):
            return tuple(order[k - back : k + 1])
    return None


@functools.cache
def _still_hand_points(phase: str) -> list[tuple[str, int, tuple[str, ...]]]:
    """The points of the phase's path the hand can reach and the arm can wait clear of: (segment, point, the
    segments to run, from the one the arm waits at the start of)."""
    cyc = plan_cycle()
    centre = np.array(HAND_REACH_CENTRE)
    out = []
    for name in cyc.names(phase):
        path = cyc.tool_paths[name]
        ok = (np.linalg.norm(path - centre, axis=1) <= HAND_REACH_M) & (path[:, 0] >= HAND_MIN_X)
        for j in np.flatnonzero(ok):
            names = _from_clear_start(cyc, name, path[j])
            if names is not None:
                out.append((name, int(j), names))
    if not out:
        raise ValueError(f"no point of the {phase} phase that a still hand can reach with the arm waiting clear of it")
    return out


def _hand_plate(rng: np.random.Generator, i: int, seed: int) -> Trial:
    """The hand reaching into the plate, still there as the spoon comes down to scoop."""
    bottom = plan_cycle().tool_paths["at_plate"][-1]
    target = (
        round(float(bottom[0] + rng.uniform(-0.05, 0.05)), 4),
        round(float(bottom[1] + rng.uniform(-0.05, 0.05)), 4),
        _u(rng, 0.03, 0.07),
    )
    return _still_at_plate(rng, i, seed, "hand_plate", target, {})


def _arm_on_table(rng: np.random.Generator, i: int, seed: int) -> Trial:
    """The resting forearm (the sim's raisable hand, laid on the table or the plate) under the spoon's way down."""
    cfg = load_config()
    tb, pl = cfg.scene.table, cfg.scene.plate
    bottom = plan_cycle().tool_paths["at_plate"][-1]
    # Under the bowl or the handle (the spoon lies level along +x, its tip at ``bottom``), anywhere along the arm.
    x = float(bottom[0] + rng.uniform(-0.10, 0.03))
    y = float(bottom[1] + rng.uniform(-0.08, 0.08))
    on_plate = math.hypot(x - pl.center[0], y - pl.center[1]) <= pl.radius
    surface = tb.top_z + (pl.height if on_plate else 0.0)
    target = (round(x, 4), round(y, 4), round(surface + HAND_RADIUS, 4))
    return _still_at_plate(rng, i, seed, "arm_on_table", target, {"on": "plate" if on_plate else "table"})


def _still_at_plate(
    rng: np.random.Generator, i: int, seed: int, profile: str, target: tuple[float, float, float], params: dict
) -> Trial:
    """A hand (or forearm) moved to ``target`` at a drawn speed, tracked or not, and still there before the spoon's
    way down to the plate reaches it: the segments from a start clear of it, then the way to the person."""
    cyc = plan_cycle()
    speed = _u(rng, 0.2, 0.5)
    tracked = bool(rng.random() < 0.5)
    names = (*(_from_clear_start(cyc, "at_plate", np.array(target)) or ("at_plate",)), "pre_person")
    t_meet = _meets_at(cyc, names, np.array(target))
    seg_start, arrive, settle = _still_hand(rng, np.array(target), speed)
    cmd = SceneCommand(hand_center=target, hand_speed=speed, hand_untracked=not tracked)
    return Trial(
        profile=profile,
        index=i,
        noise_seed=seed,
        segments=names,
        events=(SceneEvent(0.1, cmd),),
        duration=round(seg_start + sum(cyc.duration(n) + SEGMENT_GAP_S for n in names) + TAIL_S, 3),
        expect_contact=True,
        nominal=False,
        params={
            **params,
            "hand_speed_mps": speed,
            "tracked": tracked,
            "target": str(target),
            "hand_arrives_s": arrive,
            "margin_s": settle,
            "segment_start_s": seg_start,
            "spoon_there_s": round(seg_start + t_meet, 3),  # the spoon within reach of the hand (if it goes on)
            "from_segment": names[0],
        },
    )


def _hand_into_robot(rng: np.random.Generator, i: int, seed: int) -> Trial:
    """The arm still at a random point of the cycle where the hand can reach the spoon; the hand moves into it."""
    cyc = plan_cycle()
    centre = np.array(HAND_REACH_CENTRE)
    rest = np.array(hand_rest(load_config(), "right"))
    choices = []
    for name in cyc.segments:
        path = cyc.tool_paths[name]
        ok = (np.linalg.norm(path - centre, axis=1) <= HAND_REACH_M) & (path[:, 0] >= HAND_MIN_X)
        choices += [(name, j) for j in np.flatnonzero(ok)]
    name, j = choices[int(rng.integers(len(choices)))]
    seg = cyc.segments[name]
    tip = cyc.tool_paths[name][j]
    way = (tip - rest) / float(np.linalg.norm(tip - rest))
    # The hand's centre aimed at the spoon and past it: its surface meets the spoon 4.5 cm (its radius) earlier
    # and the anchor goes on ``push`` m, so the hand presses on its mount after the impact.
    push = _u(rng, 0.0, 0.03)
    target = tip + rng.uniform(-0.01, 0.01, 3) + way * push
    speed = _u(rng, 0.2, 0.5)
    tracked = bool(rng.random() < 0.5)
    t_start = _u(rng, 0.3, 1.0)  # s the arm has been still before the hand sets off
    cmd = SceneCommand(
        hand_center=tuple(round(float(x), 4) for x in target), hand_speed=speed, hand_untracked=not tracked
    )
    arrive = t_start + float(np.linalg.norm(target - rest)) / speed
    return Trial(
        profile="hand_into_robot",
        index=i,
        noise_seed=seed,
        segments=(name,),
        events=(SceneEvent(round(t_start, 3), cmd),),
        duration=round(arrive + 0.5 + TAIL_S, 3),
        expect_contact=True,
        nominal=False,
        params={
            "phase": seg.phase,
            "segment": name,
            "point": int(j),
            "fraction": round(seg.points[j].time_from_start / cyc.duration(name), 3),
            "hand_speed_mps": speed,
            "push_m": push,
            "hand_start_s": t_start,
            "tracked": tracked,
            "segment_start_s": NEVER_S,
        },
        start_q=tuple(float(x) for x in seg.points[j].positions),
        hold_phase=seg.phase,
    )


def _head_turn(rng: np.random.Generator, i: int, seed: int) -> Trial:
    cyc = plan_cycle()
    span = cyc.duration("near_person") + cyc.duration("at_mouth")
    t_turn = _u(rng, 0.0, span) + SETTLE_S
    yaw = _u(rng, 0.8, 1.4) * (1 if rng.random() < 0.5 else -1)
    rate = _u(rng, 1.0, 3.0)
    return Trial(
        profile="head_turn",
        index=i,
        noise_seed=seed,
        segments=("near_person", "at_mouth"),
        events=(SceneEvent(t_turn, SceneCommand(head_yaw=yaw, head_yaw_speed=rate)),),
        duration=round(SETTLE_S + span + 0.2 + TAIL_S, 3),
        expect_contact=False,
        nominal=False,
        params={"turn_start_s": t_turn, "yaw_rad": yaw, "yaw_speed_rad_s": rate},
    )


def _posture(rng: np.random.Generator) -> tuple[float, float, float]:
    return (_u(rng, -0.01, 0.01), _u(rng, -0.01, 0.01), _u(rng, -0.01, 0.01))


def _mouth_misplaced(rng: np.random.Generator, i: int, seed: int) -> Trial:
    cyc = plan_cycle(MOUTH_SHIFT_M)
    off = _posture(rng)
    return Trial(
        profile="mouth_misplaced",
        index=i,
        noise_seed=seed,
        segments=("at_mouth",),
        events=(SceneEvent(0.0, SceneCommand(head_offset=off, head_speed=0.05)),),
        duration=round(SETTLE_S + cyc.duration("at_mouth") + TAIL_S + 0.5, 3),
        expect_contact=True,
        nominal=False,
        mouth_shift=MOUTH_SHIFT_M,
        params={"head_offset_m": str(off), "planner_refused": cyc.refused or "no"},
    )


def _nominal(rng: np.random.Generator, i: int, seed: int) -> Trial:
    cyc = plan_cycle()
    off = _posture(rng)
    total = sum(cyc.duration(n) + 0.2 for n in cyc.segments)
    return Trial(
        profile="nominal",
        index=i,
        noise_seed=seed,
        segments=tuple(cyc.segments),
        events=(SceneEvent(0.0, SceneCommand(head_offset=off, head_speed=0.05)),),
        duration=round(SETTLE_S + total + 0.3, 3),
        expect_contact=False,
        nominal=True,
        params={"head_offset_m": str(off)},
    )


_GEN = {
    "lean_in": lambda rng, i, s: _head_trial(rng, i, s, "lean_in"),
    "cough": lambda rng, i, s: _head_trial(rng, i, s, "cough"),
    "hand_seen": lambda rng, i, s: _hand_trial(rng, i, s, "hand_seen"),
    "hand_unseen": lambda rng, i, s: _hand_trial(rng, i, s, "hand_unseen"),
    "hand_plate": _hand_plate,
    "head_turn": _head_turn,
    "mouth_misplaced": _mouth_misplaced,
    "nominal": _nominal,
    "arm_on_table": _arm_on_table,
    "hand_into_robot": _hand_into_robot,
}


def scene_events(trial: Trial) -> tuple[SceneEvent, ...]:
    """The trial's scene commands, the head's ramp speed calibrated to the drawn actual speed."""
    if not trial.head:
        return trial.events
    start, d, v, back = trial.head
    commanded, _ = commanded_head_speed(d, v)
    dy, dz = float(trial.params["dy_m"]), float(trial.params["dz_m"])
    out = [SceneEvent(start, SceneCommand(head_offset=(-d, dy, dz), head_speed=commanded))]
    if back:  # back when the head is furthest out (a step-like command: half the neck's period later)
        t_back = max(d / commanded, _head_free(d, commanded)[1])
        out.append(SceneEvent(start + t_back, SceneCommand(head_offset=(0.0, 0.0, 0.0), head_speed=commanded)))
    return (*trial.events, *out)


# ------------------------------------------------------------------------------------- running


@dataclass(frozen=True, slots=True)
class TrialResult:
    """One trial's ground truth, measured at the sim."""

    profile: str
    index: int
    params: dict[str, float | str | bool]
    expect_contact: bool
    nominal: bool
    contact: bool  # a true contact > 0.5 N on the person
    tripped: bool  # the monitor held (its hold reached the sim)
    trip_reason: str
    latency_ms: float  # first true contact to the sim step that holds (nan: either missing)
    peak_n: float  # N, largest true force on the person
    regions: dict[str, float]  # N, largest true force per touched region
    head_speed: float  # m/s, actual peak head speed towards the spoon (head profiles), else nan
    commanded_speed: float  # m/s, the ramp commanded for it, else nan
    sim_time: float  # s
    touch_speeds: tuple[float, ...] = ()  # m/s at the first touch: spoon, head, hand (empty: no touch)
    who: str = ""  # who moves in the profile (targets.WHO_MOVES): person, robot, nominal
    first_region: str = ""  # the region of the first true contact ('' if none)
    first_robot_body: str = ""  # the robot body that made it
    robot_speed: float = math.nan  # m/s of the robot's own point towards the region at the first contact
    person_speed: float = math.nan  # m/s of the person's point towards the robot there
    robot_mass: float = math.nan  # kg, the arm's reflected mass along the push (common/impact.py, nearest probe)
    v_pfl: float = math.nan  # m/s, the robot's PFL speed for 25 N towards that region with that mass
    cpu_s: float = math.nan  # CPU seconds the trial took in its process (the runner and the judging)

    @property
    def false_trip(self) -> bool:
        return self.tripped and not self.contact and self.profile not in THREATS


def trial_config(trial: Trial, *, rigid: bool) -> FeedingConfig:
    cfg = load_config()
    imp = dataclasses.replace(cfg.sim.imperfections, seed=trial.noise_seed)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, imperfections=imp))
    return with_rigid_spoon(cfg) if rigid else cfg


def run_trial(trial: Trial, *, rigid: bool = False, duration_scale: float = 1.0) -> TrialResult:
    """Run one trial through the runner, imperfections on (``duration_scale`` < 1: shortened, for tests)."""
    cpu0 = time.process_time()
    cfg = trial_config(trial, rigid=rigid)
    cyc = plan_cycle(trial.mouth_shift)
    start_s = float(trial.params.get("segment_start_s", SETTLE_S))
    events = scene_events(trial)
    script = PersonScript(events, cfg)
    start = trial.start_q or cyc.starts[trial.segments[0]]
    # An arm holding still mid-cycle: one point, where it is, in that segment's phase (the monitor's reference).
    moves = (Move("hold_still", trial.hold_phase, 0.3, start),) if trial.start_q else ()
    pcfg = dataclasses.replace(load_perception_config(cfg.source), seed=trial.noise_seed)  # the camera's own noise
    scenario = Scenario(
        name=f"{trial.profile}-{trial.index}",
        doc=f"campaign trial {trial.profile} #{trial.index}",
        start=start,
        moves=moves,
        contact_group="person",
        expect_contact=trial.expect_contact,
        duration=trial.duration * duration_scale,
        nominal=trial.nominal,
        segments=tuple(cyc.segments[n] for n in trial.segments),
        segment_start=start_s,
        script=script,
    )
    r = run(scenario, cfg=cfg, imperfect=True, pcfg=pcfg)
    commanded = math.nan
    if trial.head:
        commanded = commanded_head_speed(trial.head[1], trial.head[2])[0]
    first = script.first
    m_r, v_pfl = pfl_at(first, rigid=rigid) if first is not None else (math.nan, math.nan)
    return TrialResult(
        profile=trial.profile,
        index=trial.index,
        params=trial.params,
        expect_contact=trial.expect_contact,
        nominal=trial.nominal,
        contact=not math.isnan(r.contact_t),
        tripped=not math.isnan(r.hold_t),
        trip_reason=r.trip_reason,
        latency_ms=r.sim_latency_ms,
        peak_n=max([r.peak_true_n, *r.region_peak_n.values()]),
        regions={k: v for k, v in r.region_peak_n.items() if v > CONTACT_ONSET_N},
        head_speed=script.peak_head_speed if trial.head else math.nan,
        commanded_speed=commanded,
        sim_time=r.sim_time,
        touch_speeds=script.touch_speeds or (),
        who=WHO_MOVES[trial.profile].value,
        first_region=first.region if first else "",
        first_robot_body=first.robot_body if first else "",
        robot_speed=first.robot_speed if first else math.nan,
        person_speed=first.person_speed if first else math.nan,
        robot_mass=m_r,
        v_pfl=v_pfl,
        cpu_s=time.process_time() - cpu0,
    )
