"""The body-model speed limits per region at the feeding poses: the table of docs/safety.md.

Run:  .venv/bin/python bench/speed_limits.py

For the at_mouth and near_person poses (tests/scenarios/definitions.py) and every body part of the
configured person: the region (common/body.py: k, m_H and the ISO/TS 15066 limits), the
spoon tip's reflected mass m_R along its approach direction (the unit vector from the tip
to the part's nearest point; Pinocchio's operational-space inertia), v_pfl = F/sqrt(μk) at
[speed_limits] force_limit_n, the separation and v_allowed (with speed and separation), and
the smallest v_pfl over all probe points. Also the tip's m_R along the world axes, the
timing of the monitor's check per joint state.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.body import REGIONS  # noqa: E402
from common.config import load_config  # noqa: E402
from common.impact import impact_model, load_speed_limits  # noqa: E402
from common.model import build_robot_model  # noqa: E402
from tests.scenarios.definitions import AT_MOUTH, NEAR_PERSON  # noqa: E402

POSES = {
    "at_mouth": np.array(AT_MOUTH),  # tip (0.55, 0, 0.26)
    "near_person": np.array(NEAR_PERSON),  # tip (0.50, 0, 0.26)
}


def main() -> int:
    cfg = load_config()
    slc = load_speed_limits(cfg.source)
    robot = build_robot_model(cfg)
    model = impact_model(cfg, robot, slc)
    t_total = slc.tracker_latency_s + slc.reaction_s + slc.stop_time_s
    print(
        f"F_max {slc.force_limit_n:g} N; T_l {slc.tracker_latency_s:g} s, T_r {slc.reaction_s:g} s, "
        f"T_s {slc.stop_time_s:g} s (sum {t_total:g} s), C {slc.margin:g} m"
    )
    for name, q in POSES.items():
        axes = [model.reflected_mass(q, 0, u) for u in np.eye(3)]
        print(f"\n{name}: spoon tip m_R along +x {axes[0]:.2f} kg, y {axes[1]:.2f} kg, z {axes[2]:.2f} kg")
        ev = model.evaluate(q)
        print(
            "| part | region | k N/mm | m_H kg | tip m_R kg | tip v_pfl m/s | tip separation mm | tip v_allowed m/s "
            "| min v_pfl, any point | quasi-static N | transient N |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for j, part in enumerate(model.parts):
            region = REGIONS[str(ev.regions[0, j])]
            i = int(np.argmin(ev.v_pfl[:, j]))
            tr = "none permitted" if region.transient_n is None else f"{region.transient_n:g}"
            print(
                f"| {part} | {region.name} | {region.stiffness_n_per_mm:g} | {region.effective_mass:g} | "
                f"{ev.robot_mass[0, j]:.2f} | {ev.v_pfl[0, j]:.3f} | {ev.separation[0, j] * 1000:.0f} | "
                f"{ev.allowed[0, j]:.3f} | {ev.v_pfl[i, j]:.3f} ({model.probes[i].name}) | "
                f"{region.quasi_static_n:g} | {tr} |"
            )
    q = POSES["at_mouth"]
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        ev = model.evaluate(q)
        ev.approach(np.zeros(6))
    print(f"\nevaluate + one approach: {(time.perf_counter() - t0) / n * 1000:.3f} ms per configuration")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
