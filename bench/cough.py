"""A cough at the lips: rigid hold, rigid retract, the force-limited holder + retract (in process).

    .venv/bin/python bench/cough.py

The spoon waits 2 cm before the lips (the lean_in scenario's start); the neck is commanded
forward by the distance at the speed (the head lags its 1 N/mm drive: actual peak speed
~0.8 x commanded). Sim imperfections on, the perception stand-in between the sim and the
monitor (30 Hz, 60 ms, 3 mm), the default monitor; ``hold`` is the same monitor with
``reaction = "hold"``. Prints the peak true force on the person and how far the spoon got.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: tests/ is not installed

from common.config import DEFAULT_CONFIG, load_config, with_rigid_spoon  # noqa: E402
from services.safety.config import load_safety_config  # noqa: E402
from tests.scenarios.definitions import SCENARIOS  # noqa: E402
from tests.scenarios.runner import run  # noqa: E402

COUGHS = ((0.03, 0.2), (0.05, 0.3), (0.05, 0.5), (0.10, 0.5))  # m, m/s (commanded)


def main() -> None:
    scfg = load_safety_config(DEFAULT_CONFIG)
    hold = dataclasses.replace(scfg, reaction="hold")
    setups = (
        ("rigid, hold", with_rigid_spoon(load_config()), hold),
        ("rigid, retract", with_rigid_spoon(load_config()), scfg),
        ("force-limited holder, retract", load_config(), scfg),
    )
    t0 = time.perf_counter()
    print("| cough (commanded) | spoon, reaction | peak true N | first trip | spoon moved mm |")
    print("|---|---|---:|---|---:|")
    for dist, speed in COUGHS:
        sc = dataclasses.replace(
            SCENARIOS["lean_in"], name="cough", head_lean=(-dist, 0.0, 0.0), head_speed=speed, duration=2.0
        )
        for label, cfg, s in setups:
            r = run(sc, cfg=cfg, scfg=s)
            cause = r.trip_reason.split(":", 1)[0] if r.tripped else "none"
            cough = f"{dist * 100:.0f} cm at {speed} m/s"
            print(f"| {cough} | {label} | {r.peak_true_n:.1f} | {cause} | {r.stopping_mm:.0f} |")
    print(f"\n{time.perf_counter() - t0:.0f} s wall")


if __name__ == "__main__":
    main()
