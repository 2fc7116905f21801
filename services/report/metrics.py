"""The paper's metrics (Table 2) and ours, from decoded messages. Pure: numpy and Pinocchio.

Each metric carries its value, unit, the paper's value and threshold where the
paper has them, and pass/fail. A metric whose data is missing has value None
and a note saying what is missing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from common.body import PAPER_FORCE_LIMIT_N
from common.messages import Contacts, IkStatus, JointState, Message, SafetyStatus, SimStatus
from common.model import RobotModel
from services.report.paper import paper_threshold, paper_value

Array = npt.NDArray[np.float64]

FEEDING_PHASES = ("approach", "contact")
"""Trajectory phases of the feeding segment (plate to mouth), where the spoon must stay level."""

MOTION_EPS = 1e-3  # rad/s: a joint faster than this counts as moving


@dataclass
class Metric:
    key: str
    name: str
    unit: str
    value: float | int | None
    paper: str = ""  # the paper's published value (Table 2 / §3), as text
    threshold: float | None = None  # pass if value < threshold (or == for counts with threshold 0)
    note: str = ""

    @property
    def passed(self) -> bool | None:
        if self.value is None or self.threshold is None:
            return None
        if self.threshold == 0:
            return self.value == 0
        return self.value < self.threshold


def per_estimator(ss: list[SafetyStatus]) -> dict[str, Array]:
    """Each estimator's filtered estimates over the heartbeats, N, by name.

    From ``estimator_names``/``estimator_filtered_n`` where the monitor reports them; a recording of an
    older monitor only has the deciding (or largest) estimate, under its ``estimator`` label.
    """
    out: dict[str, list[float]] = {}
    for m in ss:
        if m.estimator_names:
            for name, f in zip(m.estimator_names, m.estimator_filtered_n, strict=True):
                out.setdefault(name, []).append(f)
        else:
            out.setdefault(m.estimator, []).append(m.filtered_n)
    return {name: np.array(v, dtype=np.float64) for name, v in sorted(out.items())}


def _paper(key: str, name: str, unit: str, value: float | int | None, note: str = "") -> Metric:
    """A metric with the paper's published value and threshold (services/report/paper.py)."""
    return Metric(key, name, unit, value, paper_value(key), paper_threshold(key), note)


@dataclass
class Segment:
    """A stretch of sim time during which one trajectory executed."""

    trajectory_id: str
    phase: str
    waypoint: str
    t0: float  # s, sim time
    t1: float


@dataclass
class Report:
    metrics: list[Metric] = field(default_factory=list)
    segments: list[Segment] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    trip_images: list[str] = field(default_factory=list)  # file names of the scene drawn at each trip, next to it

    def to_json(self) -> dict[str, Any]:
        return {
            "metrics": [{**asdict(m), "passed": m.passed} for m in self.metrics],
            "segments": [asdict(s) for s in self.segments],
            "notes": list(self.notes),
            "trip_images": list(self.trip_images),
        }


def segments_from_status(status: list[Message]) -> list[Segment]:
    """Executing stretches from sim/status: one per trajectory id."""
    out: list[Segment] = []
    cur: Segment | None = None
    for s in status:
        if not isinstance(s, SimStatus):
            continue
        t = s.stamp_ns * 1e-9
        if s.state == "executing":
            if cur is None or cur.trajectory_id != s.trajectory_id:
                if cur is not None:
                    out.append(cur)
                cur = Segment(s.trajectory_id, s.phase, s.waypoint, t, t)
            cur.t1 = t
        elif cur is not None:
            cur.t1 = t
            out.append(cur)
            cur = None
    if cur is not None:
        out.append(cur)
    return out


def joint_arrays(states: list[Message]) -> tuple[Array, Array, Array]:
    """Times (s), positions (n, 6) rad and velocities (n, 6) rad/s, sorted by stamp."""
    js = sorted((m for m in states if isinstance(m, JointState)), key=lambda m: m.stamp_ns)
    if not js:
        return np.zeros(0), np.zeros((0, 6)), np.zeros((0, 6))
    t = np.array([m.stamp_ns for m in js], dtype=np.float64) * 1e-9
    return t, np.array([m.position for m in js]), np.array([m.velocity for m in js])


def trip_times(statuses: list[SafetyStatus]) -> list[float]:
    """Sim times (s) at which the safety status turned tripped (rising edges; a first status counts; none: [])."""
    out: list[float] = []
    before = ""
    for s in statuses:
        if s.state == "tripped" and before != "tripped":
            out.append(s.stamp_ns * 1e-9)
        before = s.state
    return out


def jerk_10hz(t: Array, v: Array) -> tuple[Array, Array]:
    """Joint jerk from velocities resampled at 10 Hz (the paper's logging rate): times, (n, 6) rad/s³."""
    if len(t) < 2 or t[-1] - t[0] < 0.4:
        return np.zeros(0), np.zeros((0, 6))
    grid = np.arange(t[0], t[-1], 0.1)
    vs = np.stack([np.interp(grid, t, v[:, j]) for j in range(6)], axis=1)
    acc = np.diff(vs, axis=0) / 0.1
    jerk = np.diff(acc, axis=0) / 0.1
    return grid[1:-1], jerk


def tilt_deg(robot: RobotModel, q: Array) -> Array:
    """Angle of the spoon's bowl normal (tool z) from world z, degrees, per configuration (n, 6)."""
    data = robot.new_data()
    out = np.empty(len(q))
    for i, qi in enumerate(q):
        z = robot.frame_pose(data, qi).rotation[:, 2]
        out[i] = np.degrees(np.arccos(np.clip(z[2], -1.0, 1.0)))
    return out


def lin_stretches(planner_status: list[Message]) -> list[tuple[str, float, float]]:
    """(waypoint, t0, t1) in sim s of each LIN segment the planner ran (state running, mode lin)."""
    out: list[tuple[str, float, float]] = []
    cur: list = []
    for s in planner_status:
        if getattr(s, "TYPE", "") != "PlannerStatus":
            continue
        t = s.stamp_ns * 1e-9  # type: ignore[attr-defined]
        running = s.state == "running" and s.mode == "lin"  # type: ignore[attr-defined]
        if running and cur and cur[0] == s.index:  # type: ignore[attr-defined]
            cur[3] = t
        else:
            if cur:
                out.append((cur[1], cur[2], t))
            cur = [s.index, s.waypoint, t, t] if running else []  # type: ignore[attr-defined]
    if cur:
        out.append((cur[1], cur[2], cur[3]))
    return out


def line_deviation_m(positions: Array) -> float:
    """Largest distance of tool positions (n, 3) from the straight line through the first and last, m."""
    if len(positions) < 3:
        return 0.0
    a, b = positions[0], positions[-1]
    d = b - a
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        return float(np.linalg.norm(positions - a, axis=1).max())
    u = d / n
    rel = positions - a
    along = np.clip(rel @ u, 0.0, n)
    return float(np.linalg.norm(rel - np.outer(along, u), axis=1).max())


def compute(
    *,
    joint_states: list[Message],
    contacts: list[Message],
    sim_status: list[Message],
    safety_status: list[Message],
    robot: RobotModel,
    planner_status: list[Message] | None = None,
    ik_status: list[Message] | None = None,
) -> Report:
    """Every metric the data allows; missing data gives a None value with a note."""
    rep = Report()
    t, q, v = joint_arrays(joint_states)
    rep.segments = segments_from_status(sim_status)
    missing_js = "no joint states" if len(t) == 0 else ""

    moving = np.flatnonzero(np.abs(v).max(axis=1) > MOTION_EPS) if len(t) else np.zeros(0, dtype=int)
    duration = float(t[moving[-1]] - t[moving[0]]) if len(moving) else (None if missing_js else 0.0)
    rep.metrics.append(_paper("total_time_s", "Total execution time (first to last motion)", "s", duration, missing_js))
    peak_v = float(np.abs(v).max()) if len(t) else None
    rep.metrics.append(_paper("peak_joint_velocity", "Peak joint velocity", "rad/s", peak_v, missing_js))

    _, jerk = jerk_10hz(t, v)
    peak_jerk = float(np.abs(jerk).max()) if len(jerk) else None
    rep.metrics.append(
        _paper(
            "peak_jerk",
            "Peak joint jerk (velocities resampled at 10 Hz, as the paper logged)",
            "rad/s³",
            peak_jerk,
            "" if peak_jerk is not None else "too few joint states",
        )
    )

    # Estimated force, per estimator name as the safety service reports it.
    ss = [m for m in safety_status if isinstance(m, SafetyStatus)]
    if ss:
        filtered = np.array([m.filtered_n for m in ss])
        rep.metrics.append(
            _paper("peak_estimated_force", "Peak estimated force (filtered)", "N", float(filtered.max()))
        )
        rep.metrics.append(
            _paper("mean_estimated_force", "Mean estimated force (filtered)", "N", float(filtered.mean()))
        )
        for name, f in per_estimator(ss).items():
            rep.metrics.append(Metric(f"peak_force_{name}", f"Peak estimated force, {name}", "N", float(f.max())))
            rep.metrics.append(Metric(f"mean_force_{name}", f"Mean estimated force, {name}", "N", float(f.mean())))
        trips = len(trip_times(ss))
        rep.metrics.append(_paper("safety_violations", "Safety violations (trips)", "", trips))
    else:
        note = "no safety/status in the recording (no safety service ran)"
        for key, name, unit in (
            ("peak_estimated_force", "Peak estimated force (filtered)", "N"),
            ("mean_estimated_force", "Mean estimated force (filtered)", "N"),
            ("safety_violations", "Safety violations (trips)", ""),
        ):
            rep.metrics.append(_paper(key, name, unit, None, note))

    # Spoon orientation in the feeding segment, on the actual joint states.
    feeding = [s for s in rep.segments if s.phase in FEEDING_PHASES]
    if len(t) and feeding:
        mask = np.zeros(len(t), dtype=bool)
        for s in feeding:
            mask |= (t >= s.t0) & (t < s.t1)  # at t1 the sim already reported the segment over
        tilt = tilt_deg(robot, q[mask]) if mask.any() else np.zeros(0)
        value = float(tilt.max()) if len(tilt) else None
        rep.metrics.append(
            _paper("feeding_orientation_deviation", "Spoon tilt from level, feeding phase (actual)", "deg", value)
        )
    else:
        rep.metrics.append(
            _paper(
                "feeding_orientation_deviation",
                "Spoon tilt from level, feeding phase (actual)",
                "deg",
                None,
                "no feeding-phase segment in sim/status" if len(t) else missing_js,
            )
        )

    # Straight-line deviation of the LIN segments, on the actual tool positions.
    lins = lin_stretches(planner_status or [])
    if len(t) and lins:
        data = robot.new_data()
        worst = 0.0
        for _name, t0, t1 in lins:
            sel = (t >= t0) & (t <= t1)
            if sel.sum() >= 3:
                pos = np.array([robot.frame_pose(data, qi).translation.copy() for qi in q[sel]])
                worst = max(worst, line_deviation_m(pos))
        rep.metrics.append(
            Metric(
                "lin_line_deviation_mm",
                "Tool deviation from the straight line, LIN segments",
                "mm",
                worst * 1e3,
                "",
                None,
            )
        )
    else:
        rep.metrics.append(
            Metric(
                "lin_line_deviation_mm",
                "Tool deviation from the straight line, LIN segments",
                "mm",
                None,
                "",
                None,
                "no planner/status with LIN segments in the recording" if len(t) else missing_js,
            )
        )

    cs = [m for m in contacts if isinstance(m, Contacts)]
    if cs:
        rep.metrics.append(
            Metric(
                "peak_true_person_force",
                "Peak true contact force on the person",
                "N",
                float(max(m.person_n for m in cs)),
                "",
                PAPER_FORCE_LIMIT_N,
            )
        )
        rep.metrics.append(
            Metric(
                "peak_true_contact_force",
                "Peak true contact force, any robot–scene contact",
                "N",
                float(max(m.max_n for m in cs)),
            )
        )
    else:
        rep.metrics.append(
            Metric(
                "peak_true_person_force",
                "Peak true contact force on the person",
                "N",
                None,
                "",
                PAPER_FORCE_LIMIT_N,
                "no sim/truth/contacts in the recording",
            )
        )
    rep.metrics.extend(ik_metrics(ik_status or []))
    return rep


def ik_metrics(statuses: list[Message]) -> list[Metric]:
    """IK calls and failures from the last ik/status recorded (the IK service's counters since it started)."""
    last = next((m for m in reversed(statuses) if isinstance(m, IkStatus)), None)
    if last is None:
        note = "no ik/status in the recording (no IK service ran, or one too old to publish its counters)"
        return [
            Metric("ik_calls", "IK calls", "", None, note=note),
            Metric("ik_failures", "IK failures (no solution or rejected)", "", None, note=note),
        ]
    detail = f"{last.rejected} rejected" + (f"; last: {last.last_error}" if last.last_error else "")
    return [
        Metric(
            "ik_calls",
            "IK calls",
            "",
            last.calls,
            note=f"{last.poses} poses, solve mean {last.mean_solve_ms:.2f} ms, max {last.max_solve_ms:.2f} ms",
        ),
        Metric(
            "ik_failures",
            "IK failures (no solution or rejected)",
            "",
            last.failures,
            note=detail if last.failures else "",
        ),
    ]
