"""Run scenarios for several monitor configurations and format the results as a markdown table."""

from __future__ import annotations

import math
from collections.abc import Iterable

from tests.scenarios.definitions import SCENARIOS
from tests.scenarios.runner import Result, run

MONITORS: dict[str, tuple[str, ...] | None] = {
    "paper": ("paper",),
    "default": None,  # [safety].estimators of the config
    "tracking": ("tracking",),
    "momentum": ("momentum",),
}


def run_all(monitors: Iterable[str], names: Iterable[str], *, imperfect: bool = True) -> list[tuple[str, Result]]:
    out = []
    for name in names:
        for mon in monitors:
            out.append((mon, run(SCENARIOS[name], estimators=MONITORS[mon], imperfect=imperfect)))
    return out


def _f(x: float, fmt: str) -> str:
    return "–" if math.isnan(x) else format(x, fmt)


def markdown(rows: list[tuple[str, Result]]) -> str:
    head = (
        "| scenario | monitor | contact | detected | latency ms | peak true N | true N at hold | stopping mm | "
        "false trips |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for mon, r in rows:
        if r.expect_contact:
            detected = "yes" if r.detected and r.latency_ms >= 0 else "no"
        else:
            detected = "tripped" if r.tripped else "no trip"
        false = 1 if r.false_trip else 0
        lines.append(
            f"| {r.scenario} | {mon} ({r.estimators}) | {'yes' if not math.isnan(r.contact_t) else 'no'} | "
            f"{detected} | {_f(r.latency_ms, '.0f')} | {r.peak_true_n:.1f} | "
            f"{r.true_at_trip_n:.1f} | {_f(r.stopping_mm, '.1f')} | {false} |"
        )
    return "\n".join(lines)
