"""Time-optimal timing of a planned path under limits that vary along it, then jerk-limited (pure: numpy).

The path is joint configurations q(s_i) (n, 6) at path fractions s_i in [0, 1]. Its timing is the
path rate ṡ(s) and acceleration s̈ that the limits allow, found by reachability analysis (Pham & Pham,
"A New Approach to Time-Optimal Path Parameterization Based on Reachability Analysis", IEEE T-RO 2018;
the method of the ``toppra`` package, which tests/unit/test_topp.py checks this against): with x = ṡ² and
u = s̈ constant between grid points, x_{i+1} = x_i + 2 Δs_i u_i, and at every grid point

* each joint's velocity |q'(s)| ṡ within the joint velocity limit, the tool speed |p'(s)| ṡ within that
  sample's tool-speed limit and each body-model pair's approach rate within its v_allowed: together one
  bound x ≤ x_max(s), which is what lets the spoon go fast far from the face and slow near it;
* each joint's acceleration |q'(s) u + q''(s) x| within the joint acceleration limit.

A backward pass finds the largest x from which the path can still end at rest; a forward pass then takes
the largest u that stays inside it. That profile switches acceleration instantly, so it is then smoothed
in time by a moving average of width ``2 · a / j``, which bounds the jerk of the switch and starts and ends
at rest with zero acceleration, and finally checked on fine samples against every limit, jerk included, and
stretched uniformly (velocity ÷ k, acceleration ÷ k², jerk ÷ k³) by the worst overshoot, so the result is
within every limit by construction. One quintic time-scaling of the whole path, checked the same way, is
kept instead where it is faster: on a short segment the window costs more than the optimal rate saves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from services.planner.timing import TimedPath, Timing, path_derivatives, quintic

Array = npt.NDArray[np.float64]

SMOOTH_DT = 0.002
"""s, the time step on which the profile is smoothed and checked."""

WIDTH_TRIES = 3
"""smoothing windows tried: 2 a / j, then narrowed by the jerk's use of its limit; the fastest is kept."""


@dataclass(frozen=True, slots=True)
class Profile:
    """The path rate at the grid points: what the reachability passes found."""

    x: Array  # ṡ² (n,), 1/s², 0 at both ends
    u: Array  # s̈ (n - 1,), 1/s², constant on each interval


def rate_bounds(
    dq: Array, joint_velocity: float, dp: Array, tool_speed: Array, approach: tuple[Array, Array] | None
) -> dict[str, Array]:
    """The largest ṡ² (n,) each velocity limit allows at each grid point: joints, tool speed, body-model pairs."""
    big = 1e12

    def bound(rate: Array, limit: Array | float) -> Array:
        """min over columns of limit / rate where rate > 0, squared."""
        pos = np.maximum(rate, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            sd = np.where(pos > 1e-12, limit / np.maximum(pos, 1e-300), big)
        return np.asarray(np.minimum(np.min(sd, axis=1), 1e6) ** 2, dtype=np.float64)

    out = {
        "joint_velocity": bound(np.abs(dq), joint_velocity),
        "tool_speed": bound(np.linalg.norm(dp, axis=1)[:, None], np.asarray(tool_speed)[:, None]),
    }
    if approach is not None:
        out["body_model"] = bound(approach[0], approach[1])
    return out


def _rows(dq: Array, ddq: Array, a: float) -> tuple[Array, Array, Array]:
    """The acceleration limits of one grid point as rows c_x x + c_u u <= b: ± (q'' x + q' u) <= a."""
    cx = np.concatenate([ddq, -ddq])
    cu = np.concatenate([dq, -dq])
    return cx, cu, np.full(len(cx), a)


def _max_x(cx: Array, cu: Array, b: Array) -> float:
    """The largest x of the polygon {c_x x + c_u u <= b} (2 variables: the best vertex), or -1 when empty."""
    m = len(b)
    i, j = np.triu_indices(m, 1)
    det = cx[i] * cu[j] - cx[j] * cu[i]
    ok = np.abs(det) > 1e-14
    i, j, det = i[ok], j[ok], det[ok]
    x = (b[i] * cu[j] - b[j] * cu[i]) / det
    u = (cx[i] * b[j] - cx[j] * b[i]) / det
    feasible = np.all(
        cx[None, :] * x[:, None] + cu[None, :] * u[:, None] <= b[None, :] + 1e-9 * (1 + np.abs(b)), axis=1
    )
    return float(x[feasible].max()) if feasible.any() else -1.0


def _u_range(cx: Array, cu: Array, b: Array, x: float) -> tuple[float, float]:
    """The interval of u with c_x x + c_u u <= b for a given x (lo > hi: empty)."""
    rhs = b - cx * x
    lo, hi = -np.inf, np.inf
    pos, neg = cu > 1e-14, cu < -1e-14
    if pos.any():
        hi = float(np.min(rhs[pos] / cu[pos]))
    if neg.any():
        lo = float(np.max(rhs[neg] / cu[neg]))
    if np.any(rhs[~(pos | neg)] < -1e-9):
        return 1.0, -1.0
    return lo, hi


def reachability(s: Array, dq: Array, ddq: Array, x_max: Array, joint_acceleration: float) -> Profile:
    """The time-optimal rest-to-rest ṡ² at each grid point ``s`` (n,) under ``x_max`` (n,) and the joint
    acceleration limit, for the path's derivatives dq, ddq (n, 6) along s."""
    n = len(s)
    ds = np.diff(s)
    k = np.zeros(n)  # the largest ṡ² at each point from which the end can still be reached at rest
    for i in range(n - 2, -1, -1):
        cx, cu, b = _rows(dq[i], ddq[i], joint_acceleration)
        # 0 <= x <= x_max, 0 <= x + 2 Δs u <= k_{i+1}
        cx = np.concatenate([cx, [1.0, -1.0, 1.0, -1.0]])
        cu = np.concatenate([cu, [0.0, 0.0, 2 * ds[i], -2 * ds[i]]])
        b = np.concatenate([b, [x_max[i], 0.0, k[i + 1], 0.0]])
        k[i] = max(_max_x(cx, cu, b), 0.0)
    x = np.zeros(n)
    u = np.zeros(n - 1)
    for i in range(n - 1):
        cx, cu, b = _rows(dq[i], ddq[i], joint_acceleration)
        lo, hi = _u_range(cx, cu, b, x[i])
        hi = min(hi, (k[i + 1] - x[i]) / (2 * ds[i]))
        lo = max(lo, -x[i] / (2 * ds[i]))
        u[i] = hi if hi >= lo else lo  # lo > hi only by rounding: the slowest step stays inside
        x[i + 1] = min(max(x[i] + 2 * ds[i] * u[i], 0.0), k[i + 1])
    x[-1] = 0.0
    return Profile(x=x, u=u)


def profile_times(s: Array, profile: Profile) -> Array:
    """The time (n,) at each grid point: constant s̈ between them."""
    v = np.sqrt(np.maximum(profile.x, 0.0))
    step = 2 * np.diff(s) / np.maximum(v[:-1] + v[1:], 1e-12)
    return np.concatenate([[0.0], np.cumsum(step)])


def smoothed(s: Array, profile: Profile, width: float) -> tuple[Array, Array]:
    """s(t) on a SMOOTH_DT grid (times, s), the profile averaged over a moving window of ``width`` s."""
    t_grid = profile_times(s, profile)
    t = np.arange(0.0, t_grid[-1] + SMOOTH_DT, SMOOTH_DT)
    # s between grid points at constant s̈: s = s_i + v_i τ + u_i τ² / 2
    idx = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(s) - 2)
    tau = t - t_grid[idx]
    v0 = np.sqrt(np.maximum(profile.x[idx], 0.0))
    path = np.minimum(s[idx] + v0 * tau + 0.5 * profile.u[idx] * tau**2, 1.0)
    path = np.maximum.accumulate(np.clip(path, 0.0, 1.0))
    path[-1] = 1.0
    half = max(int(round(width / SMOOTH_DT / 2)), 0)
    if half == 0:
        return t, path
    padded = np.concatenate([np.zeros(2 * half), path, np.ones(2 * half)])
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    out = np.asarray(np.convolve(padded, kernel, mode="valid"), dtype=np.float64)  # len(path) + 2 half
    out[0], out[-1] = 0.0, 1.0
    return np.arange(len(out), dtype=np.float64) * SMOOTH_DT, out


def time_path_optimal(
    s: Array,
    q: Array,
    p: Array,
    *,
    joint_velocity: float,
    joint_acceleration: float,
    joint_jerk: float,
    tool_speed: Array,
    min_duration: float,
    margin: float,
    approach: tuple[Array, Array] | None = None,
) -> TimedPath:
    """Time the path q(s) (n, 6), tool positions p(s) (n, 3), at fractions s (n,) time-optimally within the
    limits (module docstring), each reduced by ``margin`` (velocities ÷ (1 + margin), accelerations ÷ its
    square, jerk ÷ its cube); ``tool_speed`` (n,) m/s and ``approach`` = (rates, allowed) (n, m) as for
    :func:`services.planner.timing.time_path`. The points are the path's own samples (a LIN line's 1 cm poses)."""
    s = np.asarray(s, dtype=np.float64)
    if float(np.abs(np.diff(q, axis=0)).max(initial=0.0)) < 1e-12:  # no motion: stay for min_duration
        times = np.linspace(0.0, min_duration, len(s))
        return TimedPath(
            times, q.copy(), np.zeros_like(q), np.zeros_like(q), Timing(min_duration, "min_duration", 0.0, 0.0)
        )
    k = 1.0 + margin
    vel, acc, jerk = joint_velocity / k, joint_acceleration / k**2, joint_jerk / k**3
    tool = np.broadcast_to(np.asarray(tool_speed, dtype=np.float64), s.shape) / k
    reduced = None if approach is None else (approach[0], approach[1] / k)
    dq, ddq = path_derivatives(q, s)
    dp, _ = path_derivatives(p, s)
    bounds = rate_bounds(dq, vel, dp, tool, reduced)
    x_max = np.min(np.stack(list(bounds.values())), axis=0)
    candidates: list[_Candidate] = []
    width = 2.0 * acc / jerk  # a full swing of the acceleration, -a to a, within the jerk limit
    for _ in range(WIDTH_TRIES):
        # The window averages the rate over width / 2 either side: where the limit falls (nearer the face), the
        # rate must already be down that far ahead, or the average would carry the faster rate into it.
        eroded = _eroded(s, x_max, width / 2)
        profile = reachability(s, dq, ddq, eroded, acc)
        t, path = smoothed(s, profile, width)
        uses = _uses(t, path, s, dq, ddq, dp, vel, acc, jerk, tool, reduced)
        candidates.append(_Candidate(t, path, uses, _slowdowns(uses), profile, eroded))
        # The jerk of the switches falls as the window widens: narrow it to what the limit needs.
        width *= max(uses["joint_jerk"], 0.25)
    # One quintic time-scaling of the whole path, as fast as every limit allows: on a short segment the
    # smoothing window costs more than the time-optimal rate saves, and then this one is kept (a stretch below
    # 1 speeds its unit-time profile up).
    t1 = np.linspace(0.0, 1.0, max(int(1.0 / SMOOTH_DT), 2) + 1)
    q_path = quintic(t1)[0]
    q_uses = _uses(t1, q_path, s, dq, ddq, dp, vel, acc, jerk, tool, reduced)
    quintic_one = _Candidate(t1, q_path, q_uses, _slowdowns(q_uses), None, x_max, at_least_one=False)
    best = min([*candidates, quintic_one], key=lambda c: c.duration)
    t, path, uses, over, stretch = best.t, best.path, best.uses, best.over, best.stretch
    worst = max(over, key=lambda name: over[name])
    if best.profile is None:
        limited_by = f"quintic, {worst}"
    else:
        limited_by = worst if stretch > 1.0 + 1e-6 else _binding(best.profile.x, best.eroded, bounds)
    if float(t[-1]) * stretch < min_duration:
        stretch, limited_by = min_duration / float(t[-1]), "min_duration"
    tt = t * stretch
    sd_t = np.gradient(path, tt)
    sdd_t = np.gradient(sd_t, tt)
    # The path's samples, at the times the smoothed profile passes them.
    times = np.interp(s, path, tt)
    times[0], times[-1] = 0.0, float(tt[-1])
    sd, sdd = np.interp(times, tt, sd_t), np.interp(times, tt, sdd_t)
    sd[0] = sd[-1] = sdd[0] = sdd[-1] = 0.0
    timing = Timing(
        duration=float(tt[-1]),
        limited_by=limited_by,
        peak_joint_velocity=float(np.abs(_at(dq, s, path) * sd_t[:, None]).max()),
        peak_tool_speed=float(np.max(np.linalg.norm(_at(dp, s, path), axis=1) * sd_t)),
        peak_approach_use=uses.get("body_model", 0.0) / k / stretch,
    )
    return TimedPath(times, q.copy(), dq * sd[:, None], ddq * (sd**2)[:, None] + dq * sdd[:, None], timing)


@dataclass(frozen=True, slots=True)
class _Candidate:
    """One profile s(t) tried, and how it fares against the limits."""

    t: Array  # s (m,)
    path: Array  # s(t) (m,)
    uses: dict[str, float]  # largest use of each limit
    over: dict[str, float]  # the stretch each limit needs (:func:`_slowdowns`)
    profile: Profile | None  # the time-optimal rate it smooths (None: the quintic)
    eroded: Array  # the rate bound it rode
    at_least_one: bool = True  # never sped up (a smoothed profile), only slowed

    @property
    def stretch(self) -> float:
        need = max(self.over.values())
        return max(1.0, need) if self.at_least_one else need

    @property
    def duration(self) -> float:
        return float(self.t[-1]) * self.stretch


def _slowdowns(uses: dict[str, float]) -> dict[str, float]:
    """How many times slower the profile must run for each limit to hold (velocity ÷ k, acceleration ÷ k², jerk
    ÷ k³ when the time is stretched k times)."""
    out = {name: use for name, use in uses.items() if name not in ("joint_acceleration", "joint_jerk")}
    out["joint_acceleration"] = float(np.sqrt(uses["joint_acceleration"]))
    out["joint_jerk"] = float(np.cbrt(uses["joint_jerk"]))
    return out


def _eroded(s: Array, x_max: Array, reach_s: float) -> Array:
    """``x_max`` lowered to its smallest value within the path distance the rate covers in ``reach_s`` s."""
    reach = np.sqrt(x_max) * reach_s  # path fraction covered at the local bound
    lo = np.searchsorted(s, s - reach, side="left")
    hi = np.searchsorted(s, s + reach, side="right")
    return np.array([x_max[a:b].min() for a, b in zip(lo, hi, strict=True)])


def _at(values: Array, s: Array, at: Array) -> Array:
    """``values`` (n, d) given at the grid ``s``, linearly interpolated at ``at`` (m,)."""
    return np.stack([np.interp(at, s, values[:, c]) for c in range(values.shape[1])], axis=1)


def _uses(
    t: Array,
    path: Array,
    s: Array,
    dq: Array,
    ddq: Array,
    dp: Array,
    joint_velocity: float,
    joint_acceleration: float,
    joint_jerk: float,
    tool_speed: Array,
    approach: tuple[Array, Array] | None,
) -> dict[str, float]:
    """The largest use (value / limit) of each limit on the fine samples of the smoothed profile s(t)."""
    sd = np.gradient(path, t)
    sdd = np.gradient(sd, t)
    sddd = np.gradient(sdd, t)
    d1, d2 = _at(dq, s, path), _at(ddq, s, path)
    d3 = _at(np.gradient(ddq, s, axis=0), s, path)
    vel = d1 * sd[:, None]
    acc = d2 * (sd**2)[:, None] + d1 * sdd[:, None]
    jerk = d3 * (sd**3)[:, None] + 3 * d2 * (sd * sdd)[:, None] + d1 * sddd[:, None]
    tool = np.linalg.norm(_at(dp, s, path), axis=1) * sd
    uses = {
        "joint_velocity": float(np.abs(vel).max() / joint_velocity),
        "joint_acceleration": float(np.abs(acc).max() / joint_acceleration),
        "joint_jerk": float(np.abs(jerk).max() / joint_jerk),
        "tool_speed": float(np.max(tool / np.interp(path, s, tool_speed))),
    }
    if approach is not None:
        rates, allowed = approach
        use = np.maximum(_at(rates, s, path), 0.0) * sd[:, None] / _at(allowed, s, path)
        uses["body_model"] = float(use.max())
    return uses


def _binding(x: Array, x_max: Array, bounds: dict[str, Array]) -> str:
    """The limit the time-optimal rate rode longest: one velocity limit, or the acceleration limit between."""
    inner = slice(1, len(x) - 1)
    riding = x[inner] >= 0.98 * x_max[inner]
    if riding.sum() * 2 < len(x) - 2:
        return "joint_acceleration"
    names = list(bounds)
    which = np.argmin(np.stack([bounds[name][inner] for name in names]), axis=0)[riding]
    return names[int(np.bincount(which, minlength=len(names)).argmax())]
