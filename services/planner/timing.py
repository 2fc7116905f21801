"""Time parameterisation of a joint path: one quintic time-scaling, led by the tightest constraint; or, for a
joint-space line, Ruckig's time-optimal jerk-limited profile (:func:`time_joint_line`).

Pure: numpy, and Ruckig for a joint line. A path is joint configurations q(s_i) (n, 6) at path
fractions s_i in [0, 1] and the tool positions p(s_i) (n, 3) there. It is timed
by the quintic s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t / T, which starts and ends with
zero velocity and acceleration (like MoveIt Pilz's synchronised profiles: every
joint follows the same s, so the motion stays on the path). The duration T is
the smallest one that keeps, at every sample,

* every joint velocity |q'(s)·ṡ| within the phase's joint velocity limit,
* every joint acceleration |q''(s)·ṡ² + q'(s)·s̈| within its acceleration limit,
* the tool speed |p'(s)·ṡ| within the sample's (the phase's) speed limit,
* the body-model limit (:mod:`common.impact`, computed by
  :func:`services.planner.body_limits.approach_rates`): the speed of every
  probe point towards every body part, (n·J(q)·q'(s))·ṡ, within that pair's
  v_allowed(separation) at the sample,

stretched by a margin, and at least ``min_duration``; a fixed duration (the
paper's 8–10 s per segment) replaces it when longer. Derivatives along the path
are finite differences of the samples.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

Array = npt.NDArray[np.float64]


def quintic(tau: Array) -> tuple[Array, Array, Array]:
    """s, ds/dτ and d²s/dτ² of the quintic time-scaling at τ in [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    ds = 30 * t**2 * (1 - t) ** 2
    dds = 60 * t * (1 - t) * (1 - 2 * t)
    return s, ds, dds


def quintic_inverse(s: Array) -> Array:
    """τ in [0, 1] with quintic(τ) = s (s in [0, 1]; the scaling is monotonic), by bisection."""
    target = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    lo = np.zeros_like(target)
    hi = np.ones_like(target)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = quintic(mid)[0] < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    tau = 0.5 * (lo + hi)
    return np.where(target <= 0.0, 0.0, np.where(target >= 1.0, 1.0, tau))  # exact ends: exactly at rest


@dataclass(frozen=True, slots=True)
class Timing:
    """How a segment was timed."""

    duration: float  # s
    limited_by: str  # the constraint that set the duration: joint_velocity, joint_acceleration, tool_speed, body_model
    peak_joint_velocity: float  # rad/s, largest over joints and samples
    peak_tool_speed: float  # m/s
    peak_approach_use: float = 0.0  # largest approach speed / v_allowed over samples and pairs (0: not checked)


@dataclass(frozen=True, slots=True)
class TimedPath:
    """A timed joint path: the points to send."""

    times: Array  # s (n,), from 0 to duration
    positions: Array  # rad (n, 6)
    velocities: Array  # rad/s (n, 6)
    accelerations: Array  # rad/s² (n, 6)
    timing: Timing


def path_derivatives(values: Array, s: Array) -> tuple[Array, Array]:
    """First and second derivatives (n, d) of samples ``values`` (n, d) along the path fractions ``s`` (n,)."""
    if len(s) < 3:
        d = (values[-1] - values[0])[None, :] / (s[-1] - s[0]) * np.ones((len(s), 1))
        return d, np.zeros_like(values)
    d1 = np.gradient(values, s, axis=0, edge_order=2)
    d2 = np.gradient(d1, s, axis=0, edge_order=2)
    return d1, d2


def time_path(
    s: Array,
    q: Array,
    p: Array,
    *,
    joint_velocity: float,
    joint_acceleration: float,
    tool_speed: Array,
    min_duration: float,
    margin: float,
    fixed_duration: float = 0.0,
    q_second: Array | None = None,
    approach: tuple[Array, Array] | None = None,
) -> TimedPath:
    """Time the path q(s) (n, 6) with tool positions p(s) (n, 3) at fractions s (n,), 0 first, 1 last.

    ``tool_speed`` (n,) m/s is the speed limit at each sample. ``q_second``
    (n, 6) gives d²q/ds² when known exactly (0 for a joint-space line);
    otherwise it is estimated from the samples. ``approach`` = (rates, allowed),
    both (n, m): each sample's approach speed of m (point, body part) pairs per
    unit ds/dt, m, and its allowed speed, m/s (the body-model limit).
    """
    s = np.asarray(s, dtype=np.float64)
    dq, ddq = path_derivatives(q, s)
    if q_second is not None:
        ddq = q_second
    dp, _ = path_derivatives(p, s)
    tau = quintic_inverse(s)
    _, ds, dds = quintic(tau)
    qd_unit = np.abs(dq) * ds[:, None]  # joint velocity × T
    qdd_unit = np.abs(ddq * (ds**2)[:, None] + dq * dds[:, None])  # joint acceleration × T²
    v_unit = np.linalg.norm(dp, axis=1) * ds  # tool speed × T
    candidates = {
        "joint_velocity": float(qd_unit.max() / joint_velocity),
        "joint_acceleration": float(np.sqrt(qdd_unit.max() / joint_acceleration)),
        "tool_speed": float(np.max(v_unit / np.asarray(tool_speed, dtype=np.float64))),
    }
    use_unit = np.zeros(1)
    if approach is not None:
        rates, allowed = approach
        use_unit = np.maximum(rates, 0.0) * ds[:, None] / allowed  # approach speed / limit × T
        candidates["body_model"] = float(use_unit.max())
    limited_by = max(candidates, key=lambda k: candidates[k])
    duration = candidates[limited_by] * (1.0 + margin)
    if duration < min_duration:
        duration, limited_by = min_duration, "min_duration"
    if fixed_duration > duration:
        duration, limited_by = fixed_duration, "fixed_duration"
    times = tau * duration
    velocities = dq * (ds / duration)[:, None]
    accelerations = ddq * (ds**2 / duration**2)[:, None] + dq * (dds / duration**2)[:, None]
    timing = Timing(
        duration=duration,
        limited_by=limited_by,
        peak_joint_velocity=float(qd_unit.max() / duration),
        peak_tool_speed=float(v_unit.max() / duration),
        peak_approach_use=float(use_unit.max() / duration),
    )
    return TimedPath(times, q.copy(), velocities, accelerations, timing)


LINE_SAMPLE_S = 0.05
"""s between the points of a Ruckig-timed joint line: its jerk phases are cubics, which the sim's
quintic interpolation between points with velocities and accelerations follows closely at this spacing."""


def time_joint_line(
    q0: Array,
    q1: Array,
    *,
    joint_velocity: float,
    joint_acceleration: float,
    joint_jerk: float,
    tool_speed: float,
    margin: float,
    min_duration: float,
    tool_positions: Callable[[Array], Array],
    approach: Callable[[Array, Array], tuple[Array, Array]] | None = None,
) -> TimedPath:
    """Time the joint-space line q0 -> q1 (rest to rest) time-optimally under the joint velocity, acceleration and
    jerk limits (Ruckig, phase-synchronised: every joint follows one profile, so the motion stays on the line).

    The tool speed and the body-model limit vary along the line, and a joint line's speed along it is what
    Ruckig sets: the profile is computed once, the largest use of those limits measured on its samples
    (``tool_positions`` (n, 6) -> (n, 3) m; ``approach`` (s, q) -> (rates, allowed), as for :func:`time_path`),
    and where one is over 1 the whole profile is slowed by it (velocity ÷ r, acceleration ÷ r², jerk ÷ r³:
    the same motion r times slower). ``margin`` slows it the same way.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    delta = q1 - q0
    length2 = float(delta @ delta)
    if length2 < 1e-18:
        times = np.array([0.0, min_duration])
        still = np.vstack([q0, q1])
        timing = Timing(min_duration, "min_duration", 0.0, 0.0)
        return TimedPath(times, still, np.zeros_like(still), np.zeros_like(still), timing)
    k, limited_by = 1.0 + margin, "joint_velocity"
    for _ in range(8):  # the first profile, then slower ones: one suffices, since the slowing is exact
        times, q, qd, qdd = _ruckig_line(q0, q1, joint_velocity / k, joint_acceleration / k**2, joint_jerk / k**3)
        s_dot = np.abs(qd @ delta) / length2
        p = tool_positions(q)
        uses = {"tool_speed": float(np.linalg.norm(np.gradient(p, times, axis=0), axis=1).max() / tool_speed)}
        if approach is not None:
            rates, allowed = approach((q - q0) @ delta / length2, q)
            uses["body_model"] = float((np.maximum(rates, 0.0) * s_dot[:, None] / allowed).max())
        slower = {name: use * (1.0 + margin) for name, use in uses.items()}
        slower["min_duration"] = min_duration / float(times[-1])
        worst = max(slower, key=lambda name: slower[name])
        if slower[worst] <= 1.0 + 1e-6:
            break
        k *= slower[worst]
        limited_by = worst
    else:
        raise ValueError(f"no joint-line profile within the limits after slowing it {k:.3g} times")
    if limited_by == "joint_velocity" and np.abs(qd).max() < 0.99 * joint_velocity / k:
        limited_by = "joint_acceleration"  # a short line: it never reaches the cruise speed
    timing = Timing(
        duration=float(times[-1]),
        limited_by=limited_by,
        peak_joint_velocity=float(np.abs(qd).max()),
        peak_tool_speed=float(uses["tool_speed"] * tool_speed),
        peak_approach_use=uses.get("body_model", 0.0),
    )
    return TimedPath(times, q, qd, qdd, timing)


def _ruckig_line(q0: Array, q1: Array, v: float, a: float, j: float) -> tuple[Array, Array, Array, Array]:
    """Ruckig's rest-to-rest profile q0 -> q1, phase-synchronised, sampled every LINE_SAMPLE_S s and at its end."""
    dof = len(q0)
    inp = InputParameter(dof)
    inp.current_position = q0.tolist()
    inp.current_velocity = [0.0] * dof
    inp.current_acceleration = [0.0] * dof
    inp.target_position = q1.tolist()
    inp.target_velocity = [0.0] * dof
    inp.target_acceleration = [0.0] * dof
    inp.max_velocity = [v] * dof
    inp.max_acceleration = [a] * dof
    inp.max_jerk = [j] * dof
    inp.synchronization = Synchronization.Phase  # one profile for every joint: a straight line in joint space
    traj = Trajectory(dof)
    result = Ruckig(dof).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise ValueError(f"Ruckig found no joint line ({result})")
    duration = float(traj.duration)
    n = max(2, int(np.ceil(duration / LINE_SAMPLE_S)) + 1)
    times = np.linspace(0.0, duration, n)
    states = [traj.at_time(float(t)) for t in times]
    q = np.array([st[0] for st in states])
    qd = np.array([st[1] for st in states])
    qdd = np.array([st[2] for st in states])
    q[0], q[-1] = q0, q1  # exact ends, at rest
    qd[0] = qd[-1] = qdd[0] = qdd[-1] = 0.0
    return times, q, qd, qdd
