"""Tool tracking error of the sim's servo, with and without feed-forward.

Run:  .venv/bin/python bench/tracking.py

Moves the arm through a joint-space route (ROUTE below: the plate, the mouth and back, on the
scenarios' named poses) in process and compares, every physics step, the spoon tip's actual position
with the position the reference joint trajectory puts it at (same MuJoCo
model, forward kinematics of the reference). Prints max / p99 / RMS error per
case: the Menagerie servo alone (ctrl = q_ref) and the sim's default servo
(inverse-dynamics and velocity feed-forward).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import load_config  # noqa: E402
from common.messages import JOINT_NAMES, JointTrajectory, TrajectoryPoint  # noqa: E402
from common.trajectory import Limits  # noqa: E402
from services.sim.core import Executor  # noqa: E402
from services.sim.outputs import Every  # noqa: E402
from services.sim.physics import SimWorld  # noqa: E402
from tests.scenarios.definitions import ABOVE_PLATE, AT_MOUTH, HOME, NEAR_PERSON, SAFE_HEIGHT  # noqa: E402

# (name, phase, joint positions rad in UR order, s from the previous one): the scenarios' named poses
ROUTE: tuple[tuple[str, str, tuple[float, ...], float], ...] = (
    ("above_plate", "transport", ABOVE_PLATE, 6.0),
    ("near_person", "approach", NEAR_PERSON, 6.0),
    ("at_mouth", "contact", AT_MOUTH, 3.0),
    ("retract", "retract", NEAR_PERSON, 3.0),
    ("safe_height", "transport", SAFE_HEIGHT, 5.0),
    ("home", "transport", HOME, 5.0),
)


def run(feedforward: bool) -> np.ndarray:
    cfg = load_config()
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, feedforward=feedforward))
    w = SimWorld(cfg)
    lim = Limits(w.lower, w.upper, np.array(cfg.sim.velocity_limits), cfg.sim.start_tolerance, 16)
    ex = Executor(lim, w.q())
    ref = mujoco.MjData(w.model)
    errors = []
    dt, n = cfg.sim.timestep, Every.of(cfg).control
    for name, phase, positions, duration in ROUTE:
        traj = JointTrajectory(
            id=name,
            source="bench",
            phase=phase,
            joint_names=JOINT_NAMES,
            points=[TrajectoryPoint(positions=positions, time_from_start=duration)],
        )
        out = ex.command(traj, w.time, w.q(), w.qd())
        assert out.accepted, out.reason
        for _ in range(int((duration + 0.5) / (dt * n))):  # a control period a pass, as the sim node steps
            q, qd, qdd = ex.reference(w.time + dt)
            w.advance(q, qd, qdd, n)
            ref.qpos[w.idx.arm_qpos] = ex.reference(w.time)[0]
            mujoco.mj_kinematics(w.model, ref)
            errors.append(np.linalg.norm(ref.site_xpos[w.idx.tool_site] - w.data.site_xpos[w.idx.tool_site]))
    return np.array(errors)


def main() -> None:
    print("spoon-tip tracking error over the joint-space route (mm)")
    print(f"{'servo':<46} {'max':>8} {'p99':>8} {'rms':>8}")
    for name, ff in (("Menagerie position servo alone", False), ("+ inverse-dynamics/velocity feed-forward", True)):
        e = run(ff) * 1e3
        print(f"{name:<46} {e.max():>8.3f} {np.percentile(e, 99):>8.3f} {np.sqrt(np.mean(e**2)):>8.3f}")


if __name__ == "__main__":
    main()
