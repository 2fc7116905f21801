"""Contact-force estimators of the safety monitor (pure: numpy and Pinocchio, time passed in).

* :class:`PaperEstimator` -- the paper's impedance monitor (§2.5): F = K·gain·(x_target − x_actual)
  with x_target the active segment's *target waypoint*, sampled at 10 Hz, 8-sample rolling mean.
* :class:`TrackingEstimator` -- the same law against the *instantaneous* commanded tool position,
  with a stiffness calibrated to the servo's Cartesian stiffness at the spoon (~10 N/mm).
* :class:`MomentumObserver` -- the generalized-momentum residual (De Luca; Haddadin et al. 2017):
  r = K_O (p − p(0) − ∫(τ + Cᵀq̇ − g + r) dt), p = M q̇, mapped to a tool force with the damped
  pseudo-inverse of the tool Jacobian's transpose (LOCAL_WORLD_ALIGNED).

Every estimator takes an :class:`Sample` and returns an :class:`Estimate`; none trips anything by
itself (the monitor in :mod:`services.safety.core` compares and latches).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from common.model import RobotModel
from services.safety.config import MomentumEstimatorConfig, PaperEstimatorConfig, TrackingEstimatorConfig

Array = npt.NDArray[np.float64]


_LOWER = np.tril_indices(6, -1)  # the strict lower triangle of a 6 x 6 matrix
_EYE6 = np.eye(6)


class Kinematics:
    """Tool position, Jacobian and rigid-body dynamics of the arm model (one Pinocchio data)."""

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.new_data()

    def tool_position(self, q: Array) -> Array:
        """Tool (spoon tip) position in the base frame, m (3,)."""
        return np.array(self.robot.frame_pose(self.data, q).translation, dtype=np.float64)

    def flange_and_twist(self, q: Array, v: Array) -> tuple[Array, Array]:
        """Flange position (m, (3,)) and the tool's twist (linear m/s, angular rad/s; (6,), world axes)."""
        m, d = self.model, self.data
        jac = pin.computeFrameJacobian(m, d, q, self.robot.tool_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        flange = pin.updateFramePlacement(m, d, self.robot.flange_frame).translation  # joints placed by the Jacobian
        return np.array(flange, dtype=np.float64), np.asarray(jac, dtype=np.float64) @ v

    def dynamics(self, q: Array, v: Array) -> tuple[Array, Array, Array, Array]:
        """M (6, 6), C (6, 6), g (6,) and the tool Jacobian (6, 6, LOCAL_WORLD_ALIGNED) at (q, v)."""
        m, d = self.model, self.data
        mass = np.array(pin.crba(m, d, q), dtype=np.float64)
        mass[_LOWER] = mass.T[_LOWER]  # crba fills the upper triangle
        cor = np.array(pin.computeCoriolisMatrix(m, d, q, v), dtype=np.float64)
        grav = np.array(pin.computeGeneralizedGravity(m, d, q), dtype=np.float64)
        jac = np.array(
            pin.computeFrameJacobian(m, d, q, self.robot.tool_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED),
            dtype=np.float64,
        )
        return mass, cor, grav, jac


@dataclass(frozen=True, slots=True)
class Sample:
    """One joint state with what the monitor knows about the command at its time."""

    t: float  # s, sim time of the measurement
    q: Array  # rad (6,)
    v: Array  # rad/s (6,)
    effort: Array  # N·m (6,), measured joint torques
    x_actual: Array  # m (3,), tool position by FK of q
    x_reference: Array  # m (3,), commanded tool position at t
    x_goal: Array  # m (3,), tool position at the active segment's target waypoint
    phase: str  # effective phase (contact inside the safety sphere)


@dataclass(frozen=True, slots=True)
class Estimate:
    """One estimator's reading."""

    name: str
    force_n: float  # N, raw magnitude
    filtered_n: float  # N, what is compared with the threshold
    threshold_n: float  # N
    gain: float  # phase gain used
    armed: bool  # False while the estimator is starting up (never trips then)
    fresh: bool  # True when this sample updated it (False between rate-limited samples)

    @property
    def over(self) -> bool:
        return self.armed and self.filtered_n > self.threshold_n


class RollingMean:
    """Mean of the last ``window`` values."""

    def __init__(self, window: int) -> None:
        self.values: deque[float] = deque(maxlen=window)

    def push(self, x: float) -> float:
        self.values.append(x)
        return float(sum(self.values) / len(self.values))

    def reset(self) -> None:
        self.values.clear()


class _RateGate:
    """Passes one sample per period of sim time (period 0: every sample)."""

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.next_t: float | None = None

    def due(self, t: float) -> bool:
        if self.period == 0.0:
            return True
        if self.next_t is None or t >= self.next_t - 1e-9:
            # Stay on the grid t0 + k·period so the rate does not drift with the joint_states period.
            self.next_t = t + self.period if self.next_t is None else max(self.next_t + self.period, t)
            return True
        return False


class _SpringEstimator:
    """F = K·gain·(x_target − x_actual), rate-limited, rolling mean of |F|."""

    name = ""

    def __init__(self, stiffness: Array, gains: object, rate_hz: float, window: int, threshold_n: float) -> None:
        self.stiffness = stiffness
        self.gains = gains
        self.gate = _RateGate(rate_hz)
        self.filter = RollingMean(window)
        self.threshold_n = threshold_n
        self.last = Estimate(self.name, 0.0, 0.0, threshold_n, 0.0, True, False)

    def target(self, s: Sample) -> Array:
        raise NotImplementedError

    def update(self, s: Sample) -> Estimate:
        if not self.gate.due(s.t):
            self.last = dataclass_replace_fresh(self.last, False)
            return self.last
        gain = self.gains.for_phase(s.phase)  # type: ignore[attr-defined]
        force = self.stiffness * gain * (self.target(s) - s.x_actual)
        mag = float(np.linalg.norm(force))
        self.last = Estimate(self.name, mag, self.filter.push(mag), self.threshold_n, gain, True, True)
        return self.last

    def reset(self) -> None:
        self.filter.reset()


def dataclass_replace_fresh(e: Estimate, fresh: bool) -> Estimate:
    return Estimate(e.name, e.force_n, e.filtered_n, e.threshold_n, e.gain, e.armed, fresh)


class PaperEstimator(_SpringEstimator):
    """Paper §2.5: the target is the active segment's target waypoint."""

    name = "paper"

    def __init__(self, cfg: PaperEstimatorConfig) -> None:
        super().__init__(np.array(cfg.stiffness, dtype=np.float64), cfg.gains, cfg.rate_hz, cfg.window, cfg.threshold_n)

    def target(self, s: Sample) -> Array:
        return s.x_goal


class TrackingEstimator(_SpringEstimator):
    """The target is the commanded tool position at the sample's sim time."""

    name = "tracking"

    def __init__(self, cfg: TrackingEstimatorConfig) -> None:
        super().__init__(np.full(3, cfg.stiffness), cfg.gains, cfg.rate_hz, cfg.window, cfg.threshold_n)

    def target(self, s: Sample) -> Array:
        return s.x_reference


class MomentumObserver:
    """Generalized-momentum residual r ≈ τ_ext (N·m), and its tool force (N).

    Discrete form at each joint state k (Euler on the measured signals, implicit in r so that any dt is stable):
    I_k = I_{k−1} + (τ + Cᵀq̇ − g + r_k)·dt,  r_k = K_O (M q̇ − p_0 − I_k).
    It (re)starts on the first sample and after a gap of more than ``max_gap_s``;
    for ``startup_s`` after a start it reports but is not armed.
    """

    name = "momentum"

    def __init__(self, cfg: MomentumEstimatorConfig, kin: Kinematics) -> None:
        self.cfg = cfg
        self.kin = kin
        self.filter = RollingMean(cfg.window)
        self.t_start: float | None = None
        self.t_last = 0.0
        self.p0 = np.zeros(6)
        self.integral = np.zeros(6)
        self.r = np.zeros(6)
        self.tool_wrench = np.zeros(6)

    def restart(self, t: float, p: Array) -> None:
        self.t_start, self.t_last = t, t
        self.p0 = p.copy()
        self.integral = np.zeros(6)
        self.r = np.zeros(6)
        self.filter.reset()

    def update(self, s: Sample) -> Estimate:
        cfg = self.cfg
        mass, cor, grav, jac = self.kin.dynamics(s.q, s.v)
        p = mass @ s.v
        dt = s.t - self.t_last
        if self.t_start is None or dt <= 0 or dt > cfg.max_gap_s:
            self.restart(s.t, p)
        else:
            # Implicit in r (r_k in the integral, not r_{k-1}): stable for any dt. Explicit Euler diverges once
            # K_O·dt > 2 (dt > 40 ms at K_O = 50), which a monitor that falls behind and judges only the
            # newest joint state reaches (the fault suite, under heavy load, once tripped at 34 N on a held
            # arm). At dt = 4 ms the two differ by 4 % of a step.
            k_dt = cfg.observer_gain * dt
            known = (s.effort + cor.T @ s.v - grav) * dt
            self.r = cfg.observer_gain * (p - self.p0 - self.integral - known) / (1.0 + k_dt)
            self.integral += known + self.r * dt
            self.t_last = s.t
        # Tool wrench w with Jᵀ w = r, damped least squares: w = J (JᵀJ + λ²I)⁻¹ r.
        lam2 = cfg.damping**2
        self.tool_wrench = jac @ np.linalg.solve(jac.T @ jac + lam2 * _EYE6, self.r)
        mag = float(np.linalg.norm(self.tool_wrench[:3]))
        gain = cfg.gains.for_phase(s.phase)
        armed = self.t_start is not None and s.t - self.t_start >= cfg.startup_s
        filtered = self.filter.push(gain * mag)
        return Estimate(self.name, mag, filtered, cfg.threshold_n, gain, armed, True)

    def reset(self) -> None:
        self.t_start = None
