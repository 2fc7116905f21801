"""Sim throughput: physics steps/s and real-time factor, with and without publishing.

Run:  .venv/bin/python bench/sim.py [--seconds 20]

1. bare MuJoCo ``mj_step`` of the feeding scene (no servo, no trajectory);
2. the sim's loop body in process: trajectory reference, feed-forward servo,
   contacts and message encoding at 250 Hz, nothing sent;
3. the real sim node at ``--speed max`` publishing joint_states, contacts and
   status over Zenoh to a subscriber in this process, counting what arrives.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import load_config  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.messages import JOINT_NAMES, JointTrajectory, TrajectoryPoint  # noqa: E402
from common.session import SessionOptions, open_session  # noqa: E402
from services.sim.node import SimNode, SimOptions  # noqa: E402
from services.sim.physics import SimWorld  # noqa: E402


def swing(q0: np.ndarray, seconds: float) -> JointTrajectory:
    """A slow back-and-forth so the servo and interpolation do real work."""
    pts = []
    for k in range(1, int(seconds // 2) + 1):
        sign = 1 if k % 2 else -1
        pts.append(
            TrajectoryPoint(positions=q0 + sign * np.array([0.3, 0.2, -0.2, 0.2, 0.2, 0.3]), time_from_start=2.0 * k)
        )
    return JointTrajectory(id="bench", source="bench", phase="transport", joint_names=JOINT_NAMES, points=pts)


def bench_bare(cfg, seconds: float) -> float:  # type: ignore[no-untyped-def]
    w = SimWorld(cfg)
    n = int(seconds / cfg.sim.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(w.model, w.data)
    return n / (time.perf_counter() - t0)


def bench_loop(cfg, seconds: float) -> float:  # type: ignore[no-untyped-def]
    from common.trajectory import Limits
    from services.sim.core import Executor

    w = SimWorld(cfg)
    lim = Limits(w.lower, w.upper, np.array(cfg.sim.velocity_limits), cfg.sim.start_tolerance, 16)
    ex = Executor(lim, w.q())
    ex.command(swing(w.q(), seconds), 0.0, w.q(), w.qd())
    from common.messages import JointState
    from services.sim.outputs import Every

    every = Every.of(cfg)
    n = every.control * int(seconds / (cfg.sim.timestep * every.control))
    t0 = time.perf_counter()
    while w.steps < n:  # a control period a pass, as the node steps
        q, qd, qdd = ex.reference(w.time + cfg.sim.timestep)
        w.advance(q, qd, qdd, every.control)
        if w.steps % every.publish == 0:
            JointState(
                stamp_ns=w.stamp_ns, seq=0, name=JOINT_NAMES, position=w.q(), velocity=w.qd(), effort=w.effort()
            ).encode()
            w.take_contact_peak()
    return n / (time.perf_counter() - t0)


def bench_node(cfg, seconds: float) -> tuple[float, int, int]:  # type: ignore[no-untyped-def]
    keys = Keys("bench")
    hub = "tcp/127.0.0.1:0"
    session = open_session(SessionOptions(listen=(hub,)))
    received = [0]
    sub = session.declare_subscriber(keys.joint_states, lambda s: received.__setitem__(0, received[0] + 1))
    node = SimNode(cfg, session, keys, SimOptions(speed=0.0, duration=seconds))
    node.executor.command(swing(node.world.q(), seconds), 0.0, node.world.q(), node.world.qd())
    stop = threading.Event()
    t0 = time.perf_counter()
    node.run(stop)
    wall = time.perf_counter() - t0
    steps = node.world.steps
    published = node.seq
    node.close()
    sub.undeclare()
    session.close()
    return steps / wall, published, received[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="sim seconds per case (default 20)")
    args = ap.parse_args()
    cfg = load_config()
    rate = 1.0 / cfg.sim.timestep
    bare = bench_bare(cfg, args.seconds)
    loop = bench_loop(cfg, args.seconds)
    node, published, received = bench_node(cfg, args.seconds)
    print(f"feeding scene, {cfg.sim.timestep * 1e3:g} ms steps, {args.seconds:.0f} sim s per case")
    print(f"{'case':<44} {'steps/s':>10} {'x real time':>12}")
    print(f"{'bare mj_step':<44} {bare:>10.0f} {bare / rate:>12.1f}")
    print(f"{'sim loop in process, no publishing':<44} {loop:>10.0f} {loop / rate:>12.1f}")
    print(f"{'sim node --speed max, publishing over Zenoh':<44} {node:>10.0f} {node / rate:>12.1f}")
    print(f"joint_states published {published}, received by a local subscriber {received}")


if __name__ == "__main__":
    main()
