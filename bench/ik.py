"""IK figures in one run: success, in-process solve time, Zenoh round trip, analytic comparison.

Run:  .venv/bin/python bench/ik.py [--poses 1000] [--round-trips 200]

Targets are the tool poses of random in-limit configurations (reachable by
construction), solved from the ``home`` seed, as TRAC-IK's published figures
solve random poses from one nominal seed.

1. in process, the service's [ik] config: success rate, median / p99 / mean;
2. the same with ``extra_attempts = 0`` (first solution found, no search for
   a nearer one: TRAC-IK's "Speed" protocol);
3. seeded 0.05 rad from the answer, like consecutive poses of a path;
4. the real service process over Zenoh (loopback TCP, peer to peer): one pose
   per query, and a 60-pose path per query;
5. ``ur-analytic-ik`` (closed form, UR DH parameters, all up to 8 solutions) on
   the same poses' flange frames, and the ratio of the median times;
6. the ratio of the single-pose IK round trip to the FK round trip (the transport floor).

The service's solver starts from those analytic branches itself (``[ik.solver] analytic``): Newton from
the seed when it is near, else the nearest branch refined for the Menagerie model (services/ik/solver.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ur_analytic_ik  # noqa: E402

from common.config import DEFAULT_CONFIG, load_config  # noqa: E402
from common.geometry import se3_to_quaternion  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.messages import FkRequest, IkPose, IkReply, IkRequest, Message, decode_any  # noqa: E402
from common.model import build_robot_model  # noqa: E402
from services.ik.seeds import load_ik_config  # noqa: E402
from services.ik.solver import IkSolver  # noqa: E402
from tests.support import ServiceProcess, free_port, open_test_session  # noqa: E402

TRAC_IK = "TRAC-IK UR5 (traclabs/trac_ik README): 99.17 % success, 0.37 ms mean; KDL 16.5 %, 4.2 ms"


def stats_ms(seconds: list[float]) -> str:
    a = np.array(seconds) * 1e3
    return f"median {np.median(a):7.3f} ms   p99 {np.percentile(a, 99):7.3f} ms   mean {a.mean():7.3f} ms"


def in_process(solver: IkSolver, targets: list[pin.SE3], seeds: np.ndarray) -> tuple[float, list[float]]:
    """Success rate and per-pose solve times (s), 2 s budget each."""
    times, ok = [], 0
    for target, seed in zip(targets, seeds, strict=True):
        t0 = time.perf_counter()
        sol = solver.solve(target, seed=seed, deadline=t0 + 2.0)
        times.append(time.perf_counter() - t0)
        ok += sol.ok
    return ok / len(targets), times


@dataclass
class RoundTrips:
    ok: float  # fraction of single-pose queries answered ok
    ik: list[float]  # s, single-pose query round trips
    solve: list[float]  # s, the service's own solve_time_s of those
    fk: list[float]  # s, FK query round trips: transport and service overhead
    path: list[float]  # s, 60-pose path query round trips


def get(session: zenoh.Session, key: str, payload: bytes) -> Message | None:
    for reply in session.get(key, payload=payload, timeout=10.0):
        if reply.ok is not None:
            return decode_any(reply.ok.payload.to_bytes())
    return None


def timed(session: zenoh.Session, key: str, payload: bytes) -> tuple[float, Message | None]:
    t0 = time.perf_counter()
    msg = get(session, key, payload)
    return time.perf_counter() - t0, msg


def over_zenoh(targets: list[pin.SE3], n: int, path: list[IkPose]) -> RoundTrips:
    """Start the service as a process; time FK queries, n single-pose IK queries and 20 path queries."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    logs = Path(tempfile.mkdtemp(prefix="bench-ik-"))
    proc = ServiceProcess("services.ik", ["--listen", endpoint, "--no-connect", "--log-level", "WARNING"], logs)
    session = open_test_session(endpoint)
    keys = Keys()
    fk_payload = FkRequest(positions=(0.0,) * 6).encode()
    try:
        deadline = time.monotonic() + 30
        while get(session, keys.ik_fk, fk_payload) is None:
            if time.monotonic() > deadline or not proc.alive():
                raise SystemExit(f"the IK service did not start; see {proc.log_path}")
        requests = [
            IkRequest(
                position=tuple(float(v) for v in t.translation),
                quaternion=tuple(float(v) for v in se3_to_quaternion(t)),
                seed_name="home",
            ).encode()
            for t in targets[:n]
        ]
        for payload in requests[:20]:  # warm-up
            get(session, keys.ik_query, payload)
        out = RoundTrips(ok=0.0, ik=[], solve=[], fk=[], path=[])
        for _ in range(n):
            out.fk.append(timed(session, keys.ik_fk, fk_payload)[0])
        solved = 0
        for payload in requests:
            dt, reply = timed(session, keys.ik_query, payload)
            out.ik.append(dt)
            if isinstance(reply, IkReply):
                solved += reply.ok
                out.solve.append(reply.solve_time_s)
        out.ok = solved / n
        path_payload = IkRequest(path=tuple(path), seed_name="plate").encode()
        for _ in range(20):
            dt, reply = timed(session, keys.ik_query, path_payload)
            if not (isinstance(reply, IkReply) and reply.ok):
                raise SystemExit(f"the 60-pose bench path failed: {reply}")
            out.path.append(dt)
        return out
    finally:
        session.close()
        proc.stop()


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--poses", type=int, default=1000, help="random reachable poses (default 1000)")
    parser.add_argument("--round-trips", type=int, default=200, help="single-pose Zenoh queries (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the poses")
    args = parser.parse_args()

    robot = build_robot_model(load_config())
    ik_cfg = load_ik_config(DEFAULT_CONFIG)
    solver = IkSolver(robot, ik_cfg.solver, clock=time.perf_counter)
    first = IkSolver(robot, dataclasses.replace(ik_cfg.solver, extra_attempts=0), clock=time.perf_counter)
    rng = np.random.default_rng(args.seed)
    configs = rng.uniform(robot.lower, robot.upper, size=(args.poses, 6))
    targets = [solver.fk(q) for q in configs]
    flanges = [np.ascontiguousarray(solver.fk(q, "flange").homogeneous) for q in configs]
    home = np.tile(np.array(ik_cfg.seeds.home), (args.poses, 1))
    near = np.clip(configs + rng.normal(0.0, 0.05, configs.shape), robot.lower, robot.upper)

    s = ik_cfg.solver
    print(
        f"IK bench: {args.poses} random reachable tool poses from seed 'home'; {platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}"
    )
    print(f"tolerance {s.position_tolerance * 1e3:g} mm / {s.orientation_tolerance * 1e3:g} mrad, 2 s per pose")
    in_process(solver, targets[:50], home[:50])  # warm-up
    ok, t_default = in_process(solver, targets, home)
    print(f"  in process, service config     success {ok:7.2%}   {stats_ms(t_default)}")
    ok_first, t_first = in_process(first, targets, home)
    print(f"  in process, first solution     success {ok_first:7.2%}   {stats_ms(t_first)}")
    ok_near, t_near = in_process(solver, targets, near)
    print(f"  in process, seed 0.05 rad off  success {ok_near:7.2%}   {stats_ms(t_near)}")

    plate = solver.fk(ik_cfg.seeds.plate)
    step = np.array([0.14, -0.42, 0.2]) / np.linalg.norm([0.14, -0.42, 0.2]) * 0.01  # 1 cm towards the mouth
    path = [IkPose(position=tuple(plate.translation + i * step), rpy=(0.0, 0.0, 0.0)) for i in range(60)]
    rt = over_zenoh(targets, min(args.round_trips, args.poses), path)
    print(f"  Zenoh round trip, one pose     success {rt.ok:7.2%}   {stats_ms(rt.ik)}")
    print(f"    of which solving in service                    {stats_ms(rt.solve)}")
    print(f"  Zenoh round trip, FK (floor)                     {stats_ms(rt.fk)}")
    print(f"  Zenoh round trip, 60-pose path                   {stats_ms(rt.path)}")

    t_an, found = [], 0
    for flange in flanges:
        t0 = time.perf_counter()
        sols = ur_analytic_ik.ur5e.inverse_kinematics(flange)
        t_an.append(time.perf_counter() - t0)
        found += bool(sols)
    print(f"  ur-analytic-ik, all solutions  found   {found / args.poses:7.2%}   {stats_ms(t_an)}")
    ratio = np.median(t_default) / np.median(t_an)
    ratio_first = np.median(t_first) / np.median(t_an)
    print(
        f"  ratio of medians, ours / analytic: {ratio:.1f}x (service config; target <= 5x), "
        f"{ratio_first:.1f}x (first solution)"
    )
    trip = np.median(rt.ik) / np.median(rt.fk)
    print(f"  ratio of medians, IK round trip / FK round trip: {trip:.2f}x (target <= 2x)")
    print(f"  reference: {TRAC_IK}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
