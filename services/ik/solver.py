"""Numerical IK on the shared Pinocchio model: Levenberg–Marquardt on the SE(3) log error.

Pure core: numpy and Pinocchio only. Time enters through an injected ``clock``
(a function returning seconds) and a ``deadline`` on that clock; the maths never
reads a clock itself, so tests drive it with a fake one.

One attempt descends from a start configuration with damped least squares
steps (Sugihara's Levenberg–Marquardt damping ``E + w̄``, E = ½‖e‖², which
is large far from the target and vanishes at it, so steps become Gauss–Newton
near convergence). The error e is ``log6(oMf⁻¹ · oMd)`` in the frame's local
coordinates (m and rad). After each step the joints are brought back inside
their limits: a joint that leaves its range takes its 2π-equivalent inside it
where there is one (the UR5e's ±2π joints), and is clamped otherwise. An
attempt succeeds when the frame is within ``position_tolerance``
(m) and ``orientation_tolerance`` (rad) of the target, measured directly
(distance and rotation angle), not through the log.

Restarts: the first attempt starts at the seed. If it fails, further attempts
start from the seed perturbed by growing Gaussian noise, then from uniform
random configurations, until the deadline or ``max_attempts``. Among the
solutions found, the one closest to the seed (Euclidean joint distance, after
choosing for each joint the 2π-equivalent angle nearest the seed inside its
limits) is returned. A solution within ``accept_distance`` of the seed is taken
at once; otherwise ``extra_attempts`` more attempts look for a nearer one.

Analytic starts (``analytic``, on by default): before any of that, the closed-form
UR5e solution (ur-analytic-ik, UR's DH parameters) gives every branch for the
flange pose at once, up to 8. Each is taken to its 2π-equivalent nearest the
seed inside the limits, and the nearest are refined by the same descent, since
the DH arm and the Menagerie model differ by about 1 mm at the flange (1-3
iterations). The first that converges is the answer: the nearest branch of
all, not only of those the restarts happened to find. Where none converges
(near a singularity, or at the edge of the workspace, where the 1 mm matters)
the numerical search above runs as before.

A target farther from the shoulder-pan axis origin than the sum of the link
lengths cannot be reached in any configuration and fails at once, with that
reason, instead of spending the whole budget.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import eigenpy
import numpy as np
import numpy.typing as npt
import pinocchio as pin
import ur_analytic_ik

from common.errors import ConfigError
from common.geometry import pose_to_se3, se3_to_quaternion, se3_to_rpy
from common.messages import FkReply, FkRequest, IkReply, IkRequest, IkResult
from common.model import FLANGE_FRAME, TOOL_FRAME, RobotModel

Vector = npt.NDArray[np.float64]
TWO_PI = 2.0 * math.pi
_SHIFTS = np.array([[-1.0], [0.0], [1.0]])
_COLUMNS = np.arange(6)


@dataclass(frozen=True, slots=True)
class SolverSettings:
    """Numerical knobs of the solver (the [ik] config table sets them)."""

    position_tolerance: float = 1e-4  # m, target distance accepted as a solution (issue 3: 0.1 mm)
    orientation_tolerance: float = 1e-3  # rad, target rotation angle accepted (issue 3: 1 mrad)
    max_iterations: int = 50  # LM iterations per attempt
    damping: float = 1e-4  # w̄, constant part of the LM damping
    error_damping: float = 0.1  # weight of E = ½‖e‖² in the LM damping (Sugihara: 1; 0.1 converges faster here)
    max_step: float = 1.0  # rad, largest change of any joint in one iteration
    stall_window: int = 4  # iterations: an attempt stops when ‖e‖ has not fallen below
    stall_ratio: float = 0.9  # ... this fraction of its value stall_window iterations ago
    accept_distance: float = 1.0  # rad, a solution this close to the seed (Euclidean) is taken at once
    extra_attempts: int = 4  # attempts after the first farther solution, looking for a nearer one
    max_attempts: int = 10_000  # cap on attempts per pose, whatever the deadline
    perturbed_attempts: int = 6  # restarts from the perturbed seed before uniform random ones
    perturbation: float = 0.35  # rad, std of the seed perturbation, times the restart number
    rng_seed: int = 0  # restarts are reproducible for one seed value
    analytic: bool = True  # start from the closed-form UR5e branches (ur-analytic-ik) before any search
    analytic_starts: int = 2  # of those, the nearest this many are refined before the numerical search

    def __post_init__(self) -> None:
        for name in (
            "position_tolerance",
            "orientation_tolerance",
            "damping",
            "max_step",
            "perturbation",
        ):
            if not getattr(self, name) > 0:
                raise ConfigError(f"ik.solver.{name} must be positive, got {getattr(self, name)!r}")
        if self.error_damping < 0 or self.accept_distance < 0:
            raise ConfigError("ik.solver.error_damping and accept_distance must be >= 0")
        if self.max_iterations < 1 or self.max_attempts < 1 or self.stall_window < 1:
            raise ConfigError("ik.solver.max_iterations, max_attempts and stall_window must be at least 1")
        if self.extra_attempts < 0 or self.perturbed_attempts < 0 or self.analytic_starts < 0:
            raise ConfigError("ik.solver.extra_attempts, perturbed_attempts and analytic_starts must be >= 0")
        if not 0 < self.stall_ratio <= 1:
            raise ConfigError(f"ik.solver.stall_ratio must be in (0, 1], got {self.stall_ratio!r}")


@dataclass(frozen=True, slots=True)
class PoseSolution:
    """The outcome for one target pose."""

    ok: bool
    q: Vector | None  # (6,) rad, None when not ok
    position_error: float  # m, of the solution (of the best attempt when not ok)
    orientation_error: float  # rad, likewise
    iterations: int  # LM iterations over all attempts
    attempts: int  # starts: 1 + restarts
    message: str  # '' on success, else why it failed and what to try


@dataclass(frozen=True, slots=True)
class PathSolution:
    """The outcome for a Cartesian path, solved pose by pose."""

    poses: tuple[PoseSolution, ...]
    steps: tuple[float, ...]  # rad, per pose: max |Δq| from the previous solution (the seed for the first); 0 if failed
    max_step: float  # rad, largest step between consecutive solutions (poses 1..n-1)
    max_step_index: int  # pose index i of that step (0 if none)

    @property
    def ok(self) -> bool:
        return all(p.ok for p in self.poses)


# --------------------------------------------------------------------------- poses


# --------------------------------------------------------------------------- joint-space helpers


def nearest_equivalent(q: Vector, ref: Vector, lower: Vector, upper: Vector) -> Vector:
    """Per joint, the angle q + 2πk inside [lower, upper] nearest ``ref`` (else q itself)."""
    q = np.asarray(q, dtype=np.float64)
    k = np.round((ref - q) / TWO_PI)
    # (4, 6) candidates; q first, so it wins ties and is kept when nothing else fits.
    cands = np.vstack([q, q + (k + _SHIFTS) * TWO_PI])
    gap = np.where((cands >= lower) & (cands <= upper), np.abs(cands - ref), math.inf)
    return cands[np.argmin(gap, axis=0), _COLUMNS]


REFINE_ITERATIONS = 5
"""Newton steps at most from an analytic branch (1-2 are used away from singularities)."""

REFINE_MAX_STEP = 0.2
"""rad, the largest joint change of one refinement step: a larger one means the start was not near a solution."""

REFINE_MAX_ERROR_M, REFINE_MAX_ERROR_RAD = 0.15, 0.5
"""m, rad: a start this far from the target is not refined (a far seed: the analytic branches take over)."""

SINGULAR_SIN = 0.1
"""|sin| of the elbow or of wrist 2 below which a configuration counts as near a singularity (within ~6°)."""


def near_singular(q: Vector) -> bool:
    """Near the UR's elbow (folded or stretched) or wrist (axes 4 and 6 aligned) singularities."""
    return abs(math.sin(q[2])) < SINGULAR_SIN or abs(math.sin(q[4])) < SINGULAR_SIN


def into_limits(q: Vector, lower: Vector, upper: Vector) -> Vector:
    """Bring q inside the limits: a joint outside takes its 2π-equivalent inside, else is clamped."""
    out = np.asarray(q, dtype=np.float64)
    if (out < lower).any() or (out > upper).any():
        clamped = np.clip(out, lower, upper)
        out = np.clip(nearest_equivalent(out, clamped, lower, upper), lower, upper)
    return out


# --------------------------------------------------------------------------- solver


def _solved(q: Vector, err: tuple[float, float], iterations: int, attempts: int) -> PoseSolution:
    return PoseSolution(
        ok=True,
        q=q,
        position_error=err[0],
        orientation_error=err[1],
        iterations=iterations,
        attempts=attempts,
        message="",
    )


class IkSolver:
    """IK and FK for the ``tool`` and ``flange`` frames of one robot model.

    Not thread-safe (it owns one Pinocchio ``Data``): one caller at a time.
    """

    def __init__(self, robot: RobotModel, settings: SolverSettings, *, clock: Callable[[], float]) -> None:
        self.settings = settings
        self.lower = np.array(robot.lower, dtype=np.float64)
        self.upper = np.array(robot.upper, dtype=np.float64)
        self._lower_list, self._upper_list = self.lower.tolist(), self.upper.tolist()
        self._model = robot.model
        self._data = robot.model.createData()
        self._clock = clock
        self._rng = np.random.default_rng(settings.rng_seed)
        self._frames = {TOOL_FRAME: robot.tool_frame, FLANGE_FRAME: robot.flange_frame}
        # frame -> flange, both fixed on the last joint: oMflange = oMframe * frameMflange (the analytic IK's frame)
        flange = robot.model.frames[robot.flange_frame]
        self._to_flange = {}
        for name, fid in self._frames.items():
            f = robot.model.frames[fid]
            assert f.parentJoint == flange.parentJoint, "the tool and flange frames ride on the same joint"
            self._to_flange[name] = f.placement.actInv(flange.placement)
        # Uniform restarts sample one turn around the middle of each range.
        mid = (self.lower + self.upper) / 2
        half = np.minimum((self.upper - self.lower) / 2, math.pi)
        self._sample_low, self._sample_high = mid - half, mid + half
        # Reach: no configuration puts a frame farther from the first joint's origin
        # than the sum of the rigid offsets after it (triangle inequality).
        m = robot.model
        self._origin = np.array(m.jointPlacements[1].translation, dtype=np.float64)
        links = sum(float(np.linalg.norm(m.jointPlacements[j].translation)) for j in range(2, m.njoints))
        self._reach = {
            name: links + float(np.linalg.norm(m.frames[fid].placement.translation))
            for name, fid in self._frames.items()
        }

    # -- queries

    def frame_id(self, frame: str) -> int:
        try:
            return self._frames[frame]
        except KeyError:
            raise ValueError(f"unknown frame {frame!r}; known: {sorted(self._frames)}") from None

    def reach(self, frame: str = TOOL_FRAME) -> float:
        """m, an upper bound on the frame's distance from the first joint's origin."""
        return self._reach[frame]

    def fk(self, q: npt.ArrayLike, frame: str = TOOL_FRAME) -> pin.SE3:
        """Pose of ``frame`` in the base frame at joint positions q (6,) rad."""
        fid = self.frame_id(frame)
        pin.forwardKinematics(self._model, self._data, np.asarray(q, dtype=np.float64))
        return pin.SE3(pin.updateFramePlacement(self._model, self._data, fid))

    def now(self) -> float:
        """The injected clock's time (s)."""
        return self._clock()

    def within_limits(self, q: npt.ArrayLike) -> bool:
        a = np.asarray(q, dtype=np.float64)
        return bool(np.all(a >= self.lower) and np.all(a <= self.upper))

    # -- IK

    def solve(self, target: pin.SE3, *, seed: npt.ArrayLike, frame: str = TOOL_FRAME, deadline: float) -> PoseSolution:
        """Joint positions putting ``frame`` at ``target``, nearest ``seed`` among those found.

        ``seed`` (6,) rad must be inside the limits (see :func:`into_limits`).
        Attempts stop at ``deadline`` (on the injected clock); the first one
        always runs.
        """
        s = self.settings
        fid = self.frame_id(frame)
        q_seed = np.asarray(seed, dtype=np.float64).reshape(6)
        dx, dy, dz = (target.translation - self._origin).tolist()
        distance = math.sqrt(dx * dx + dy * dy + dz * dz)
        if distance > self._reach[frame] + s.position_tolerance:
            return PoseSolution(
                ok=False,
                q=None,
                position_error=distance - self._reach[frame],
                orientation_error=0.0,
                iterations=0,
                attempts=0,
                message=(
                    f"unreachable: the target is {distance:.3f} m from the shoulder, beyond the "
                    f"arm's reach of {self._reach[frame]:.3f} m for the {frame} frame; "
                    "move the target closer"
                ),
            )
        best: Vector | None = None
        best_dist = math.inf
        best_err = (math.inf, math.inf)
        iterations = 0
        attempts = 0
        if s.analytic and s.analytic_starts:
            # Newton from the seed itself first: a seed near a solution (the previous pose of a path, the
            # arm's own state) converges in 1-3 steps to the solution nearest it; a far one gives up at its
            # first step (REFINE_MAX_STEP), and the analytic branches take over.
            starts = [q_seed, *self.analytic_branches(target, q_seed, frame=frame, count=s.analytic_starts)]
            for i, start in enumerate(starts):
                q, perr, rerr, iters, converged = self._refine(start, target, fid)
                attempts += 1
                iterations += iters
                if not converged:
                    if best is None:
                        best_err = min(best_err, (perr, rerr))
                    continue
                d = q - q_seed  # the start was the turn nearest the seed, and the refinement moves it by mrad
                dist = math.sqrt(float(d @ d))
                if dist < best_dist:
                    best, best_dist, best_err = q, dist, (perr, rerr)
                # The seed's own solution, or the nearest branch, is the answer, unless that branch failed or
                # the seed is near a singularity, where the DH arm may lack the branch the model has (folded
                # elbow, aligned wrist).
                if i == 0 or dist <= s.accept_distance or (i == 1 and not near_singular(q_seed)):
                    assert best is not None  # this branch, or a nearer one before it
                    return _solved(best, best_err, iterations, attempts)
        analytic_attempts = attempts
        # a far analytic branch is kept as the answer to beat: the search from the seed may find a nearer one
        first_found = attempts if best is not None else 0
        while True:
            start = q_seed if attempts == analytic_attempts else self._restart(q_seed, attempts - analytic_attempts)
            q, perr, rerr, iters, converged = self._descend(start, target, fid)
            attempts += 1
            iterations += iters
            if converged:
                q = nearest_equivalent(q, q_seed, self.lower, self.upper)
                dist = float(np.linalg.norm(q - q_seed))
                if dist < best_dist:
                    best, best_dist, best_err = q, dist, (perr, rerr)
                if best_dist <= s.accept_distance:
                    break
                first_found = first_found or attempts
            elif best is None and (perr, rerr) < best_err:
                best_err = (perr, rerr)
            if first_found and attempts - first_found >= s.extra_attempts:
                break
            if attempts >= s.max_attempts or self._clock() >= deadline:
                break
        if best is None:
            return PoseSolution(
                ok=False,
                q=None,
                position_error=best_err[0],
                orientation_error=best_err[1],
                iterations=iterations,
                attempts=attempts,
                message=(
                    f"no solution within {s.position_tolerance * 1e3:g} mm / "
                    f"{s.orientation_tolerance * 1e3:g} mrad after {attempts} attempts (best "
                    f"{best_err[0] * 1e3:.3g} mm / {best_err[1] * 1e3:.3g} mrad); the pose is "
                    "likely outside the workspace, or give a longer timeout_ms"
                ),
            )
        return _solved(best, best_err, iterations, attempts)

    def solve_path(
        self,
        targets: Sequence[pin.SE3],
        *,
        seed: npt.ArrayLike,
        frame: str = TOOL_FRAME,
        deadline: float,
    ) -> PathSolution:
        """Solve ``targets`` in order, each seeded by the previous solution (the first by seed).

        Each pose gets an equal share of the time left before ``deadline``; a
        pose that fails is reported and the next one is seeded by the last
        solution found.
        """
        prev = np.asarray(seed, dtype=np.float64).reshape(6)
        poses: list[PoseSolution] = []
        steps: list[float] = []
        max_step, max_index = 0.0, 0
        n = len(targets)
        for i, target in enumerate(targets):
            now = self._clock()
            share = now + max(deadline - now, 0.0) / (n - i)
            sol = self.solve(target, seed=prev, frame=frame, deadline=share)
            poses.append(sol)
            if sol.q is None:
                steps.append(0.0)
                continue
            step = float(np.max(np.abs(sol.q - prev)))
            steps.append(step)
            if i > 0 and step > max_step:
                max_step, max_index = step, i
            prev = sol.q
        return PathSolution(poses=tuple(poses), steps=tuple(steps), max_step=max_step, max_step_index=max_index)

    # -- internals

    def analytic_branches(
        self, target: pin.SE3, seed: Vector, *, frame: str = TOOL_FRAME, count: int = 8
    ) -> list[Vector]:
        """The ``count`` closed-form branches for ``target`` nearest ``seed``, nearest first, each at its
        2π-equivalent nearest the seed (rad).

        Ranked by the wrapped angular distance to the seed; a joint whose nearest turn is outside its limits
        takes the other turn where that fits, else the clamped value (the DH arm puts the elbow a hair past
        ±π where the model is just inside): the refinement moves it back, or the branch fails.
        """
        flange = target * self._to_flange[frame]
        branches = ur_analytic_ik.ur5e.inverse_kinematics(flange.homogeneous)
        # Plain Python: for at most 8 × 6 angles it is faster than numpy's per-call overhead.
        near = seed.tolist()
        ranked = []
        for i, branch in enumerate(branches):
            gap = 0.0
            for v, s in zip(branch.tolist(), near, strict=True):
                d = (v - s + math.pi) % TWO_PI - math.pi  # the wrapped angular distance
                gap += d * d
            ranked.append((gap, i))
        ranked.sort()
        lower, upper = self._lower_list, self._upper_list
        starts = []
        for _, i in ranked[:count]:
            row = [s + (v - s + math.pi) % TWO_PI - math.pi for v, s in zip(branches[i].tolist(), near, strict=True)]
            for j in range(6):
                v = row[j]
                if v > upper[j]:
                    row[j] = v - TWO_PI if v - TWO_PI >= lower[j] else upper[j]
                elif v < lower[j]:
                    row[j] = v + TWO_PI if v + TWO_PI <= upper[j] else lower[j]
            starts.append(np.array(row))
        return starts

    def _refine(self, q0: Vector, target: pin.SE3, fid: int) -> tuple[Vector, float, float, int, bool]:
        """Newton steps on the log error from a start within about 1 mm of the target (an analytic branch).

        Returns as :meth:`_descend`. A step over ``REFINE_MAX_STEP`` (a singular Jacobian, or a start that
        is not near a solution after all) or a result outside the limits ends it unconverged: the search
        takes over. No damping and no stall test: from 1 mm, one step reaches microns.
        """
        model, data = self._model, self._data
        tol_p2 = self.settings.position_tolerance**2
        tol_r2 = self.settings.orientation_tolerance**2
        q = q0
        perr2 = rerr2 = math.inf
        for it in range(REFINE_ITERATIONS + 1):
            pin.computeJointJacobians(model, data, q)
            rel = pin.updateFramePlacement(model, data, fid).actInv(target)
            err = pin.log6(rel).vector
            tx, ty, tz = rel.translation.tolist()
            _, _, _, wx, wy, wz = err.tolist()
            perr2, rerr2 = tx * tx + ty * ty + tz * tz, wx * wx + wy * wy + wz * wz
            if perr2 <= tol_p2 and rerr2 <= tol_r2:
                limits = zip(q.tolist(), self._lower_list, self._upper_list, strict=True)
                inside = all(lo <= v <= hi for v, lo, hi in limits)
                return q, math.sqrt(perr2), math.sqrt(rerr2), it, inside
            if it == REFINE_ITERATIONS or perr2 > REFINE_MAX_ERROR_M**2 or rerr2 > REFINE_MAX_ERROR_RAD**2:
                break
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL)  # Jlog6 ≈ I this close: still Newton-fast
            dq = eigenpy.PartialPivLU(jac).solve(err)
            if not max(map(abs, dq.tolist())) <= REFINE_MAX_STEP:  # also NaN from a singular Jacobian
                break
            q = q + dq
        return q, math.sqrt(perr2), math.sqrt(rerr2), it, False

    def _restart(self, seed: Vector, attempt: int) -> Vector:
        s = self.settings
        if attempt <= s.perturbed_attempts:
            q = seed + self._rng.normal(0.0, s.perturbation * attempt, 6)
        else:
            q = self._rng.uniform(self._sample_low, self._sample_high)
        return into_limits(q, self.lower, self.upper)

    def _descend(self, q0: Vector, target: pin.SE3, fid: int) -> tuple[Vector, float, float, int, bool]:
        """One LM descent; returns (q, position error, orientation error, iterations, converged)."""
        s = self.settings
        model, data = self._model, self._data
        lower, upper = self.lower, self.upper
        diagonal = np.arange(0, 36, 7)  # flat indices of a 6x6 diagonal
        tol_p2, tol_r2 = s.position_tolerance**2, s.orientation_tolerance**2
        stall = s.stall_ratio**2
        q = q0.copy()
        perr2 = rerr2 = math.inf
        history = [math.inf] * s.stall_window  # ‖e‖² of the last iterations, to detect a stall
        for it in range(s.max_iterations + 1):
            pin.computeJointJacobians(model, data, q)
            rel = pin.updateFramePlacement(model, data, fid).actInv(target)  # target in the frame
            err = pin.log6(rel).vector
            # ‖rel.translation‖ is the distance to the target; the angular part of
            # log6 is log3 of the relative rotation, its norm the angle.
            perr2 = float(rel.translation @ rel.translation)
            rerr2 = float(err[3:] @ err[3:])
            if perr2 <= tol_p2 and rerr2 <= tol_r2:
                return q, math.sqrt(perr2), math.sqrt(rerr2), it, True
            e2 = float(err @ err)
            if it == s.max_iterations or e2 > stall * history[it % s.stall_window]:
                break
            history[it % s.stall_window] = e2
            jac = pin.Jlog6(rel.inverse()) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL)  # -d err / dq
            hessian = jac.T @ jac
            hessian.flat[diagonal] += s.error_damping * 0.5 * e2 + s.damping
            dq = eigenpy.LDLT(hessian).solve(jac.T @ err)
            biggest = float(abs(dq).max())
            if biggest > s.max_step:
                dq *= s.max_step / biggest
            q = q + dq
            if (q < lower).any() or (q > upper).any():
                q = into_limits(q, lower, upper)
        return q, math.sqrt(perr2), math.sqrt(rerr2), it, False


# --------------------------------------------------------------------------- messages


def answer_ik(solver: IkSolver, request: IkRequest, *, seed: Vector, seed_used: str, deadline: float) -> IkReply:
    """Solve a validated request (one pose or a path) from ``seed`` and build the reply."""
    start = solver.now()
    poses = request.poses()
    targets = [pose_to_se3(p.position, rpy=p.rpy, quaternion=p.quaternion) for p in poses]
    path = solver.solve_path(targets, seed=seed, frame=request.frame, deadline=deadline)
    results = tuple(
        IkResult(
            ok=p.ok,
            positions=None if p.q is None else tuple(float(v) for v in p.q),
            position_error_m=p.position_error,
            orientation_error_rad=p.orientation_error,
            iterations=p.iterations,
            attempts=p.attempts,
            joint_step_rad=step,
            message=p.message,
        )
        for p, step in zip(path.poses, path.steps, strict=True)
    )
    iterations = sum(r.iterations for r in results)
    failed = [i for i, r in enumerate(results) if not r.ok]
    if failed:
        first = results[failed[0]]
        message = (
            first.message
            if len(results) == 1
            else (f"{len(failed)} of {len(results)} poses have no solution; first, pose {failed[0]}: {first.message}")
        )
    else:
        message = f"solved {len(results)} pose(s) in {iterations} iterations"
    return IkReply(
        ok=not failed,
        positions=None if failed else results[-1].positions,
        position_error_m=max(r.position_error_m for r in results),
        orientation_error_rad=max(r.orientation_error_rad for r in results),
        iterations=iterations,
        seed_used=seed_used,
        message=message,
        results=results,
        max_joint_step_rad=path.max_step,
        max_joint_step_index=path.max_step_index,
        solve_time_s=max(solver.now() - start, 0.0),
    )


def answer_fk(solver: IkSolver, request: FkRequest) -> FkReply:
    """The pose of the requested frame at the requested joint positions."""
    pose = solver.fk(request.positions, request.frame)
    return FkReply(
        frame=request.frame,
        position=tuple(float(v) for v in pose.translation),
        quaternion=tuple(float(v) for v in se3_to_quaternion(pose)),
        rpy=tuple(float(v) for v in se3_to_rpy(pose)),
        within_limits=solver.within_limits(request.positions),
    )
