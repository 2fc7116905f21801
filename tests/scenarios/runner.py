"""Run a scenario in process: the sim's world and executor, the perception stand-in, the safety Monitor.

The loop is the sim node's (a 500 Hz control period: one 2 ms physics step away from contact, 0.4 ms
ones near it; joint_states at 250 Hz) with the bus taken out: the Monitor gets each joint state as it
is measured (with the sim's noise when imperfect) and the person only as the perception stand-in's
frames (services/perception: 30 Hz, 60 ms late, noisy, with dropouts, by default), never the truth; its holds reach
the executor at the next control period, and the sim's safety gate is emulated (no
non-hold motion while the monitor is not ok). Wall time is sim time here, so the
figures are those of a loop without transport latency (measured over Zenoh: ~0.4 ms
median, field notes).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from common.collision import SceneChecker
from common.config import FeedingConfig, load_config
from common.messages import HOLDER_RELEASED, JOINT_NAMES, JointState, JointTrajectory, TrajectoryPoint
from common.model import build_robot_model
from common.trajectory import Limits
from services.perception.config import PerceptionConfig, load_perception_config
from services.perception.core import Perception
from services.safety.config import SafetyConfig, load_safety_config
from services.safety.core import Monitor, MonitorState
from services.safety.estimators import Kinematics
from services.safety.holder import HolderWatch
from services.safety.proximity import person_guard
from services.safety.speed import speed_check
from services.sim import outputs
from services.sim.core import Executor
from services.sim.physics import SimWorld
from services.sim.truth import head_truth
from tests.scenarios.definitions import SCENARIOS, Move, Scenario

Array = npt.NDArray[np.float64]

CONTACT_ONSET_N = 0.5  # N of ground-truth force that counts as "first true contact"
TRIPPED, FAULT = MonitorState.TRIPPED, MonitorState.FAULT
SETTLE_S = 0.1  # s of sim time before the first command: the monitor has joint_states, as on the bus
WARMUP_S = 0.2  # s of sim time before the monitor's first joint state: perception frames have arrived, as on the bus


@dataclass(frozen=True, slots=True)
class Result:
    scenario: str
    estimators: str  # the monitor: its estimators, "+ person guard" when the guard ran
    imperfect: bool
    tripped: bool
    trip_t: float  # s of sim time of the hold (nan if none)
    trip_reason: str
    contact_t: float  # s of sim time of the first true contact (nan if none)
    latency_ms: float  # first true contact to hold (nan if either is missing; negative: held before contact)
    peak_true_n: float  # N, largest ground-truth force of the scenario's group over the run
    peak_true_t: float  # s of sim time of that peak
    true_at_trip_n: float  # N, ground-truth force when the hold was published (0 if none)
    peak_estimate_n: float  # N, largest filtered estimate of the deciding/any estimator before the trip
    stopping_mm: float  # mm the tool moved after the hold (nan if no hold)
    peak_speed_use: float  # largest approach speed / v_allowed while ok, measured or commanded (nan: no speed check)
    expect_contact: bool
    nominal: bool
    hold_t: float = math.nan  # s of sim time of the physics step at which the executor first took a safety hold
    region_peak_n: dict[str, float] = field(default_factory=dict)  # N, largest true force per touched body region
    sim_time: float = 0.0  # s of sim time run

    @property
    def sim_latency_ms(self) -> float:
        """First true contact to the step the sim holds, ms (nan if either is missing; negative: before contact)."""
        if math.isnan(self.hold_t) or math.isnan(self.contact_t):
            return math.nan
        return (self.hold_t - self.contact_t) * 1000

    @property
    def detected(self) -> bool:
        return self.tripped and not math.isnan(self.contact_t)

    @property
    def prevented(self) -> bool:
        """Held before any contact in a scenario whose threat was real (the guard's, the speed check's purpose)."""
        return (
            self.expect_contact
            and self.tripped
            and self.trip_reason.startswith(("person:", "speed:"))
            and (math.isnan(self.contact_t) or self.latency_ms < 0)
        )

    @property
    def false_trip(self) -> bool:
        if self.prevented:
            return False
        return self.tripped and (not self.expect_contact or math.isnan(self.contact_t) or self.latency_ms < 0)


def with_imperfections(cfg: FeedingConfig, on: bool) -> FeedingConfig:
    imp = dataclasses.replace(cfg.sim.imperfections, enabled=on)
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, imperfections=imp))


def _traj(name: str, phase: str, q: Array, duration: float, source: str = "scenario") -> JointTrajectory:
    return JointTrajectory(
        id=name,
        source=source,
        phase=phase,
        waypoint=name,
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(q), velocities=(0.0,) * 6, time_from_start=duration),),
    )


def _straight_down(kin: Kinematics, q: Array, down: float) -> Array:
    """Joint positions with the tool ``down`` m lower, same orientation (damped least squares)."""
    x0 = kin.tool_position(q)
    target = x0 - np.array([0.0, 0.0, down])
    qi = q.copy()
    for _ in range(50):
        _, _, _, jac = kin.dynamics(qi, np.zeros(6))
        err = np.concatenate([target - kin.tool_position(qi), np.zeros(3)])
        qi = qi + np.linalg.solve(jac.T @ jac + 1e-8 * np.eye(6), jac.T @ err)
        if np.linalg.norm(err) < 1e-6:
            break
    return qi


def run(
    scenario: Scenario,
    *,
    cfg: FeedingConfig | None = None,
    scfg: SafetyConfig | None = None,
    estimators: tuple[str, ...] | None = None,
    imperfect: bool = True,
    pcfg: PerceptionConfig | None = None,
) -> Result:
    """Run one scenario with one monitor configuration; returns its ground-truth figures.

    ``pcfg``: the perception stand-in's configuration (default: the config file's ``[perception]``).
    """
    base = cfg or load_config()
    cfg = with_imperfections(base, imperfect)
    scfg = scfg or load_safety_config(base.source)
    if estimators is not None:
        scfg = dataclasses.replace(scfg, estimators=estimators)
    world = SimWorld(cfg)
    q0 = np.array(scenario.start, dtype=np.float64)
    world.reset(q0)
    limits = Limits(
        lower=world.lower,
        upper=world.upper,
        velocity=np.array(cfg.sim.velocity_limits),
        start_tolerance=cfg.sim.start_tolerance,
        samples_per_segment=cfg.sim.sample_checks_per_segment,
    )
    executor = Executor(limits, q0)
    robot = build_robot_model(base)  # the safety model: the config's payload, no friction
    mirror = dataclasses.replace(limits, velocity=np.full(6, 1e3), samples_per_segment=1)
    perception = Perception(pcfg or load_perception_config(base.source))
    guard = person_guard(base, scfg.proximity)
    speed = speed_check(base, robot) if scfg.speed_check else None
    monitor = Monitor(
        scfg,
        robot,
        head_center=world.head_center(),
        limits=mirror,
        guard=guard,
        scene=retract_scene(base, scfg.retract.clearance),
        joint_velocity=min(base.sim.velocity_limits),
        speed=speed,
        holder=HolderWatch(expected=cfg.tool.compliance.enabled, stale_after_s=scfg.holder_stale_s),
    )
    kin = Kinematics(robot)

    # The commanded moves, chained end to end.
    schedule: list[tuple[float, JointTrajectory]] = []
    t_cmd, q_from = WARMUP_S + SETTLE_S, q0
    for i, mv in enumerate(scenario.moves):
        q_to = _move_target(kin, mv, q_from)
        schedule.append((t_cmd, _traj(f"{scenario.name}-{i}-{mv.name}", mv.phase, q_to, mv.duration)))
        t_cmd += mv.duration
        q_from = q_to
    if scenario.segments and scenario.segment_start >= 0:
        t_cmd = scenario.segment_start
    for seg in scenario.segments:  # pre-planned (the planner's cycle): chained after their ends
        schedule.append((t_cmd, seg))
        t_cmd += seg.points[-1].time_from_start + scenario.segment_gap
    if scenario.hand_at_fraction >= 0:
        q_to = np.array(schedule[0][1].points[0].positions)
        s = scenario.hand_at_fraction
        blend = 3 * s**2 - 2 * s**3  # the executor's cubic from rest to rest
        world.set_hand(kin.tool_position(q0 + (q_to - q0) * blend), tracked=scenario.hand_tracked)

    dt = cfg.sim.timestep
    every = outputs.Every.of(cfg)
    publish_every, n = every.publish, every.control
    tick_every = max(1, round(1.0 / (dt * scfg.heartbeat_hz)))
    lean = np.array(scenario.head_lean)
    lean_len = float(np.linalg.norm(lean))
    pending: list[JointTrajectory] = []
    last_exec: tuple[str, str] = ("", "")
    contact_t = trip_t = math.nan
    trip_reason = ""
    peak_true = peak_est = true_at_trip = 0.0
    peak_use = 0.0 if speed is not None else math.nan
    peak_t = math.nan
    true_n = 0.0
    x_hold: Array | None = None
    stopping = 0.0
    hold_t = math.nan
    region_peak: dict[str, float] = {}
    seq = 0
    monitor.tick(1.0 + WARMUP_S)
    steps = n * round((WARMUP_S + scenario.duration) / (dt * n))
    lean_start = WARMUP_S + scenario.head_lean_start
    while world.steps < steps:
        t = world.time
        # Commands due now: the monitor's holds first (they arrived last step), then the script's.
        while schedule and schedule[0][0] <= t + 1e-9:
            _, traj = schedule.pop(0)
            pending.append(traj)
            monitor.on_trajectory(traj)
        for traj in pending:
            if traj.phase != "hold" and traj.source != "safety" and monitor.state in (TRIPPED, FAULT):
                executor.reject(t, world.q(), "safety not ok", traj.id)  # the sim's safety gate
            else:
                executor.command(traj, t, world.q(), world.qd())
                if traj.source == "safety" and math.isnan(hold_t):
                    hold_t = t  # the step the sim acts on the monitor's hold
        pending = []
        state = (executor.state.value, executor.trajectory_id)
        if state != last_exec:  # the sim publishes its status at once, stamped with the acceptance step
            monitor.on_sim_status(t, *state)
            last_exec = state
        if lean_len > 0 and t >= lean_start:
            frac = min((t - lean_start) * scenario.head_speed / lean_len, 1.0)
            world.set_head_offset(lean * frac)
        if scenario.script is not None:
            scenario.script.step(world, t)
        q_ref, qd_ref, qdd_ref = executor.reference(t + dt)
        world.advance(q_ref, qd_ref, qdd_ref, n)
        k = world.steps - 1  # the period's last step
        state = (executor.state.value, executor.trajectory_id)
        if state != last_exec:
            monitor.on_sim_status(world.time, *state)
            last_exec = state
        if world.holder_let_go:  # the holder's switch on the controller's safety input: a controlled stop
            executor.stop(world.time, reason=HOLDER_RELEASED, deceleration=cfg.sim.stop_deceleration)
        outs = []
        if world.holder.present and (k + 1) % every.holder == 0:  # robot/holder, from the first step
            outs.append(monitor.on_holder(outputs.holder(world, k), world.time + 1.0))
        c = world.take_contact_peak()  # the period's largest (the sim's truth: its largest since the last)
        true_n = c.table_n if scenario.contact_group == "table" else c.person_n
        if true_n > peak_true:
            peak_true, peak_t = true_n, world.time
        for region, f in c.regions.items():
            if f > region_peak.get(region, 0.0):
                region_peak[region] = f
        if math.isnan(contact_t) and true_n > CONTACT_ONSET_N:
            contact_t = world.time
        if x_hold is not None:
            stopping = max(stopping, float(np.linalg.norm(world.site_pose(world.idx.tool_site)[0] - x_hold)))
        if (k + 1) % publish_every == 0:
            for frame in perception.on_truth(head_truth(world)):  # what the camera pipeline releases now
                monitor.on_person(frame)
        if (k + 1) % publish_every == 0 and world.time > WARMUP_S + 1e-9:
            q, qd, tau = world.measured()
            js = JointState(
                stamp_ns=world.stamp_ns,
                seq=seq,
                name=JOINT_NAMES,
                position=tuple(q),
                velocity=tuple(qd),
                effort=tuple(tau),
            )
            seq += 1
            outs.append(monitor.on_joint_state(js, world.time + 1.0))  # +1 s: past the start-up period
            if monitor.state is MonitorState.OK:
                peak_est = max([peak_est] + [e.filtered_n for e in monitor.estimates.values() if e.armed])
                v = monitor.speed_verdict
                if v is not None:
                    peak_use = max(peak_use, v.measured.ratio, v.commanded.ratio if v.commanded else 0.0)
        for out in outs:
            if out.trajectories and math.isnan(trip_t):
                trip_t, trip_reason, true_at_trip = world.time, monitor.reason, true_n
                x_hold = world.site_pose(world.idx.tool_site)[0]
                if monitor.deciding is not None:
                    peak_est = max(peak_est, monitor.deciding.filtered_n)
            pending += list(out.trajectories)
            for traj in out.trajectories:
                monitor.on_trajectory(traj)
        if (k + 1) % tick_every == 0 and world.time > WARMUP_S + 1e-9:
            monitor.tick(world.time + 1.0)
    latency = (trip_t - contact_t) * 1000 if not (math.isnan(trip_t) or math.isnan(contact_t)) else math.nan
    return Result(
        scenario=scenario.name,
        estimators="+".join(scfg.estimators) + (" + person guard" if guard is not None else ""),
        imperfect=imperfect,
        tripped=not math.isnan(trip_t),
        trip_t=trip_t,
        trip_reason=trip_reason,
        contact_t=contact_t,
        latency_ms=latency,
        peak_true_n=peak_true,
        peak_true_t=peak_t,
        true_at_trip_n=true_at_trip,
        peak_estimate_n=peak_est,
        stopping_mm=stopping * 1000 if x_hold is not None else math.nan,
        peak_speed_use=peak_use,
        expect_contact=scenario.expect_contact,
        nominal=scenario.nominal,
        hold_t=hold_t,
        region_peak_n=region_peak,
        sim_time=steps * dt,
    )


@functools.lru_cache(maxsize=4)
def retract_scene(cfg: FeedingConfig, clearance: float) -> SceneChecker:
    """The safety service's scene for the way back of a retract (built once per config: a MuJoCo model)."""
    return SceneChecker(cfg, margin=clearance, self_collision=True)


def _move_target(kin: Kinematics, mv: Move, q_from: Array) -> Array:
    if mv.positions:
        return np.array(mv.positions, dtype=np.float64)
    return _straight_down(kin, q_from, mv.down_m)


def run_named(name: str, **kw: object) -> Result:
    return run(SCENARIOS[name], **kw)  # type: ignore[arg-type]
