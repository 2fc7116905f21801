"""Joint trajectory interpolation and validation, in the manner of ros2_control's JTC.

Pure: numpy only, time passed in. A trajectory is turned into a list of
polynomial segments starting at the current state:

* quintic between two points that both give accelerations (the current state
  counts as giving zero acceleration),
* cubic Hermite otherwise. Missing velocities are derived: zero at the last
  point, and at an interior point the mean of the two neighbouring segment
  slopes when they agree in sign, else zero (no overshoot at a turn).

After the last point the reference holds the last position.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from common.errors import TrajectoryRejected
from common.messages import JOINT_NAMES, JointTrajectory, TrajectoryPoint

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Limits:
    """Joint limits the sim enforces on every trajectory."""

    lower: Array  # rad (6,)
    upper: Array  # rad (6,)
    velocity: Array  # rad/s (6,)
    start_tolerance: float  # rad, max distance of a t=0 first point from the current state
    samples_per_segment: int  # interpolated samples checked per segment


@dataclass(frozen=True, slots=True)
class Segment:
    """Polynomial on [t0, t1]: q(t) = sum_k c[k] * (t - t0)**k, c of shape (deg+1, 6)."""

    t0: float
    t1: float
    coeffs: Array
    # The derivative's and the second derivative's coefficients, worked out once: the sim and the monitor evaluate
    # a segment several times a joint state.
    _d1: Array = field(init=False, repr=False, compare=False)
    _d2: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = self.coeffs
        k = np.arange(c.shape[0], dtype=np.float64)[:, None]
        object.__setattr__(self, "_d1", (k * c)[1:])
        object.__setattr__(self, "_d2", (k[2:] * (k[2:] - 1)) * c[2:])

    def eval(self, t: float) -> tuple[Array, Array, Array]:
        """Position, velocity, acceleration at time t (clamped to the segment)."""
        s = min(max(t - self.t0, 0.0), self.t1 - self.t0)
        c = self.coeffs
        n = c.shape[0]
        powers = s ** _EXPONENTS[:n] if n <= len(_EXPONENTS) else s ** np.arange(n, dtype=np.float64)
        qdd = powers[: n - 2] @ self._d2 if n > 2 else np.zeros(c.shape[1])
        return powers @ c, powers[: n - 1] @ self._d1, qdd


_EXPONENTS = np.arange(8, dtype=np.float64)  # s**k for the cubic and quintic segments (and any up to degree 7)


def _cubic(q0: Array, v0: Array, q1: Array, v1: Array, h: float) -> Array:
    c2 = (3 * (q1 - q0) - (2 * v0 + v1) * h) / h**2
    c3 = (2 * (q0 - q1) + (v0 + v1) * h) / h**3
    return np.stack([q0, v0, c2, c3])


def _quintic(q0: Array, v0: Array, a0: Array, q1: Array, v1: Array, a1: Array, h: float) -> Array:
    h2, h3, h4, h5 = h**2, h**3, h**4, h**5
    c3 = (20 * (q1 - q0) - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h2) / (2 * h3)
    c4 = (30 * (q0 - q1) + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h2) / (2 * h4)
    c5 = (12 * (q1 - q0) - 6 * (v1 + v0) * h - (a0 - a1) * h2) / (2 * h5)
    return np.stack([q0, v0, a0 / 2, c3, c4, c5])


@dataclass(frozen=True, slots=True)
class Plan:
    """A validated trajectory as segments in time since it was accepted."""

    segments: tuple[Segment, ...]
    final: Array  # rad, held after the end

    @property
    def duration(self) -> float:
        return self.segments[-1].t1 if self.segments else 0.0

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """Reference (q, qd, qdd) at t seconds after acceptance."""
        if not self.segments or t >= self.duration:
            z = np.zeros_like(self.final)
            return self.final.copy(), z, z.copy()
        for seg in self.segments:
            if t <= seg.t1:
                return seg.eval(t)
        raise AssertionError("unreachable")


def reorder(traj: JointTrajectory) -> tuple[Array, list[Array | None], list[Array | None], Array]:
    """Positions/velocities/accelerations in JOINT_NAMES order, and the times."""
    if sorted(traj.joint_names) != sorted(JOINT_NAMES):
        raise TrajectoryRejected(
            f"joint_names must be the six UR5e joints {list(JOINT_NAMES)}, got {list(traj.joint_names)}"
        )
    perm = [traj.joint_names.index(n) for n in JOINT_NAMES]
    pos = np.array([[p.positions[i] for i in perm] for p in traj.points])
    vel = [None if p.velocities is None else np.array([p.velocities[i] for i in perm]) for p in traj.points]
    acc = [None if p.accelerations is None else np.array([p.accelerations[i] for i in perm]) for p in traj.points]
    times = np.array([p.time_from_start for p in traj.points])
    return pos, vel, acc, times


def _derive_velocities(q: Array, times: Array, given: list[Array | None], v_start: Array) -> list[Array]:
    """Velocities at every knot (knot 0 is the current state)."""
    n = len(q)
    out: list[Array] = []
    for i in range(n):
        if given[i] is not None:
            out.append(given[i])  # type: ignore[arg-type]
        elif i == 0:
            out.append(v_start)
        elif i == n - 1:
            out.append(np.zeros(q.shape[1]))
        else:
            s0 = (q[i] - q[i - 1]) / (times[i] - times[i - 1])
            s1 = (q[i + 1] - q[i]) / (times[i + 1] - times[i])
            v = np.where(np.sign(s0) == np.sign(s1), 0.5 * (s0 + s1), 0.0)
            out.append(v)
    return out


# rad/s: an arm slower than this on every joint starts a new trajectory from rest. The sim's executor and the
# safety monitor's mirror both plan that way, so they draw the same path: the mirror sees only the measured
# velocity (noise, 0.002 rad/s here) and took it as zero, while the sim planned from the true one; on a 24 s
# goto 0.008 rad/s of difference put the two tool references 39 mm apart (a false tracking trip at 6 mm).
REST_VELOCITY = 0.01


def start_velocity(v: Array) -> Array:
    """The velocity a new trajectory is planned from: ``v``, or zero below REST_VELOCITY on every joint."""
    return v if float(np.max(np.abs(v))) > REST_VELOCITY else np.zeros_like(v)


def plan_trajectory(traj: JointTrajectory, q_now: Array, v_now: Array, limits: Limits) -> Plan:
    """Validate ``traj`` against the current state and limits; raise TrajectoryRejected with a reason."""
    pos, vel, acc, times = reorder(traj)
    lo, hi, vmax = limits.lower, limits.upper, limits.velocity
    for i, q in enumerate(pos):
        bad = np.flatnonzero((q < lo) | (q > hi))
        if bad.size:
            j = int(bad[0])
            raise TrajectoryRejected(
                f"points[{i}] {JOINT_NAMES[j]} = {q[j]:.4f} rad is outside its limits [{lo[j]:.4f}, {hi[j]:.4f}]"
            )
        if vel[i] is not None:
            over = np.flatnonzero(np.abs(vel[i]) > vmax)  # type: ignore[arg-type]
            if over.size:
                j = int(over[0])
                raise TrajectoryRejected(
                    f"points[{i}] {JOINT_NAMES[j]} velocity {vel[i][j]:.3f} rad/s exceeds the limit {vmax[j]:.3f}"  # type: ignore[index]
                )

    # Knot 0 is the current state, unless the first point is at t = 0 (then it
    # must already be where the arm is).
    if times[0] == 0.0:
        dev = np.abs(pos[0] - q_now)
        if dev.max() > limits.start_tolerance:
            j = int(np.argmax(dev))
            raise TrajectoryRejected(
                f"first point at t=0 is {dev[j]:.4f} rad from the current {JOINT_NAMES[j]} position "
                f"(tolerance {limits.start_tolerance} rad); start the trajectory at the current state "
                "or give the first point a time_from_start > 0"
            )
        kq, kv, ka, kt = pos, list(vel), list(acc), times
        kv[0] = kv[0] if kv[0] is not None else v_now
    else:
        kq = np.vstack([q_now, pos])
        kv = [v_now, *vel]
        ka = [np.zeros(6), *acc]
        kt = np.concatenate([[0.0], times])

    v_knots = _derive_velocities(kq, kt, kv, v_now)
    if all(a is not None for a in ka):  # the planner's trajectories: every segment a quintic, built at once
        return _quintic_plan(kq, np.array(v_knots), np.array(ka), np.asarray(kt, dtype=np.float64), limits)
    segments = []
    for i in range(len(kq) - 1):
        h = float(kt[i + 1] - kt[i])
        if ka[i] is not None and ka[i + 1] is not None:
            c = _quintic(kq[i], v_knots[i], ka[i], kq[i + 1], v_knots[i + 1], ka[i + 1], h)  # type: ignore[arg-type]
        else:
            c = _cubic(kq[i], v_knots[i], kq[i + 1], v_knots[i + 1], h)
        seg = Segment(float(kt[i]), float(kt[i + 1]), c)
        _check_samples(seg, i, limits)
        segments.append(seg)
    return Plan(segments=tuple(segments), final=kq[-1].copy())


def _quintic_plan(q: Array, v: Array, a: Array, t: Array, limits: Limits) -> Plan:
    """The quintic segments through the knots q, v, a (m + 1, 6) at times t (m + 1,), checked as
    :func:`_check_samples` checks each, in a few array operations for all (a segment at a time, a 162-point
    trajectory held the sim's loop for 100 ms, long enough for the monitor to fault on stale joint states)."""
    h = np.diff(t)[:, None]  # (m, 1)
    q0, q1, v0, v1, a0, a1 = q[:-1], q[1:], v[:-1], v[1:], a[:-1], a[1:]
    h2, h3, h4, h5 = h**2, h**3, h**4, h**5
    c3 = (20 * (q1 - q0) - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h2) / (2 * h3)
    c4 = (30 * (q0 - q1) + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h2) / (2 * h4)
    c5 = (12 * (q1 - q0) - 6 * (v1 + v0) * h - (a0 - a1) * h2) / (2 * h5)
    coeffs = np.stack([q0, v0, a0 / 2, c3, c4, c5], axis=1)  # (m, 6 coefficients, 6 joints)
    n = limits.samples_per_segment
    degree = np.arange(6)
    powers = (h * (np.arange(n + 1) / n))[:, :, None] ** degree  # (m, n + 1, 6)
    pos = np.einsum("mkd,mdj->mkj", powers, coeffs)
    vel = np.einsum("mkd,mdj->mkj", powers[:, :, :-1] * degree[1:], coeffs[:, 1:])
    over = np.abs(vel) > limits.velocity * (1 + 1e-9)
    out = (pos < limits.lower) | (pos > limits.upper)
    for i in np.flatnonzero(over.any(axis=(1, 2)) | out.any(axis=(1, 2)))[:1]:  # the first bad segment, as the loop
        _check_samples(Segment(float(t[i]), float(t[i + 1]), coeffs[i]), int(i), limits)
    segments = tuple(Segment(float(t[i]), float(t[i + 1]), coeffs[i]) for i in range(len(h)))
    return Plan(segments=segments, final=q[-1].copy())


def _check_samples(seg: Segment, index: int, limits: Limits) -> None:
    """Velocity and position limits at ``samples_per_segment`` + 1 evenly spaced times, evaluated at once (a
    sample at a time, a 162-point trajectory took the sim's loop 100 ms, long enough for the monitor to fault)."""
    n = limits.samples_per_segment
    c = seg.coeffs
    degree = np.arange(c.shape[0])
    dt = (seg.t1 - seg.t0) * np.arange(n + 1) / n
    powers = dt[:, None] ** degree  # (n + 1, deg + 1)
    q = powers @ c
    qd = (powers[:, :-1] * degree[1:]) @ c[1:]
    over = np.abs(qd) > limits.velocity * (1 + 1e-9)
    if over.any():
        k, j = (int(v[0]) for v in np.nonzero(over))
        raise TrajectoryRejected(
            f"segment {index} ({seg.t0:.3f}-{seg.t1:.3f} s) needs {abs(qd[k, j]):.3f} rad/s on {JOINT_NAMES[j]}, "
            f"over its limit {limits.velocity[j]:.3f} rad/s; give the points more time"
        )
    out = (q < limits.lower) | (q > limits.upper)
    if out.any():
        k, j = (int(v[0]) for v in np.nonzero(out))
        raise TrajectoryRejected(
            f"segment {index} interpolates {JOINT_NAMES[j]} to {q[k, j]:.4f} rad, outside its limits"
        )


def hold_plan(q: Array) -> Plan:
    """Hold ``q`` from now on."""
    return Plan(segments=(), final=np.array(q, dtype=np.float64))


def stop_plan(q: Array, v: Array, deceleration: float, *, duration: float | None = None) -> Plan:
    """A controlled stop (IEC 60204-1 stop category 2) from position ``q`` and velocity ``v`` to rest.

    Every joint slows together, its velocity falling as v (1 - 3 s^2 + 2 s^3) with s = t / T, so the
    acceleration starts and ends at zero and peaks at 1.5 |v| / T. T = 1.5 max|v| / ``deceleration`` keeps
    every joint within ``deceleration`` (rad/s^2), unless ``duration`` gives T (the safety monitor draws the
    sim's stop from the duration the sim reports). The arm comes to rest v T / 2 beyond ``q``."""
    q, v = np.asarray(q, dtype=np.float64), np.asarray(v, dtype=np.float64)
    span = 1.5 * float(np.max(np.abs(v))) / deceleration if duration is None else duration  # T
    if span < 1e-3:
        return hold_plan(q)
    coeffs = np.zeros((5, q.shape[0]))
    coeffs[0], coeffs[1], coeffs[3], coeffs[4] = q, v, -v / span**2, v / (2 * span**3)
    return Plan(segments=(Segment(0.0, span, coeffs),), final=q + v * span / 2)


def hold_trajectory(trajectory_id: str, source: str, q: Sequence[float] | Array, stamp_ns: int) -> JointTrajectory:
    """The hold: one point at ``q`` with zero velocity at time_from_start 0 (the sim holds where the arm is; it
    refuses a point further than its start tolerance from the current state)."""
    return JointTrajectory(
        id=trajectory_id,
        source=source,
        phase="hold",
        waypoint="",
        stamp_ns=stamp_ns,
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(float(x) for x in q), velocities=(0.0,) * 6, time_from_start=0.0),),
    )
