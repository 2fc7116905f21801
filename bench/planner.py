"""The three planning strategies of paper §3.4, each run through one feeding cycle on the simulated arm.

Run:  .venv/bin/python bench/planner.py [--fixed-duration 8]
      .venv/bin/python bench/planner.py --recording runs/<time>/run.mcap   # a `feeding demo` recording

Plans with the planner's core and the IK service's solver in process, executes
with the sim's own code (``SimWorld`` + ``Executor``) and measures the *actual*
spoon: per strategy, whether the cycle completes (or why a segment was refused),
waypoints reached, the largest spoon tilt from level and the largest distance
from the straight line during the feeding segment (the hybrid's LIN waypoints,
at_plate .. retract), the largest end error, and the cycle's duration; per hybrid
segment the body-model limit's use (common/impact.py) and the tip's peak speed towards the head. With
``--recording`` it measures the same per segment on a recording's
``robot/joint_states`` (FK of the recorded, actual joint positions).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import DEFAULT_CONFIG, load_config  # noqa: E402
from common.messages import JointState, JointTrajectory, decode_any  # noqa: E402
from common.model import RobotModel, build_robot_model  # noqa: E402
from common.recording.files import read_messages  # noqa: E402
from services.ik.seeds import load_ik_config  # noqa: E402
from services.planner.task import STRATEGIES, TASK_PHASES, load_planner_config  # noqa: E402
from tools.measure import measure_segments  # noqa: E402
from tools.offline import simulate_cycle  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--fixed-duration", type=float, default=0.0, help="s per segment (paper §3.1: 8-10 s)")
    parser.add_argument("--recording", type=Path, help="measure a recording (MCAP) instead of simulating")
    args = parser.parse_args()
    feeding = load_config()
    robot = build_robot_model(feeding)
    if args.recording:
        from_recording(args.recording, robot)
        return
    ik = load_ik_config(DEFAULT_CONFIG)
    planner = dataclasses.replace(load_planner_config(DEFAULT_CONFIG), fixed_duration=args.fixed_duration)
    feeding_names = {w.name for w in planner.waypoints if w.mode == "lin"}
    n = len(planner.waypoints)
    timing = f"fixed {args.fixed_duration:g} s per segment" if args.fixed_duration else "shortest within the limits"
    print(f"feeding cycle per strategy ({n} waypoints, {timing}); tilt and line deviation over the feeding segment")
    print(
        f"{'strategy':<10} {'result':<9} {'reached':>7} {'max tilt':>9} {'off line':>9} {'end err':>8} "
        f"{'contact':>8} {'peak q̇':>8} {'duration':>9}"
    )
    for strategy in STRATEGIES:
        r = simulate_cycle(feeding, planner, robot, ik, strategy=strategy)
        fed = [m for m in r.segments if m.waypoint in feeding_names]
        tilt = max((m.max_tilt for m in fed), default=float("nan"))
        dev = max((m.deviation for m in fed), default=float("nan"))
        err = max((m.position_error for m in r.segments), default=float("nan"))
        contact = max((m.max_contact for m in r.segments), default=0.0)
        peak = max((m.peak_velocity for m in r.segments), default=0.0)
        total = sum(m.duration for m in r.segments)
        print(
            f"{strategy:<10} {'ok' if not r.refused else 'refused':<9} {len(r.segments):>4}/{n} "
            f"{np.degrees(tilt):>7.3f}° {dev * 1e3:>6.2f} mm {err * 1e3:>5.2f} mm {contact:>6.1f} N "
            f"{peak:>5.3f}/s {total:>7.2f} s"
        )
        if r.refused:
            print(f"           refused: {r.refused}")
    print(
        "per segment, hybrid (duration s, limited by, tilt deg, off line mm; body model: planned and measured "
        "peak approach speed / v_allowed over every point and region, the spoon tip's peak speed towards the head m/s):"
    )
    for m in simulate_cycle(feeding, planner, robot, ik, strategy="hybrid").segments:
        print(
            f"  {m.waypoint:<12} {m.mode}  {m.duration:6.2f}  {m.limited_by:<18} {np.degrees(m.max_tilt):7.3f}"
            f"  {m.deviation * 1e3:6.2f}  {m.planned_approach_use:5.2f}  {m.peak_approach_use:5.2f}"
            f"  {m.peak_face_speed:6.3f}"
        )
    # Issue 14 req. 2: the cycle against the quintic baseline, in the same run.
    quintic = dataclasses.replace(
        planner,
        limits=dataclasses.replace(
            planner.limits,
            **{ph: dataclasses.replace(planner.limits.of(ph), joint_jerk=0.0) for ph in TASK_PHASES},
        ),
    )
    print(
        "hybrid cycle, time-optimal jerk-limited timing (PTP: Ruckig; LIN: reachability, services/planner/topp.py) "
        "against one quintic per segment:"
    )
    for name, cfg in (("optimal", planner), ("quintic", quintic)):
        r = simulate_cycle(feeding, cfg, robot, ik, strategy="hybrid")
        ptp = sum(m.duration for m in r.segments if m.mode == "ptp")
        lin = sum(m.duration for m in r.segments if m.mode == "lin")
        total = sum(m.duration for m in r.segments)
        peak = max((m.peak_velocity for m in r.segments), default=0.0)
        print(
            f"  {name:<8} cycle {total:6.2f} s, PTP {ptp:6.2f} s, LIN {lin:6.2f} s; peak joint speed {peak:.3f} rad/s"
        )


def from_recording(path: Path, robot: RobotModel) -> None:
    trajectories, states = [], []
    for rec in read_messages(path, topics=["robot/trajectory", "robot/joint_states"]):
        msg = decode_any(rec.data)
        if isinstance(msg, JointTrajectory):
            trajectories.append(msg)
        elif isinstance(msg, JointState):
            states.append(msg)
    segments = measure_segments(trajectories, states, robot, load_planner_config(DEFAULT_CONFIG))
    print(f"{path}: {len(segments)} planner segments, {len(states)} joint states (actual poses by FK)")
    print(f"{'waypoint':<12} {'feeding':>7} {'end err':>8} {'max tilt':>9} {'off line':>9} {'peak q̇':>8}")
    for m in segments:
        print(
            f"{m.waypoint:<12} {'yes' if m.feeding else '':>7} {m.position_error * 1e3:>5.2f} mm "
            f"{np.degrees(m.max_tilt):>7.3f}° {m.deviation * 1e3:>6.2f} mm {m.peak_velocity:>5.3f}/s"
        )
    fed = [m for m in segments if m.feeding]
    if fed:
        tilt = np.degrees(max(m.max_tilt for m in fed))
        dev = max(m.deviation for m in fed) * 1e3
        print(f"feeding segment: max tilt {tilt:.3f}°, max {dev:.2f} mm off the straight line")


if __name__ == "__main__":
    main()
