"""Safety monitors against ground truth: the paper's and the default, side by side, imperfections on.

Run:  .venv/bin/python bench/safety.py [--each] [--perfect]

For every scenario of tests/scenarios (the head leaning into the spoon, a hand across
the plate-to-mouth line, seen and unseen by the tracker, a waypoint edited into the table, an
approach too fast for the face, the paper's §3.3 large initial error, a nominal feeding cycle)
and each monitor configuration: whether the
collision was detected, the latency from the first true contact (> 0.5 N of
sim/truth/contacts ground truth) to the hold, the peak true contact force, the true force
when the hold was published, the stopping distance of the spoon after the hold, and
false trips (a trip without contact; a person-guard or speed-check hold before a real
threat touches is "prevented", not a false trip), and the largest approach speed of any arm
point towards any body region over its body-model limit (services/safety/speed.py).
Monitors: ``paper`` (§2.5 exactly: paper estimator, hold, static head, no speed check),
``default`` (config/feeding.toml: tracking + momentum + the person guard, retract near the
face, the speed check), ``contact`` (the default without the
guard: what the contact estimators alone achieve). ``--each`` adds the tracking and
momentum estimators alone. In process: the sim's world, executor and servo with the Monitor in
the loop, no transport latency (Zenoh loopback adds ~0.4 ms median, field notes).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.scenarios.definitions import SCENARIOS  # noqa: E402
from tests.scenarios.table import markdown, run_all  # noqa: E402


def judge_cost_ms(n: int = 2000, *, no_speed: bool = False) -> float:
    """Wall ms per joint state of the default monitor: decode, estimators, guard, speed check (or ``no_speed``)."""
    import dataclasses

    import numpy as np

    from common.config import load_config
    from common.messages import JOINT_NAMES, JointState, PersonPercept
    from common.model import build_robot_model
    from common.trajectory import Limits
    from services.safety.config import load_safety_config
    from services.safety.core import Monitor
    from services.safety.proximity import person_guard
    from services.safety.speed import speed_check

    cfg = load_config()
    scfg = dataclasses.replace(load_safety_config(cfg.source), startup_s=0.0)
    robot = build_robot_model(cfg)
    limits = Limits(
        lower=robot.lower,
        upper=robot.upper,
        velocity=np.full(6, 1e3),
        start_tolerance=cfg.sim.start_tolerance,
        samples_per_segment=1,
    )
    head = np.array(cfg.scene.head_center)
    guard = person_guard(cfg, scfg.proximity)
    speed = speed_check(cfg, robot) if scfg.speed_check and not no_speed else None
    monitor = Monitor(scfg, robot, head_center=head, limits=limits, guard=guard, speed=speed)
    q = np.array(cfg.sim.initial_positions)
    payloads = [
        JointState(
            stamp_ns=k * 4_000_000, seq=k, name=JOINT_NAMES, position=tuple(q), velocity=(0.05,) * 6, effort=(0.0,) * 6
        ).encode()
        for k in range(n)
    ]
    # 0.05 rad/s on every joint, so the speed check's at-rest shortcut does not apply (the momentum observer
    # reads that as a contact and trips: every estimator and the check still run on every state, as when ok).
    t0 = time.perf_counter()
    for k, payload in enumerate(payloads):
        if k % 8 == 0:  # a perceived frame every 32 ms (~30 Hz), as perception/person delivers them
            monitor.on_person(
                PersonPercept(
                    stamp_ns=k * 4_000_000,
                    seq=k // 8,
                    face_visible=True,
                    confidence=1.0,
                    head_center=tuple(head),
                    head_quaternion=(1.0, 0.0, 0.0, 0.0),
                    mouth=tuple(head - np.array([0.15, 0.0, 0.05])),
                    facing=(-1.0, 0.0, 0.0),
                )
            )
        monitor.on_joint_state(JointState.decode(payload), k * 0.004)
    return (time.perf_counter() - t0) / n * 1000


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--each", action="store_true", help="also each estimator alone")
    p.add_argument("--perfect", action="store_true", help="imperfections off (a flattering sim)")
    args = p.parse_args()
    monitors = ["paper", "default", "contact"] + (["tracking", "momentum"] if args.each else [])
    t0 = time.perf_counter()
    rows = run_all(monitors, list(SCENARIOS), imperfect=not args.perfect)
    print(markdown(rows))
    nominal = [r for _, r in rows if r.nominal]
    print(
        f"\nimperfections {'off' if args.perfect else 'on'}; false trips per nominal cycle: "
        + ", ".join(f"{r.estimators} {int(r.false_trip)}" for r in nominal)
        + f"; {time.perf_counter() - t0:.0f} s"
    )
    with_speed, without = judge_cost_ms(), judge_cost_ms(no_speed=True)
    print(
        f"default monitor, per joint state (decode + estimators + person guard + speed check): {with_speed:.3f} ms; "
        f"without the speed check {without:.3f} ms (+{with_speed - without:.3f} ms)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
