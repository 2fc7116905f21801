"""An in-process IK client on the IK service's own solver, for tests and benchmarks (no Zenoh).

It answers exactly what ``ik/query`` would (same solver, same seeds, same
settings), so the planner's core can be exercised and benchmarked without
processes.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from services.ik.seeds import IkConfig
from services.ik.solver import IkSolver
from services.planner.path import PlanningError

Array = npt.NDArray[np.float64]


class LocalIk:
    """:class:`services.planner.segments.IkClient` on an :class:`IkSolver` in this process."""

    def __init__(self, solver: IkSolver, config: IkConfig, *, timeout: float = 2.0) -> None:
        self.solver = solver
        self.config = config
        self.timeout = timeout
        self.requests = 0  # IK requests answered (one per PTP target, one per LIN line)

    def solve_pose(self, pose: pin.SE3, *, seed_name: str) -> Array:
        self.requests += 1
        seed = np.asarray(self.config.seeds.get(seed_name), dtype=np.float64)
        sol = self.solver.solve(pose, seed=seed, deadline=time.monotonic() + self.timeout)
        if not sol.ok or sol.q is None:
            raise PlanningError(f"IK found no solution for the target: {sol.message}")
        return sol.q

    def solve_path(self, poses: list[pin.SE3], *, seed: Array) -> tuple[Array, Array]:
        self.requests += 1
        out = self.solver.solve_path(poses, seed=seed, deadline=time.monotonic() + self.timeout)
        if not out.ok:
            bad = next(i for i, p in enumerate(out.poses) if not p.ok)
            raise PlanningError(f"IK found no solution for LIN pose {bad} of {len(poses)}: {out.poses[bad].message}")
        return np.array([p.q for p in out.poses]), np.array(out.steps)
