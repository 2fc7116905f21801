"""The planner without its transport: the sequencer, the worker thread and the state they share, behind one lock.

:class:`services.planner.node.PlannerNode` decodes what arrives on the bus and hands it here
(``take_*``, :meth:`Planner.command`); what the planner says goes out through :class:`Outputs`.
Every field below is read and written under ``_lock`` (``_changed`` is its condition): the Zenoh
callbacks, the worker and the status timer meet only there. One worker thread runs the jobs the
sequencer asks for (services/planner/execute.py plans and supervises a segment,
services/planner/follow.py a mouth-relative one). Every command that stops the segment in flight
(pause, abort, a safety trip) bumps an epoch under the lock, so the worker never sends or reports
anything for a cancelled segment. Time is sim time from the joint states' stamps; wall time only
detects a silent sim.

Lockstep (common/lockstep.py): the worker decides only on grid times whose inputs are all in (the
joint state, the frames and the verdict of that time), and acknowledges one only once it has decided
on it; while it works, the sim waits.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from common.impact import ImpactModel
from common.keys import Keys
from common.lockstep import on_grid
from common.messages import (
    JointState,
    JointTrajectory,
    PersonPercept,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    SafetyStatus,
    SimStatus,
    StopRequest,
)
from common.model import RobotModel
from common.plausible import UR5E_JOINT_VELOCITY, JointStateFilter, StampOrder, outside_workspace
from common.trajectory import hold_trajectory
from services.planner import execute, follow
from services.planner.collision import SceneChecker
from services.planner.follow import Pace
from services.planner.mouth import MouthEstimate, MouthFrame, MouthTracker, horizontal
from services.planner.path import tilt
from services.planner.ports import LockstepLink, Outputs
from services.planner.segments import IkClient
from services.planner.sequencer import (
    Abort,
    Cancel,
    Command,
    Event,
    Execute,
    Fault,
    Hold,
    Home,
    Pause,
    Resume,
    ReturnHome,
    Safety,
    SegmentFailed,
    Sequencer,
    Start,
    State,
    transition,
)
from services.planner.supervise import Active, Failed, Input, Reached, Tolerances
from services.planner.task import PhaseLimit, PlannerConfig

logger = logging.getLogger(__name__)

SERVICE = "planner"
_TILT_EVERY_S = 0.004  # s of wall time between two spoon-tilt samples of a LIN segment
JS_RESYNC_S = 2.0  # s of wall time without a plausible joint state: a restarted sim is taken (stale_joint_states)


class Planner:
    """Runs feeding cycles on the inputs it is given until :meth:`close`."""

    def __init__(
        self,
        out: Outputs,
        keys: Keys,
        cfg: PlannerConfig,
        robot: RobotModel,
        ik: IkClient,
        *,
        checker: SceneChecker | None,
        impact: ImpactModel | None,
        cycles: int,
        joint_velocity: Sequence[float] | float = UR5E_JOINT_VELOCITY,
        mouth_rest: tuple[Sequence[float], Sequence[float]] = ((0.57, 0.0, 0.26), (-1.0, 0.0, 0.0)),
        head_rest: Sequence[float] = (0.72, 0.0, 0.31),
        lockstep_ns: int = 0,
    ) -> None:
        """``lockstep_ns``: the lockstep grid period (0: real time); :meth:`join_lockstep` takes part."""
        self.out, self.keys, self.cfg, self.robot, self.ik = out, keys, cfg, robot, ik
        self.checker = checker
        self.impact = impact  # the body-model speed limit every segment's timing obeys
        self.default_cycles = cycles
        self.mouth_rest = MouthFrame(
            np.array(mouth_rest[0], dtype=np.float64), np.array(mouth_rest[1], dtype=np.float64)
        )
        self.head_rest = np.array(head_rest, dtype=np.float64)
        self.mouth_distance_default = self.default_mouth_distance()  # m, at_mouth's configured distance to the lips
        self.lockstep_ns = lockstep_ns
        self.pace = Pace()  # the sim's pace, from joint-state arrivals (the mouth follower's hand-over times)
        self._data = robot.new_data()
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)  # wakes the worker: a state released, a cancel
        self._lockstep: LockstepLink | None = None
        self._grid: deque[JointState] = deque(maxlen=1000)  # grid-time joint states received, not yet released
        self._released = -1  # ns, the newest grid time released to the worker (its _js)
        self._acked = (-1, 0.0)  # lockstep: the newest grid time this planner acknowledged (ns), and when (monotonic s)
        self._busy = False  # a job is queued or running: the worker acknowledges (pause), not the callbacks
        self._auto = 0  # cycles to start at the first released grid time with the monitor's ok (--auto)
        self.seq = Sequencer(n_waypoints=len(cfg.waypoints), require_safety=cfg.require_safety)
        self.epoch = 0
        self._holds = 0
        self.starts = 0  # accepted starts: trajectory ids stay unique when a new start repeats a cycle's ids
        self._js: JointState | None = None
        self._js_wall = 0.0
        self._tilt_wall = 0.0  # monotonic s of the last tilt sample
        # A forged or replayed joint state would become the state a segment is planned from and judged on.
        self._js_filter = JointStateFilter(
            robot.lower, robot.upper, velocity=joint_velocity, resync_after_s=JS_RESYNC_S
        )
        self._sim: SimStatus | None = None
        self._sim_order = StampOrder(strict=False, resync_after_s=1.0)  # an old status must not read as the latest
        self._person_order = StampOrder(strict=False, resync_after_s=1.0)
        self._mouth = MouthTracker(cfg.mouth)  # the perceived mouth (perception/person only): issue 13
        self._active: Active | None = None
        self._progress = 0.0
        self.reached: deque[Reached] = deque(maxlen=64)  # the last waypoints reached; bounded: a node runs for days
        self._reached_error = (0.0, 0.0)  # m, rad: the last waypoint reached, on the actual pose
        self.tol = Tolerances(cfg.goal_tolerance, cfg.goal_time_tolerance, cfg.stale_joint_states)
        self.lead_wall = cfg.mouth.lead_s  # s of wall time the follower plans ahead; grows with slow planning
        self._waiting = ""  # what the planner waits for before the spoon goes on ('' none): planner/status
        self._mouth_target: tuple[float, ...] | None = None  # where a mouth-frame segment takes the spoon now
        self._speed_scale = 1.0  # the person's preferences (planner/control set), for the segments planned next
        self._mouth_distance = 0.0  # m before the lips at at_mouth; 0: the configured waypoint's
        self._jobs: queue.Queue[tuple[int, Command, int] | None] = queue.Queue()  # epoch, command, as of (ns)
        self._worker = threading.Thread(target=self._work, name="planner-worker", daemon=True)
        self._worker.start()

    # -- inputs (the node's Zenoh callbacks); each returns why it was ignored, or None

    def take_joint_state(self, js: JointState) -> str | None:
        now = time.monotonic()
        grid = False
        with self._lock:
            why = self._js_filter.check(js, now)
            if why is not None:
                return f"implausible joint state ignored: {why}"
            if self.lockstep_ns:
                grid = on_grid(js.stamp_ns, self.lockstep_ns)
                if grid:
                    self._grid.append(js)  # released to the worker with the frames and verdict of its time
            else:
                self._js, self._js_wall = js, now
                self.pace.add(now, js.stamp_ns * 1e-9)
            due = self.lockstep_ns > 0 or now - self._tilt_wall >= _TILT_EVERY_S  # lockstep: every state
            if self._active is not None and self._active.mode == "lin" and due:
                # Sampled, not every state: at a sim speed of 8 the states come at 2 kHz, and the worker
                # thread that plans the mouth follower's motions needs the interpreter more.
                self._tilt_wall = now
                pose = self.robot.frame_pose(self._data, np.array(js.position))
                self._active.tilts.append(tilt(pose.rotation))
        if grid:
            self.advance()
        return None

    def take_sim_status(self, st: SimStatus) -> str | None:
        with self._lock:
            why = self._sim_order.problem(st.stamp_ns, time.monotonic(), what="sim status")
            if why is not None:
                return f"implausible sim status ignored: {why}"
            self._sim_order.accept(st.stamp_ns, time.monotonic())
            self._sim = st
            if self._active is not None:
                self._active.observe(st)
        return None

    def take_person(self, p: PersonPercept) -> str | None:
        with self._lock:
            why = self._person_order.problem(p.stamp_ns, time.monotonic(), what="person percept") or outside_workspace(
                "PersonPercept", {"head_center": p.head_center, "mouth": p.mouth, "hand_center": p.hand_center}
            )
            if why is not None:
                return f"implausible person percept ignored: {why}"
            self._person_order.accept(p.stamp_ns, time.monotonic())
            self._mouth.on_percept(p, 0.0 if self.lockstep_ns else time.monotonic())
        return None

    def take_safety(self, st: SafetyStatus) -> None:
        ok = st.state == "ok"
        with self._lock:
            if ok == self.seq.safety:
                return  # no change (the heartbeat repeats itself)
        self.apply(Safety(ok=ok, reason="" if ok else f"{st.state}: {st.reason or st.estimator}"), as_of=st.stamp_ns)

    def command(self, cmd: PlannerCommand) -> PlannerReply:
        events: dict[str, Event] = {
            "start": Start(cycles=cmd.cycles or self.default_cycles),
            "pause": Pause(),
            "resume": Resume(),
            "abort": Abort(),
            "home": Home(),
        }
        event = events.get(cmd.command)
        if cmd.command == "set":
            ok, message = self._set(cmd)
            self.publish_status()
        elif event is None:  # status
            with self._lock:
                ok, message = True, self.seq.reason
        else:
            ok, message = self.apply(event)
        with self._lock:
            state = self.seq.state.value
        return PlannerReply(ok=ok, state=state, message=message)

    def _set(self, cmd: PlannerCommand) -> tuple[bool, str]:
        """The person's preferences: refused whole if either is outside its configured range."""
        cfg = self.cfg
        if cmd.speed_scale is not None and not cfg.speed_scale_min <= cmd.speed_scale <= 1.0:
            return False, f"speed_scale {cmd.speed_scale:g} is outside {cfg.speed_scale_min:g}..1: nothing changed"
        lo, hi = cfg.mouth_distance_min, cfg.mouth_distance_max
        if cmd.mouth_distance is not None and not lo <= cmd.mouth_distance <= hi:
            return False, f"mouth_distance {cmd.mouth_distance:g} m is outside {lo:g}..{hi:g} m: nothing changed"
        with self._lock:
            if cmd.speed_scale is not None:
                self._speed_scale = cmd.speed_scale
            if cmd.mouth_distance is not None:
                self._mouth_distance = cmd.mouth_distance
            k, d = self._speed_scale, self._mouth_distance or self.mouth_distance_default
        logger.info("preferences: speed %.0f %%, the spoon stops %.1f cm before the lips", k * 100, d * 100)
        return True, f"speed {k * 100:.0f} %, the spoon stops {d * 100:.1f} cm before the lips (from the next segment)"

    def default_mouth_distance(self) -> float:
        """m before the lips the configured at_mouth lies, along the rest mouth's facing (0: no at_mouth)."""
        for w in self.cfg.waypoints:
            if w.frame == "mouth" and w.phase == "contact":
                return float((np.array(w.position) - self.mouth_rest.point) @ horizontal(self.mouth_rest.facing))
        return 0.0

    def waypoint_position(self, index: int) -> np.ndarray:
        """Waypoint ``index``'s position for the person at rest, at_mouth moved to the preferred distance."""
        w = self.cfg.waypoints[index]
        p = np.array(w.position, dtype=np.float64)
        with self._lock:
            want = self._mouth_distance
        if w.frame != "mouth" or w.phase != "contact" or want == 0.0:
            return p
        return p + (want - self.mouth_distance_default) * horizontal(self.mouth_rest.facing)

    def limit(self, phase: str, *, returning: bool = False) -> PhaseLimit:
        """The limits a segment of ``phase`` is planned under: the configured ones (the slow return's after an abort)
        times the person's speed preference (at most 1: never above them)."""
        if returning:
            t, k = self.cfg.limits.transport, self.cfg.abort_speed_scale
        else:
            t, k = self.cfg.limits.of(phase), 1.0
        with self._lock:
            k *= self._speed_scale
        return PhaseLimit(t.joint_velocity * k, t.joint_acceleration * k, t.tool_speed * k, t.joint_jerk * k)

    def arrived(self, key: str, tag: tuple[str, int] | None) -> None:
        """A watched input was taken, with its lockstep tag (common.lockstep_link.read_output_tag; lockstep: an
        acknowledgement that counts it may release its grid time)."""
        if self._lockstep is not None:
            self._lockstep.arrived(key, tag)

    # -- the sequencer

    def apply(self, event: Event, epoch: int | None = None, *, as_of: int | None = None) -> tuple[bool, str]:
        """Feed ``event`` to the sequencer and carry out its commands; ``epoch``: ignore if stale.

        ``as_of``: the sim time (ns) the event belongs to; in lockstep a job it starts plans from the state of
        that grid time or later (default: the newest released).
        """
        with self._lock:
            if as_of is None:
                as_of = self._released
            if epoch is not None and epoch != self.epoch:
                return False, "stale"
            before = self.seq
            tr = transition(self.seq, event)
            self.seq = tr.seq
            if isinstance(event, Start) and tr.accepted:
                self.starts += 1
            for cmd in tr.commands:
                if isinstance(cmd, Cancel):
                    self.epoch += 1
                    self._active = None
                    self._changed.notify_all()
                elif isinstance(cmd, Hold):
                    self._hold(cmd.reason)
                else:
                    self._busy = True
                    self._jobs.put((self.epoch, cmd, as_of))
            if tr.seq.state is not before.state:
                log = logger.warning if tr.seq.state is State.ABORTED else logger.info
                log("%s -> %s %s", before.state.value, tr.seq.state.value, tr.seq.reason or tr.message)
            if not tr.accepted:
                logger.info("refused %s: %s", type(event).__name__, tr.message)
        self.publish_status()
        return tr.accepted, tr.message

    def _hold(self, reason: str) -> None:
        """Hold where the arm is (caller holds the lock)."""
        js = self._js
        if js is None:
            return
        self._holds += 1
        self._send(hold_trajectory(f"planner-hold-{self._holds}", SERVICE, js.position, js.stamp_ns))
        logger.info("hold sent (%s)", reason)

    def stop_arm(self, reason: str, epoch: int | None = None) -> None:
        """Ask the sim for its own hold (robot/stop: it holds at its own state, needing nothing of this planner's),
        unless ``epoch`` is cancelled or the safety service has tripped (it holds the arm, or retracts it: a stop
        would cut the retract short)."""
        with self._lock:
            if (epoch is not None and epoch != self.epoch) or self.seq.safety is False:
                return
            stamp = self._js.stamp_ns if self._js is not None else 0
        self.out.stop(StopRequest(source=SERVICE, reason=reason[:256], stamp_ns=stamp))

    def fail(self, epoch: int, failure: Failed) -> None:
        """The segment of ``epoch`` failed: report it on planner/errors and tell the sequencer."""
        with self._lock:
            if epoch != self.epoch:
                return
        key = {Input.JOINT_STATES: self.keys.joint_states, Input.TRAJECTORY: self.keys.trajectory}.get(
            failure.on, self.keys.ik_query
        )
        self.out.error(key, failure.reason)
        self.apply(SegmentFailed(failure.reason, failure.preempted), epoch)

    # -- the worker's view of the shared state (each under the lock)

    def current(self, epoch: int) -> tuple[JointState, float, SimStatus | None, Active | None] | None:
        """The latest joint state, its arrival (monotonic s), the sim's status and the trajectory in flight; None
        once ``epoch`` is cancelled."""
        with self._lock:
            if epoch != self.epoch or self._js is None:
                return None
            return self._js, self._js_wall, self._sim, self._active

    def latest_joint_state(self) -> tuple[JointState | None, float]:
        with self._lock:
            return self._js, self._js_wall

    def send(self, epoch: int, traj: JointTrajectory, active: Active) -> bool:
        """Send ``traj`` as the trajectory in flight, unless ``epoch`` is cancelled (then nothing is sent)."""
        with self._lock:
            if epoch != self.epoch:
                return False
            self._send(traj)
            self._active = active
            return True

    def _send(self, traj: JointTrajectory) -> None:
        """Send ``traj`` to the sim (under the lock; in lockstep counted, so the next acknowledgement vouches for
        it)."""
        if self._lockstep is None:
            self.out.trajectory(traj)
        else:
            self.out.trajectory(traj, self._lockstep.tag(self.keys.trajectory))
            self._lockstep.sent(self.keys.trajectory)

    def finish(self, epoch: int, reached: Reached) -> Reached | None:
        """The segment of ``epoch`` reached its waypoint (``reached.max_tilt``: the tilt at the end, taken where the
        trajectory in flight sampled none): what is recorded, or None if it was cancelled meanwhile."""
        with self._lock:
            if epoch != self.epoch:
                return None
            if self._active is not None and self._active.tilts:
                reached = replace(reached, max_tilt=max(self._active.tilts))
            self._active = None
            self.reached.append(reached)
            self._reached_error = (reached.position_error, reached.orientation_error)
            return reached

    def show(
        self,
        *,
        progress: float | None = None,
        waiting: str | None = None,
        mouth_target: tuple[float, ...] | None | bool = False,
    ) -> None:
        """What planner/status shows of the segment under way (``mouth_target`` False: unchanged)."""
        with self._lock:
            if progress is not None:
                self._progress = progress
            if waiting is not None:
                self._waiting = waiting
            if mouth_target is not False:
                self._mouth_target = mouth_target  # type: ignore[assignment]

    def segment_name(self, index: int, suffix: str = "") -> str:
        """A trajectory id unique per process: a monitor that mirrors trajectories by id must never mistake one
        for another."""
        with self._lock:
            starts, cycle = self.starts, self.seq.cycle
        return f"planner-s{starts}-c{cycle}-{index}-{self.cfg.waypoints[index].name}{suffix}"

    def mouth_estimate(self, t: float | None = None) -> MouthEstimate:
        """The perceived mouth at sim time ``t`` s (default: the latest joint state's)."""
        with self._lock:
            if t is None:
                t = self._js.stamp_ns * 1e-9 if self._js is not None else 0.0
            return self._mouth.estimate(t, None if self.lockstep_ns else time.monotonic())  # lockstep: sim time only

    def recent_joint_state(self) -> tuple[JointState | None, float]:
        """The latest joint state and its arrival (monotonic s), waiting up to stale_joint_states for a first one
        (a start right after this planner joined the bus may come before any state has)."""
        deadline = time.monotonic() + self.cfg.stale_joint_states
        while True:
            with self._lock:
                js, js_wall = self._js, self._js_wall
            if js is not None or time.monotonic() > deadline:
                return js, js_wall
            time.sleep(0.01)

    def joint_states_stale(self, js: JointState, js_wall: float) -> bool:
        """No joint state for stale_joint_states of wall time: the sim is gone. In lockstep only once this planner
        has acknowledged ``js``: until then the sim is waiting for it (planning a long segment, say)."""
        if self._lockstep is None:
            return time.monotonic() - js_wall > self.cfg.stale_joint_states
        with self._lock:
            acked_ns, acked_wall = self._acked
        return acked_ns >= js.stamp_ns and time.monotonic() - max(js_wall, acked_wall) > self.cfg.stale_joint_states

    def now(self, js: JointState, js_wall: float) -> float:
        """Sim time now, s: in lockstep the released state's (the sim waits), else extrapolated at the sim's pace."""
        if self.lockstep_ns:
            return js.stamp_ns * 1e-9
        return self.pace.now(time.monotonic(), js.stamp_ns * 1e-9, js_wall)

    def pause(self, seen: JointState) -> None:
        """The worker has decided on ``seen`` and waits for the next state: 5 ms of wall time, or in lockstep the
        acknowledgement of ``seen`` and the next grid time released (or a cancel; at most stale_joint_states of
        wall time, after which the caller finds the state stale). In lockstep the worker thus decides on every
        grid time exactly once."""
        if self._lockstep is None:
            time.sleep(0.005)
            return
        with self._changed:
            epoch = self.epoch
            self._ack(seen.stamp_ns)
            self._changed.wait_for(
                lambda: self._released > seen.stamp_ns or self.epoch != epoch, self.cfg.stale_joint_states
            )

    # -- the worker

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            epoch, cmd, as_of = job
            try:
                if self.lockstep_ns:
                    self._wait_released(as_of)
                if isinstance(cmd, Execute):
                    self._segment(epoch, cmd.index, returning=False)
                elif isinstance(cmd, ReturnHome):
                    self._segment(epoch, len(self.cfg.waypoints) - 1, returning=True)
            except Exception as exc:  # a bug: it must end in a hold, not a dead worker and the last motion going on
                reason = f"planner fault: {type(exc).__name__}: {exc} (the traceback is in the planner's log)"
                logger.exception("%s: holding", reason)
                self.stop_arm(reason)
                self.apply(Fault(reason))
            with self._lock:
                if self._jobs.empty():
                    self._busy = False
                    if self._lockstep is not None and self._released >= 0:
                        self._ack(self._released)  # idle: every grid time released is decided

    def _wait_released(self, stamp_ns: int) -> None:
        """Lockstep: wait (up to stale_joint_states of wall time) until the grid time ``stamp_ns`` is released."""
        with self._changed:
            self._changed.wait_for(lambda: self._released >= stamp_ns, self.cfg.stale_joint_states)

    def _segment(self, epoch: int, index: int, *, returning: bool) -> None:
        if not returning and self.cfg.follows_mouth(index):
            follow.run_mouth_segment(self, epoch, index)
        else:
            self.show(waiting="", mouth_target=None)
            execute.run_segment(self, epoch, index, returning=returning)

    # -- lockstep

    def join_lockstep(self, link: LockstepLink, auto_cycles: int = 0) -> None:
        """Take part in lockstep through ``link`` (the sim then waits for this planner); ``auto_cycles``: start
        that many cycles at the first grid time the monitor says ok (0: wait for planner/control)."""
        assert self.lockstep_ns, "join_lockstep needs a lockstep_ns"
        with self._lock:
            self._auto = auto_cycles
            self._lockstep = link
        self.advance()

    def advance(self) -> None:
        """Lockstep: release the grid times whose inputs are all in; start --auto cycles; acknowledge when idle."""
        with self._lock:
            if self._lockstep is None:
                return
            covered = self._lockstep.upstream_done()
            released = False
            while self._grid and self._grid[0].stamp_ns <= covered:
                js = self._grid.popleft()
                self._js, self._js_wall, self._released = js, time.monotonic(), js.stamp_ns
                released = True
            if not released:
                return
            start = self._auto if self._auto and (not self.cfg.require_safety or self.seq.safety is True) else 0
            self._auto -= start
            at = self._released
        if start:
            ok, message = self.apply(Start(cycles=start), as_of=at)
            if not ok:
                logger.error("--auto: start refused: %s", message)
        with self._lock:
            if not self._busy and self._lockstep is not None:
                self._ack(self._released)
            self._changed.notify_all()

    def _ack(self, stamp_ns: int) -> None:
        """Acknowledge the grid time ``stamp_ns`` (lockstep; under the lock): the sim may go on from it."""
        assert self._lockstep is not None
        self._lockstep.ack(stamp_ns)
        self._acked = (stamp_ns, time.monotonic())

    # -- outputs

    def publish_status(self, *, index: int | None = None, mode: str | None = None) -> None:
        with self._lock:
            seq, js, cfg = self.seq, self._js, self.cfg
            i = seq.index if index is None else index
            w = cfg.waypoints[min(i, len(cfg.waypoints) - 1)]
            running = seq.state in (State.RUNNING, State.RETURNING)
            status = PlannerStatus(
                stamp_ns=js.stamp_ns if js is not None else 0,
                state=seq.state.value,
                strategy=cfg.strategy,
                cycle=seq.cycle,
                cycles=seq.cycles,
                index=i,
                waypoint=w.name if seq.cycle else "",
                phase=w.phase if running else "none",
                mode=(mode or ("ptp" if seq.state is State.RETURNING else cfg.mode_of(i))) if running else "",
                progress=self._progress if running else (1.0 if seq.state is State.DONE else 0.0),
                reached=seq.reached,
                reached_position_error=self._reached_error[0],
                reached_orientation_error=self._reached_error[1],
                reason=seq.reason,
                waiting=self._waiting if seq.state is State.RUNNING else "",
                mouth_target=self._mouth_target if seq.state is State.RUNNING else None,
                speed_scale=self._speed_scale,
                mouth_distance=self._mouth_distance or self.mouth_distance_default,
            )
        self.out.status(status)

    # -- lifecycle

    def ready(self, ik_answers: Callable[[], bool]) -> bool:
        """Joint states are arriving, (require_safety) the safety monitor says ok and ``ik_answers()``."""
        with self._lock:
            if self._js is None:
                return False
            if self.cfg.require_safety and self.seq.safety is not True:
                return False  # none yet, or starting (its first heartbeats say fault), or latched
        return ik_answers()

    def close(self) -> None:
        if self._lockstep is not None:
            self._lockstep.close()
        with self._lock:
            self.epoch += 1
            self._active = None
            self._changed.notify_all()
        self._jobs.put(None)
        self._worker.join(timeout=self.cfg.ik_timeout + self.cfg.ik_reply_margin + 1.0)
