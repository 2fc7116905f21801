"""Joint travel of the feeding cycle for every IK branch the first transport could land on (issue 14 req. 1).

Run:  .venv/bin/python bench/travel.py

The branch is chosen once per cycle: the PTP to safe_height solves its pose from the plate seed, and
every LIN segment after it (at_plate .. retract) follows on from there, seeded by the state before it.
So the cycle's joint travel is set by that one choice. This plans the cycle in process with the
planner's own code (``plan_segment``: LIN poses at 1 cm, batch IK, jump and collision checks, the
body-model timing) from every closed-form branch of safe_height (ur-analytic-ik), each joint at
every 2π-equivalent inside its limits, and prints, per feasible candidate, the total travel Σ|Δq|
over the eight segments, the largest single-joint move and the planned cycle time; refused ones say
why. The candidate the plate seed picks is marked. Every waypoint is at rest (no mouth following).
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common.config import DEFAULT_CONFIG, load_config  # noqa: E402
from common.impact import impact_model, load_speed_limits  # noqa: E402
from common.model import build_robot_model  # noqa: E402
from services.ik.seeds import load_ik_config  # noqa: E402
from services.ik.solver import IkSolver  # noqa: E402
from services.planner.collision import SceneChecker  # noqa: E402
from services.planner.path import PlanningError  # noqa: E402
from services.planner.segments import plan_segment, waypoint_pose  # noqa: E402
from services.planner.task import load_planner_config  # noqa: E402
from tools.local_ik import LocalIk  # noqa: E402

Array = npt.NDArray[np.float64]
TWO_PI = 2.0 * math.pi
FIRST = "safe_height"


@dataclass(frozen=True, slots=True)
class Candidate:
    start: Array  # rad (6,), safe_height's configuration
    travel: Array  # rad (6,), per joint over the cycle
    largest: float  # rad, the largest single-joint change of one segment
    duration: float  # s, planned
    refused: str  # '' when the whole cycle plans


class _Answer:
    """The IK client with one fixed answer for safe_height's pose and the IK service's solver for the rest."""

    def __init__(self, local: LocalIk, first: pin.SE3, answer: Array) -> None:
        self.local, self.first, self.answer = local, first, answer

    def solve_pose(self, pose: pin.SE3, *, seed_name: str) -> Array:
        return self.answer if pose.isApprox(self.first) else self.local.solve_pose(pose, seed_name=seed_name)

    def solve_path(self, poses: list[pin.SE3], *, seed: Array) -> tuple[Array, Array]:
        return self.local.solve_path(poses, seed=seed)


def main() -> None:
    feeding = load_config()
    robot = build_robot_model(feeding)
    ik_cfg = load_ik_config(DEFAULT_CONFIG)
    cfg = load_planner_config(DEFAULT_CONFIG)
    solver = IkSolver(robot, ik_cfg.solver, clock=time.monotonic)
    local = LocalIk(solver, ik_cfg, timeout=cfg.ik_timeout)
    checker = SceneChecker(feeding)
    impact = impact_model(feeding, robot, load_speed_limits(feeding.source))
    lower, upper = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    names = [w.name for w in cfg.waypoints]
    first = names.index(FIRST)
    target = waypoint_pose(cfg.waypoints[first])
    home = np.array(feeding.sim.initial_positions, dtype=np.float64)
    chosen = local.solve_pose(target, seed_name=cfg.waypoints[first].seed)

    starts: list[Array] = []
    for branch in solver.analytic_branches(target, chosen):
        sol = solver.solve(target, seed=np.clip(branch, lower, upper), deadline=time.monotonic() + cfg.ik_timeout)
        if not sol.ok or sol.q is None:
            continue
        turns = [
            [v + k * TWO_PI for k in (-1, 0, 1) if lower[j] <= v + k * TWO_PI <= upper[j]] for j, v in enumerate(sol.q)
        ]
        starts.extend(np.array(c) for c in itertools.product(*turns))
    unique: list[Array] = []
    for q in starts:
        if all(np.abs(q - u).max() > 1e-3 for u in unique):
            unique.append(q)

    def run(start: Array) -> Candidate:
        client = _Answer(local, target, start)
        q, travel, largest, duration = home.copy(), np.zeros(6), 0.0, 0.0
        for i, w in enumerate(cfg.waypoints):
            try:
                seg = plan_segment(
                    cfg,
                    robot,
                    client,
                    index=i,
                    mode=cfg.mode_of(i),
                    q_now=q,
                    limit=cfg.limits.of(w.phase),
                    checker=checker,
                    impact=impact,
                )
            except PlanningError as exc:
                return Candidate(start, travel, largest, duration, f"{w.name}: {exc}")
            step = np.abs(np.diff(seg.path.positions, axis=0)).sum(axis=0)
            travel += step
            largest = max(largest, float(np.abs(seg.goal - q).max()))
            duration += seg.path.timing.duration
            q = seg.goal
        return Candidate(start, travel, largest, duration, "")

    results = [run(q) for q in unique]
    results.sort(key=lambda c: (bool(c.refused), float(c.travel.sum())))
    feasible = len(results) - sum(bool(c.refused) for c in results)
    print(f"{len(unique)} starts for {FIRST} ({feasible} plan the whole cycle)")
    print(f"{'':2} {'safe_height configuration (rad)':<46} {'Σ|Δq|':>7} {'largest':>8} {'cycle':>7}  per joint")
    for c in results:
        mark = "*" if np.abs(c.start - chosen).max() < 1e-3 else " "
        conf = " ".join(f"{v:+.2f}" for v in c.start)
        if c.refused:
            print(f"{mark:2} {conf:<46} refused: {c.refused[:110]}")
            continue
        per = " ".join(f"{v:.2f}" for v in c.travel)
        print(f"{mark:2} {conf:<46} {c.travel.sum():7.2f} {c.largest:8.2f} {c.duration:6.2f}s  {per}")
    print("* the plate seed's choice (the planner's)")


if __name__ == "__main__":
    main()
