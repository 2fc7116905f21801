"""Every headline figure of issue 14 as a ratio to its anchor, each pair measured in this one run.

Run:  .venv/bin/python bench/ratios.py [--seconds 10] [--poses 500] [--round-trips 200]   (make bench)

1. the sim node at ``--speed max`` publishing over Zenoh against bare ``mj_step`` of the same scene
   (bench/sim.py's cases);
2. the IK service's solver in process, with its settings, against ``ur-analytic-ik`` on the same poses'
   flange frames (bench/ik.py's cases), median against median;
3. one IK query's Zenoh round trip against an FK query's, to the real service process (the transport
   floor);
4. the hybrid feeding cycle's duration with Ruckig-timed PTP segments against the same cycle with one
   quintic per segment under the same limits (planned and executed in process, tools/offline);
5. a whole feeding cycle in lockstep with safety on (bench/lockstep.py): its sim time against its wall time, each
   process's CPU s per sim s beside bare ``mj_step`` of the same scene and step in the same run, and the CPU bound
   of this machine (its cores over the stack's CPU seconds per sim second).

Clocks: ``time.perf_counter`` of this process for 1-3; sim time for 4; sim time over ``time.monotonic`` for 5.
Each ratio's two figures come
from the same run on the same machine, so the ratio, not the figures, is what compares across machines.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import ik as ik_bench  # noqa: E402
import lockstep as lockstep_bench  # noqa: E402
import sim as sim_bench  # noqa: E402
import ur_analytic_ik  # noqa: E402

from common.config import DEFAULT_CONFIG, load_config  # noqa: E402
from common.model import build_robot_model  # noqa: E402
from services.ik.seeds import load_ik_config  # noqa: E402
from services.ik.solver import IkSolver  # noqa: E402
from services.planner.task import TASK_PHASES, load_planner_config  # noqa: E402
from tools.offline import simulate_cycle  # noqa: E402


def line(name: str, value: float, anchor: float, unit: str, what: str, target: str = "") -> None:
    ratio = value / anchor if anchor else float("nan")
    print(f"  {name:<34} {value:10.4g} {unit:<8} vs {anchor:10.4g} {unit:<8} {ratio:8.2f}x  {what}{target}")


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--seconds", type=float, default=10.0, help="sim seconds per sim case (default 10)")
    p.add_argument("--poses", type=int, default=500, help="random reachable IK poses (default 500)")
    p.add_argument("--round-trips", type=int, default=200, help="IK and FK queries over Zenoh (default 200)")
    args = p.parse_args()
    cfg = load_config()
    print("issue 14 figures, each against its anchor measured in this run")

    seconds = max(args.seconds, 2.0)  # the node's test motion swings every 2 s
    bare = sim_bench.bench_bare(cfg, seconds)
    node, _, _ = sim_bench.bench_node(cfg, seconds)
    line("sim node, publishing (steps/s)", node, bare, "steps/s", "of bare mj_step")

    robot = build_robot_model(cfg)
    ik_cfg = load_ik_config(DEFAULT_CONFIG)
    solver = IkSolver(robot, ik_cfg.solver, clock=time.perf_counter)
    rng = np.random.default_rng(0)
    configs = rng.uniform(robot.lower, robot.upper, size=(args.poses, 6))
    targets = [solver.fk(q) for q in configs]
    flanges = [np.ascontiguousarray(solver.fk(q, "flange").homogeneous) for q in configs]
    home = np.tile(np.array(ik_cfg.seeds.home), (args.poses, 1))
    ik_bench.in_process(solver, targets[:50], home[:50])  # warm-up
    ok, ours = ik_bench.in_process(solver, targets, home)
    analytic = []
    for flange in flanges:
        t0 = time.perf_counter()
        ur_analytic_ik.ur5e.inverse_kinematics(flange)
        analytic.append(time.perf_counter() - t0)
    line(
        "IK in process, median (ms)",
        np.median(ours) * 1e3,
        np.median(analytic) * 1e3,
        "ms",
        "of ur-analytic-ik",
        f" (target <= 5x; success {ok:.1%})",
    )
    plate = solver.fk(ik_cfg.seeds.plate)
    step = np.array([0.14, -0.42, 0.2]) / np.linalg.norm([0.14, -0.42, 0.2]) * 0.01
    path = [ik_bench.IkPose(position=tuple(plate.translation + i * step), rpy=(0.0, 0.0, 0.0)) for i in range(60)]
    rt = ik_bench.over_zenoh(targets, min(args.round_trips, args.poses), path)
    line(
        "IK round trip over Zenoh, median",
        np.median(rt.ik) * 1e3,
        np.median(rt.fk) * 1e3,
        "ms",
        "of the FK round trip",
        " (target <= 2x)",
    )

    feeding = load_config()
    planner = load_planner_config(DEFAULT_CONFIG)
    quintic = dataclasses.replace(
        planner,
        limits=dataclasses.replace(
            planner.limits, **{ph: dataclasses.replace(planner.limits.of(ph), joint_jerk=0.0) for ph in TASK_PHASES}
        ),
    )
    cycles = []
    for c in (planner, quintic):
        r = simulate_cycle(feeding, c, robot, ik_cfg, strategy="hybrid")
        assert not r.refused, r.refused
        cycles.append(sum(m.duration for m in r.segments))
    line("feeding cycle, hybrid (sim s)", cycles[0], cycles[1], "s", "of one quintic per segment")
    with tempfile.TemporaryDirectory(prefix="ratios-lockstep-") as tmp:
        sim_s, wall_s, cpu = lockstep_bench.run_cycle(Path(tmp))
    cores = os.cpu_count() or 1
    line(
        "lockstep cycle, safety on (sim s)",
        sim_s,
        wall_s,
        "s",
        "of wall time: the real-time factor",
        " (target >= 10x)",
    )
    print(f"  {'':<34} each process's share of the stack, beside bare mj_step of the same scene and step:")
    total = lockstep_bench.print_shares(cpu, sim_s, lockstep_bench.bare_cpu_per_sim_s())
    print(f"  {'':<34} on {cores} cores at most {cores / total:.2f}x real time (target: <= 0.20 CPU s per sim s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
