"""The paper's published results (Table 2 and §3), in one place: the report and `feeding replicate` read them here."""

from __future__ import annotations

from dataclasses import dataclass

from common.body import PAPER_FORCE_LIMIT_N


@dataclass(frozen=True, slots=True)
class PaperRow:
    """One published result of the paper, keyed in :data:`PAPER` by our metric key."""

    name: str  # the paper's own wording of the metric
    value: str  # the published value, as printed
    threshold: float | None  # the paper's threshold/target: pass if below it (or == 0 for counts); None: none given
    source: str  # where in the paper


PAPER: dict[str, PaperRow] = {
    "total_time_s": PaperRow("Total Execution Time", "82.51 s", 120.0, "Table 2, §3.2.1"),
    "peak_joint_velocity": PaperRow("Peak Joint Velocity", "0.148 rad/s", 0.5, "Table 2, §3.2.2"),
    "peak_estimated_force": PaperRow("Peak Interaction Force", "19.12 N", PAPER_FORCE_LIMIT_N, "Table 2, §3.2.3"),
    "mean_estimated_force": PaperRow("Average Tracking Force", "5.72 N", 10.0, "Table 2, §3.2.3"),
    "safety_violations": PaperRow("Safety Violations (nominal)", "0", 0.0, "Table 2"),
    "feeding_orientation_deviation": PaperRow("Orientation Deviation (feeding phase)", "< 2°", 5.0, "Table 2, §3.4"),
    "peak_jerk": PaperRow("Jerk magnitude", "about 0.015 rad/s³", None, "§3.2.4, Fig. 6"),
    "emergency_stop": PaperRow("Emergency Stop Response", "Functional", None, "Table 2, §3.3 (45.91 N trip)"),
}
"""Published values by metric key. ``emergency_stop`` is a scenario result (§3.3), not a figure of a nominal run."""

TABLE2_ORDER: tuple[str, ...] = (
    "total_time_s",
    "peak_joint_velocity",
    "peak_estimated_force",
    "mean_estimated_force",
    "safety_violations",
    "feeding_orientation_deviation",
    "emergency_stop",
)
"""Table 2's rows in the paper's order (as metric keys)."""


def paper_value(key: str) -> str:
    """The published value of metric ``key``, or '' when the paper gives none."""
    row = PAPER.get(key)
    return row.value if row else ""


def paper_threshold(key: str) -> float | None:
    """The paper's threshold for metric ``key``, or None."""
    row = PAPER.get(key)
    return row.threshold if row else None
