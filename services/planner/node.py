"""The planner's Zenoh node: runs the sequencer, plans and sends segments, waits on joint_states.

Threading: Zenoh callbacks store the latest joint state and sim status, and
feed control commands and safety verdicts to the sequencer under one lock; one
worker thread plans a segment (IK over Zenoh), sends it and waits for it to
finish. Every command that stops the segment in flight (pause, abort, a safety
trip) bumps an epoch under the lock, so the worker never sends or reports
anything for a cancelled segment. Time is sim time from the joint states'
stamps; wall time only detects a silent sim.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import zenoh

from common.errors import DecodeError, ValidationError
from common.impact import ImpactModel
from common.keys import Keys
from common.lockstep import on_grid
from common.lockstep_link import Participant
from common.messages import (
    JointState,
    JointTrajectory,
    PersonPercept,
    PlannerCommand,
    PlannerReply,
    PlannerStatus,
    SafetyStatus,
    SimStatus,
)
from common.model import RobotModel
from common.plausible import UR5E_JOINT_VELOCITY, JointStateFilter, StampOrder, outside_workspace
from common.rejects import Rejects
from common.session import ik_answers
from common.trajectory import hold_trajectory
from services.planner.collision import SceneChecker
from services.planner.follow import Pace, run_mouth_segment
from services.planner.ik_client import ZenohIk
from services.planner.mouth import MouthEstimate, MouthFrame, MouthTracker
from services.planner.path import PlanningError, tilt, waypoint_errors
from services.planner.segments import IkClient, plan_segment, to_trajectory, waypoint_pose
from services.planner.sequencer import (
    Abort,
    Cancel,
    Command,
    Event,
    Execute,
    Hold,
    Pause,
    Resume,
    ReturnHome,
    Safety,
    SegmentDone,
    SegmentFailed,
    Sequencer,
    Start,
    State,
    transition,
)
from services.planner.task import PhaseLimit, PlannerConfig

logger = logging.getLogger(__name__)

SERVICE = "planner"
_TILT_EVERY_S = 0.004  # s of wall time between two spoon-tilt samples of a LIN segment
_START_MOVED_RAD = 2e-3  # rad: the arm further than this from a plan's start when it is sent: plan again (for up
# to stale_joint_states; then it is sent, and the sim refuses a start it cannot reach, with its reason)
JS_RESYNC_S = 2.0  # s of wall time without a plausible joint state: a restarted sim is taken (stale_joint_states)
Array = npt.NDArray[np.float64]


@dataclass(slots=True)
class Reached:
    """What one finished segment achieved, on the actual joint state."""

    waypoint: str
    mode: str
    duration: float  # s of sim time planned
    position_error: float  # m, tool to the waypoint's position
    orientation_error: float  # rad, tool to the waypoint's orientation
    max_tilt: float  # rad, largest spoon tilt seen on joint_states during the segment


@dataclass(slots=True)
class _Active:
    trajectory_id: str
    index: int
    mode: str
    phase: str
    sent_wall: float  # s, monotonic clock when sent (only to notice a sim that never takes it)
    duration: float
    started_ns: int | None = None  # sim time the sim accepted it (its first sim/status naming it)
    tilts: list[float] = field(default_factory=list)


class PlannerNode:
    """Serves planner/control and runs feeding cycles until :meth:`close`."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        cfg: PlannerConfig,
        robot: RobotModel,
        *,
        checker: SceneChecker | None,
        impact: ImpactModel | None,
        cycles: int,
        ik: IkClient | None = None,
        joint_velocity: Sequence[float] | float = UR5E_JOINT_VELOCITY,
        mouth_rest: tuple[Sequence[float], Sequence[float]] = ((0.57, 0.0, 0.26), (-1.0, 0.0, 0.0)),
        head_rest: Sequence[float] = (0.72, 0.0, 0.31),
        lockstep_ns: int = 0,
    ) -> None:
        """``lockstep_ns``: the lockstep grid period (0: real time); :meth:`join_lockstep` takes part."""
        self.session = session
        self.keys = keys
        self.cfg = cfg
        self.robot = robot
        self.checker = checker
        self.impact = impact  # the body-model speed limit every segment's timing obeys
        self.default_cycles = cycles
        self.ik: IkClient = ik or ZenohIk(
            session, keys, timeout=cfg.ik_timeout, margin=cfg.ik_reply_margin, lower=robot.lower, upper=robot.upper
        )
        self._data = robot.new_data()
        self._lock = threading.Lock()
        # Lockstep (common/lockstep.py): the worker decides only on grid times whose inputs are all in (the
        # joint state, the frames and the verdict of that time), and acknowledges one only once it has decided
        # on it; while it works, the sim waits. Guarded by _lock; _changed wakes the worker.
        self.lockstep_ns = lockstep_ns
        self._lockstep: Participant | None = None
        self._changed = threading.Condition(self._lock)
        self._grid: deque[JointState] = deque(maxlen=1000)  # grid-time joint states received, not yet released
        self._released = -1  # ns, the newest grid time released to the worker (its _js)
        self._acked = (-1, 0.0)  # lockstep: the newest grid time this planner acknowledged (ns), and when (monotonic s)
        self._busy = False  # a job is queued or running: the worker acknowledges (pause), not the callbacks
        self._auto = 0  # cycles to start at the first released grid time with the monitor's ok (--auto)
        self.seq = Sequencer(n_waypoints=len(cfg.waypoints), require_safety=cfg.require_safety)
        self._epoch = 0
        self._holds = 0
        self._starts = 0  # accepted starts: trajectory ids stay unique when a new start repeats a cycle's ids
        self._js: JointState | None = None
        self._js_wall = 0.0
        self._tilt_wall = 0.0  # monotonic s of the last tilt sample
        # A forged or replayed joint state would become the state a segment is planned from and judged on.
        self._js_filter = JointStateFilter(
            robot.lower, robot.upper, velocity=joint_velocity, resync_after_s=JS_RESYNC_S
        )
        self._sim: SimStatus | None = None
        self._sim_order = StampOrder(strict=False, resync_after_s=1.0)  # an old status must not read as the latest
        self._active: _Active | None = None
        self._progress = 0.0
        self.reached: deque[Reached] = deque(maxlen=64)  # the last waypoints reached; bounded: a node runs for days
        self._reached_error = (0.0, 0.0)  # m, rad: the last waypoint reached, on the actual pose
        self._jobs: queue.Queue[tuple[int, Command, int] | None] = queue.Queue()  # epoch, command, as of (ns)
        # The perceived mouth (perception/person only): the mouth-frame waypoints follow it (issue 13).
        self.mouth_rest = MouthFrame(
            np.array(mouth_rest[0], dtype=np.float64), np.array(mouth_rest[1], dtype=np.float64)
        )
        self.head_rest = np.array(head_rest, dtype=np.float64)
        self._mouth = MouthTracker(cfg.mouth)
        self._person_order = StampOrder(strict=False, resync_after_s=1.0)
        self.lead_wall = cfg.mouth.lead_s  # s of wall time the follower plans ahead; grows with slow planning
        self.pace = Pace()  # the sim's pace, from joint-state arrivals (the mouth follower's hand-over times)
        self.waiting = ""  # what the planner waits for before the spoon goes on ('' none): planner/status
        self.mouth_target: tuple[float, ...] | None = None  # where a mouth-frame segment takes the spoon now

        self.pub_traj = session.declare_publisher(
            keys.trajectory,
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
        )
        self.pub_status = session.declare_publisher(keys.planner_status)
        self.pub_errors = session.declare_publisher(keys.errors(SERVICE), reliability=zenoh.Reliability.RELIABLE)
        self.rejects = Rejects(
            self.pub_errors, SERVICE, lambda: self._js.stamp_ns if self._js is not None else 0, logger
        )
        self._worker = threading.Thread(target=self._work, name="planner-worker", daemon=True)
        self._worker.start()
        self._subs = [
            session.declare_subscriber(keys.joint_states, self._on_joint_state),
            session.declare_subscriber(keys.sim_status, self._on_sim_status),
            session.declare_subscriber(keys.safety_status, self._on_safety),
            session.declare_subscriber(keys.person, self._on_person),
        ]
        self._control = session.declare_queryable(keys.planner_control, self._on_control)
        logger.info(
            "planner ready: %d waypoints, strategy %s, control on %s",
            len(cfg.waypoints),
            cfg.strategy,
            keys.planner_control,
        )

    # -- inputs (Zenoh threads)

    def _on_joint_state(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        js = self.rejects.decoded(JointState, payload, str(sample.key_expr), "bad joint state ignored")
        if js is None:
            return
        now = time.monotonic()
        grid = False
        with self._lock:
            why = self._js_filter.check(js, now)
            if why is None and self.lockstep_ns:
                grid = on_grid(js.stamp_ns, self.lockstep_ns)
                if grid:
                    self._grid.append(js)  # released to the worker with the frames and verdict of its time
            elif why is None:
                self._js, self._js_wall = js, now
                self.pace.add(now, js.stamp_ns * 1e-9)
            if why is None:
                due = self.lockstep_ns > 0 or now - self._tilt_wall >= _TILT_EVERY_S  # lockstep: every state
                if self._active is not None and self._active.mode == "lin" and due:
                    # Sampled, not every state: at a sim speed of 8 the states come at 2 kHz, and the worker
                    # thread that plans the mouth follower's motions needs the interpreter more.
                    self._tilt_wall = now
                    pose = self.robot.frame_pose(self._data, np.array(js.position))
                    self._active.tilts.append(tilt(pose.rotation))
        if why is not None:
            self.rejects.report(str(sample.key_expr), f"implausible joint state ignored: {why}", len(payload))
        if grid:
            self._advance()

    def _on_sim_status(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        st = self.rejects.decoded(SimStatus, payload, str(sample.key_expr), "bad sim status ignored")
        if st is None:
            return
        with self._lock:
            why = self._sim_order.problem(st.stamp_ns, time.monotonic(), what="sim status")
            if why is None:
                self._sim_order.accept(st.stamp_ns, time.monotonic())
        if why is not None:
            self.rejects.report(str(sample.key_expr), f"implausible sim status ignored: {why}", len(payload))
            return
        with self._lock:
            self._sim = st
            active = self._active
            if active is not None and active.started_ns is None and st.trajectory_id == active.trajectory_id:
                active.started_ns = st.started_ns if st.started_ns > 0 else st.stamp_ns  # when it began

    def _on_person(self, sample: zenoh.Sample) -> None:
        try:
            self._take_person(sample)
        finally:
            self._arrived(self.keys.person)  # taken: an ack that counts it may release its grid time

    def _take_person(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        p = self.rejects.decoded(PersonPercept, payload, str(sample.key_expr), "bad person percept ignored")
        if p is None:
            return
        with self._lock:
            why = self._person_order.problem(p.stamp_ns, time.monotonic(), what="person percept") or outside_workspace(
                "PersonPercept", {"head_center": p.head_center, "mouth": p.mouth, "hand_center": p.hand_center}
            )
            if why is None:
                self._person_order.accept(p.stamp_ns, time.monotonic())
                self._mouth.on_percept(p, 0.0 if self.lockstep_ns else time.monotonic())
        if why is not None:
            self.rejects.report(str(sample.key_expr), f"implausible person percept ignored: {why}", len(payload))

    def mouth_estimate(self, t: float | None = None) -> MouthEstimate:
        """The perceived mouth at sim time ``t`` s (default: the latest joint state's)."""
        with self._lock:
            if t is None:
                t = self._js.stamp_ns * 1e-9 if self._js is not None else 0.0
            return self._mouth.estimate(t, None if self.lockstep_ns else time.monotonic())  # lockstep: sim time only

    def _new_active(self, tid: str, index: int, mode: str, phase: str, duration: float) -> _Active:
        return _Active(tid, index, mode, phase, time.monotonic(), duration)

    def _on_safety(self, sample: zenoh.Sample) -> None:
        try:
            self._take_safety(sample)
        finally:
            self._arrived(self.keys.safety_status)

    def _take_safety(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        st = self.rejects.decoded(SafetyStatus, payload, str(sample.key_expr), "bad safety status ignored")
        if st is None:
            return
        ok = st.state == "ok"
        if ok == self.seq.safety:
            return  # no change (the heartbeat repeats itself)
        self.apply(Safety(ok=ok, reason="" if ok else f"{st.state}: {st.reason or st.estimator}"), as_of=st.stamp_ns)

    def _on_control(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            cmd = PlannerCommand.decode(payload)
        except (DecodeError, ValidationError) as exc:
            report = self.rejects.report(self.keys.planner_control, f"malformed command: {exc}", len(payload))
            query.reply_err(report.encode())
            return
        events: dict[str, Event] = {
            "start": Start(cycles=cmd.cycles or self.default_cycles),
            "pause": Pause(),
            "resume": Resume(),
            "abort": Abort(),
        }
        event = events.get(cmd.command)
        if event is None:  # status
            ok, message = True, self.seq.reason
        else:
            ok, message = self.apply(event)
        query.reply(
            self.keys.planner_control, PlannerReply(ok=ok, state=self.seq.state.value, message=message).encode()
        )

    # -- the sequencer

    def apply(self, event: Event, epoch: int | None = None, *, as_of: int | None = None) -> tuple[bool, str]:
        """Feed ``event`` to the sequencer and carry out its commands; ``epoch``: ignore if stale.

        ``as_of``: the sim time (ns) the event belongs to; in lockstep a job it starts plans from the state of
        that grid time or later (default: the newest released).
        """
        with self._lock:
            if as_of is None:
                as_of = self._released
            if epoch is not None and epoch != self._epoch:
                return False, "stale"
            before = self.seq
            tr = transition(self.seq, event)
            self.seq = tr.seq
            if isinstance(event, Start) and tr.accepted:
                self._starts += 1
            for cmd in tr.commands:
                if isinstance(cmd, Cancel):
                    self._epoch += 1
                    self._active = None
                    self._changed.notify_all()
                elif isinstance(cmd, Hold):
                    self._hold(cmd.reason)
                else:
                    self._busy = True
                    self._jobs.put((self._epoch, cmd, as_of))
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
        self.put_trajectory(hold_trajectory(f"planner-hold-{self._holds}", SERVICE, js.position, js.stamp_ns))
        logger.info("hold sent (%s)", reason)

    # -- the worker

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            epoch, cmd, as_of = job
            if self.lockstep_ns:
                self._wait_released(as_of)
            if isinstance(cmd, Execute):
                self._run_segment(epoch, cmd.index, returning=False)
            elif isinstance(cmd, ReturnHome):
                self._run_segment(epoch, len(self.cfg.waypoints) - 1, returning=True)
            with self._lock:
                if self._jobs.empty():
                    self._busy = False
                    if self._lockstep is not None and self._released >= 0:
                        self._ack(self._released)  # idle: every grid time released is decided

    # -- lockstep

    def join_lockstep(self, auto_cycles: int = 0) -> None:
        """Take part in lockstep (the sim then waits for this planner); ``auto_cycles``: start that many cycles at
        the first grid time the monitor says ok (0: wait for planner/control)."""
        assert self.lockstep_ns, "join_lockstep needs a lockstep_ns"
        with self._lock:
            self._auto = auto_cycles
        participant = Participant(
            self.session,
            self.keys,
            "planner",
            on_change=self._advance,
            outputs=(self.keys.trajectory,),
            watched=(self.keys.person, self.keys.safety_status),
        )
        with self._lock:
            self._lockstep = participant
        self._advance()

    def _advance(self) -> None:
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

    def put_trajectory(self, traj: JointTrajectory) -> None:
        """Send ``traj`` to the sim (in lockstep counted, so the next acknowledgement vouches for it)."""
        self.pub_traj.put(traj.encode())
        if self._lockstep is not None:
            self._lockstep.sent(self.keys.trajectory)

    def _arrived(self, key: str) -> None:
        if self._lockstep is not None:
            self._lockstep.arrived(key)

    def _wait_released(self, stamp_ns: int) -> None:
        """Lockstep: wait (up to stale_joint_states of wall time) until the grid time ``stamp_ns`` is released."""
        with self._changed:
            self._changed.wait_for(lambda: self._released >= stamp_ns, self.cfg.stale_joint_states)

    def pause(self, seen: JointState) -> None:
        """The worker has decided on ``seen`` and waits for the next state: 5 ms of wall time, or in lockstep the
        acknowledgement of ``seen`` and the next grid time released (or a cancel; at most stale_joint_states of
        wall time, after which the caller finds the state stale). In lockstep the worker thus decides on every
        grid time exactly once."""
        if self._lockstep is None:
            time.sleep(0.005)
            return
        with self._changed:
            epoch = self._epoch
            self._ack(seen.stamp_ns)
            self._changed.wait_for(
                lambda: self._released > seen.stamp_ns or self._epoch != epoch, self.cfg.stale_joint_states
            )

    def _ack(self, stamp_ns: int) -> None:
        """Acknowledge the grid time ``stamp_ns`` (lockstep; under the lock): the sim may go on from it."""
        assert self._lockstep is not None
        self._lockstep.ack(stamp_ns)
        self._acked = (stamp_ns, time.monotonic())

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

    def _limit(self, phase: str, returning: bool) -> PhaseLimit:
        if not returning:
            return self.cfg.limits.of(phase)
        t, k = self.cfg.limits.transport, self.cfg.abort_speed_scale
        return PhaseLimit(t.joint_velocity * k, t.joint_acceleration * k, t.tool_speed * k, t.joint_jerk * k)

    def _fail(self, epoch: int, key: str, reason: str, *, preempted: bool = False) -> None:
        if epoch != self._epoch:
            return
        self.rejects.report(key, reason)
        self.apply(SegmentFailed(reason, preempted), epoch)

    def _run_segment(self, epoch: int, index: int, *, returning: bool) -> None:
        if not returning and self.cfg.follows_mouth(index):
            run_mouth_segment(self, epoch, index)
            return
        self.waiting, self.mouth_target = "", None
        w = self.cfg.waypoints[index]
        mode = "ptp" if returning else self.cfg.mode_of(index)
        js, js_wall = self.recent_joint_state()
        if js is None or self.joint_states_stale(js, js_wall):
            self._fail(epoch, self.keys.joint_states, f"{w.name}: no recent robot/joint_states: is the sim running?")
            return
        self._progress = 0.0
        self.publish_status(index=index, mode=mode)
        deadline = time.monotonic() + self.cfg.stale_joint_states
        while True:
            try:
                seg = plan_segment(
                    self.cfg,
                    self.robot,
                    self.ik,
                    index=index,
                    mode=mode,
                    q_now=np.array(js.position),
                    limit=self._limit(w.phase, returning),
                    checker=self.checker,
                    impact=self.impact,
                )
            except PlanningError as exc:
                self._fail(epoch, self.keys.ik_query, f"{w.name} ({mode}): {exc}")
                return
            with self._lock:
                latest = self._js or js
            moved = float(np.max(np.abs(np.subtract(latest.position, js.position))))
            if moved <= _START_MOVED_RAD or time.monotonic() > deadline:
                break
            # The arm is not where the plan starts: states that queued while this process stood still (a
            # SIGSTOP, a stall) were still coming in. Plan again from the latest, rather than have the sim
            # refuse a start it cannot reach in the first point's time.
            logger.info(
                "%s: the arm moved %.4f rad while planning; planning again from the latest state", w.name, moved
            )
            js = latest
        cycle = self.seq.cycle
        # Unique per process: a monitor that mirrors trajectories by id must never mistake one for another.
        tid = f"planner-s{self._starts}-c{cycle}-{index}-{w.name}" + ("-return" if returning else "")
        with self._lock:
            if epoch != self._epoch:
                return  # cancelled while planning: send nothing
            latest = self._js or js
            traj = to_trajectory(seg, trajectory_id=tid, stamp_ns=latest.stamp_ns, phase=w.phase)
            self.put_trajectory(traj)
            self._active = _Active(tid, index, mode, w.phase, time.monotonic(), seg.path.timing.duration)
        logger.info(
            "sent %s: %s %s, %d points, %.2f s (limited by %s, peak %.3f rad/s, tool %.3f m/s, body model %.2f)",
            tid,
            mode,
            w.phase,
            len(traj.points),
            seg.path.timing.duration,
            seg.path.timing.limited_by,
            seg.path.timing.peak_joint_velocity,
            seg.path.timing.peak_tool_speed,
            seg.path.timing.peak_approach_use,
        )
        self._wait(epoch, seg.goal, index, mode, seg.path.timing.duration)

    def _wait(self, epoch: int, goal: Array, index: int, mode: str, duration: float) -> None:
        """Wait on joint_states (sim time) until the goal is reached, a deadline passes or the segment is cancelled."""
        cfg = self.cfg
        seen_ours = False
        while True:
            with self._lock:
                if epoch != self._epoch or self._active is None:
                    return
                active, js, js_wall, st = self._active, self._js, self._js_wall, self._sim
            assert js is not None
            if self.joint_states_stale(js, js_wall):
                self._fail(epoch, self.keys.joint_states, f"no robot/joint_states for {cfg.stale_joint_states:g} s")
                return
            if st is not None and st.trajectory_id == active.trajectory_id:
                seen_ours = True
                if st.state == "rejected":
                    self._fail(epoch, self.keys.trajectory, f"the sim rejected {active.trajectory_id}: {st.reason}")
                    return
            elif seen_ours and st is not None and st.state in ("executing", "holding"):
                reason = f"preempted by {st.trajectory_id or 'another sender'} ({st.reason or st.state})"
                self._fail(epoch, self.keys.trajectory, reason, preempted=True)
                return
            if active.started_ns is None:
                if time.monotonic() - active.sent_wall > cfg.stale_joint_states:
                    reason = f"the sim did not take {active.trajectory_id} within {cfg.stale_joint_states:g} s"
                    self._fail(epoch, self.keys.trajectory, reason)
                    return
                self.pause(js)
                continue
            # Sim time since the sim accepted the trajectory: the sim may run in bursts (catching up with
            # --speed), so the time the planner sent it says little.
            elapsed = (js.stamp_ns - active.started_ns) * 1e-9
            self._progress = min(max(elapsed / duration, 0.0), 1.0)
            error = float(np.max(np.abs(np.array(js.position) - goal)))
            if elapsed >= duration and error <= cfg.goal_tolerance:
                self._finish(epoch, active, js, index, mode)
                return
            if elapsed > duration + cfg.goal_time_tolerance:
                reason = (
                    f"{cfg.waypoints[index].name}: goal not reached {cfg.goal_time_tolerance:g} s after the "
                    f"segment's end (joint error {error:.4f} rad > {cfg.goal_tolerance:g})"
                )
                self._fail(epoch, self.keys.joint_states, reason)
                return
            self.pause(js)  # the deadline above is in sim time

    def _finish(self, epoch: int, active: _Active, js: JointState, index: int, mode: str) -> None:
        w = self.cfg.waypoints[index]
        pose = self.robot.frame_pose(self._data, np.array(js.position))
        perr, rerr = waypoint_errors(pose, waypoint_pose(w))
        max_tilt = max(active.tilts, default=tilt(pose.rotation))
        with self._lock:
            if epoch != self._epoch:
                return
            self._active = None
            self.reached.append(Reached(w.name, mode, active.duration, perr, rerr, max_tilt))
            self._reached_error = (perr, rerr)
        logger.info(
            "reached %s: position error %.2f mm, orientation error %.3f deg, max tilt %.2f deg",
            w.name,
            perr * 1e3,
            np.degrees(rerr),
            np.degrees(max_tilt),
        )
        self.apply(SegmentDone(), epoch)

    # -- outputs

    def publish_status(self, *, index: int | None = None, mode: str | None = None) -> None:
        seq = self.seq
        i = seq.index if index is None else index
        w = self.cfg.waypoints[min(i, len(self.cfg.waypoints) - 1)]
        js = self._js
        running = seq.state in (State.RUNNING, State.RETURNING)
        status = PlannerStatus(
            stamp_ns=js.stamp_ns if js is not None else 0,
            state=seq.state.value,
            strategy=self.cfg.strategy,
            cycle=seq.cycle,
            cycles=seq.cycles,
            index=i,
            waypoint=w.name if seq.cycle else "",
            phase=w.phase if running else "none",
            mode=(mode or ("ptp" if seq.state is State.RETURNING else self.cfg.mode_of(i))) if running else "",
            progress=self._progress if running else (1.0 if seq.state is State.DONE else 0.0),
            reached=seq.reached,
            reached_position_error=self._reached_error[0],
            reached_orientation_error=self._reached_error[1],
            reason=seq.reason,
            waiting=self.waiting if seq.state is State.RUNNING else "",
            mouth_target=self.mouth_target if seq.state is State.RUNNING else None,
        )
        self.pub_status.put(status.encode())

    # -- lifecycle

    def ready(self) -> bool:
        """Joint states are arriving, the IK service answers and (require_safety) the safety monitor says ok."""
        if self._js is None:
            return False
        if self.cfg.require_safety and self.seq.safety is not True:
            return False  # none yet, or starting (its first heartbeats say fault), or latched
        return self.ik_answers()

    def ik_answers(self) -> bool:
        """The IK service answers an FK query within 0.5 s."""
        return ik_answers(self.session, self.keys.ik_fk, 0.5)

    def close(self) -> None:
        if self._lockstep is not None:
            self._lockstep.close()
        self._control.undeclare()
        for sub in self._subs:
            sub.undeclare()
        with self._lock:
            self._epoch += 1
            self._active = None
            self._changed.notify_all()
        self._jobs.put(None)
        self._worker.join(timeout=self.cfg.ik_timeout + self.cfg.ik_reply_margin + 1.0)
