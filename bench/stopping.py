"""Stopping of the simulated arm after a hold, from speed, towards the face: the SSM's stopping figures.

Run:  .venv/bin/python bench/stopping.py [--perfect]

In process, the sim's own code (``SimWorld`` with its servo and feed-forward, the
``Executor``): the arm moves the spoon tip straight along +x (into the face, at the
mouth pose's height) with a joint-space cubic whose middle reaches the test speed;
at the middle the safety monitor's hold is commanded (one point at the measured
positions, zero velocity, as ``services.safety.core`` sends it). Per speed: the tip's
speed at the hold, the distance it travels after it, the time until it is slower than
1 mm/s, and the ratio distance / speed (the effective stopping time T_d of
``[speed_limits]``: a linear servo stops in a distance proportional to the speed).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import load_config  # noqa: E402
from common.messages import JOINT_NAMES, JointTrajectory, TrajectoryPoint  # noqa: E402
from common.model import build_robot_model  # noqa: E402
from common.trajectory import Limits  # noqa: E402
from services.safety.estimators import Kinematics  # noqa: E402
from services.sim.core import Executor  # noqa: E402
from services.sim.outputs import Every  # noqa: E402
from services.sim.physics import SimWorld  # noqa: E402

AT_MOUTH = np.array([-3.7073, -1.8555, 2.4236, -0.568, -5.2781, 1.5708])  # [demo] at_mouth: tip at (0.55, 0, 0.26)


def _along_x(kin: Kinematics, q: np.ndarray, dx: float) -> np.ndarray:
    """Joint positions with the tip ``dx`` m further along world x, same orientation.

    Damped least squares in 1 cm steps, each from the previous solution (one IK branch).
    """
    start = kin.tool_position(q)
    qi = q.copy()
    n = max(1, int(np.ceil(abs(dx) / 0.01)))
    for i in range(1, n + 1):
        target = start + np.array([dx * i / n, 0.0, 0.0])
        for _ in range(50):
            _, _, _, jac = kin.dynamics(qi, np.zeros(6))
            err = np.concatenate([target - kin.tool_position(qi), np.zeros(3)])
            qi = qi + np.linalg.solve(jac.T @ jac + 1e-8 * np.eye(6), jac.T @ err)
            if np.linalg.norm(err) < 1e-7:
                break
    return qi


def _traj(name: str, phase: str, q: np.ndarray, duration: float) -> JointTrajectory:
    return JointTrajectory(
        id=name,
        source="bench" if phase != "hold" else "safety",
        phase=phase,
        waypoint=name,
        joint_names=JOINT_NAMES,
        points=(TrajectoryPoint(positions=tuple(q), velocities=(0.0,) * 6, time_from_start=duration),),
    )


def stop_from(speed: float, *, imperfect: bool, travel: float = 0.07) -> tuple[float, float, float]:
    """Tip speed at the hold (m/s), distance after it (m), time until slower than 1 mm/s (s)."""
    base = load_config()
    imp = dataclasses.replace(base.sim.imperfections, enabled=imperfect)
    cfg = dataclasses.replace(base, sim=dataclasses.replace(base.sim, imperfections=imp))
    kin = Kinematics(build_robot_model(base))
    q_end = AT_MOUTH  # the hold comes halfway, 5.5 cm before the lips: no contact
    q_start = _along_x(kin, q_end, -travel)
    world = SimWorld(cfg)
    world.reset(q_start)
    limits = Limits(world.lower, world.upper, np.array(cfg.sim.velocity_limits), cfg.sim.start_tolerance, 16)
    ex = Executor(limits, q_start)
    duration = 1.5 * travel / speed  # the executor's cubic peaks at 1.5 × mean speed at its middle
    ex.command(_traj("move", "contact", q_end, duration), world.time, world.q(), world.qd())
    dt = cfg.sim.timestep
    held_at: np.ndarray | None = None
    v_hold = travel_after = t_stop = 0.0
    t_hold = 0.0
    n = Every.of(cfg).control
    for _ in range(round((duration / 2 + 1.0) / (dt * n))):  # a control period a pass, as the sim node steps
        world.advance(*ex.reference(world.time + dt), n)
        x = kin.tool_position(world.q())
        v = float(np.linalg.norm(kin.flange_and_twist(world.q(), world.qd())[1][:3]))
        if held_at is None and world.time >= duration / 2:
            ex.command(_traj("hold", "hold", world.q(), 0.0), world.time, world.q(), world.qd())
            held_at, v_hold, t_hold = x.copy(), v, world.time
            continue
        if held_at is not None:
            travel_after = max(travel_after, float(np.linalg.norm(x - held_at)))
            if t_stop == 0.0 and v < 0.001:
                t_stop = world.time - t_hold
    return v_hold, travel_after, t_stop


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--perfect", action="store_true", help="imperfections off")
    args = p.parse_args()
    print(f"imperfections {'off' if args.perfect else 'on'}; hold at the middle of a +x move at the mouth pose")
    print(f"{'speed m/s':>10} {'at hold':>8} {'stop mm':>8} {'stop ms':>8} {'T_d = d/v ms':>13}")
    for speed in (0.03, 0.056, 0.1, 0.15, 0.3, 0.5):
        v, d, t = stop_from(speed, imperfect=not args.perfect)
        print(f"{speed:>10.3f} {v:>8.3f} {d * 1000:>8.2f} {t * 1000:>8.0f} {d / v * 1000:>13.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
