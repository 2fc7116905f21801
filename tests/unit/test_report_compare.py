"""The side-by-side replication table (services/report/compare.py) from two runs' metrics."""

from __future__ import annotations

from typing import Any

from services.report.compare import side_by_side, table_json, table_markdown
from services.report.paper import PAPER, TABLE2_ORDER


def _m(key: str, value: float | int | None, unit: str = "", note: str = "") -> dict[str, Any]:
    return {"key": key, "name": key, "unit": unit, "value": value, "threshold": None, "note": note}


PAPER_RUN = {
    "total_time_s": _m("total_time_s", 70.0, "s"),
    "peak_joint_velocity": _m("peak_joint_velocity", 0.12, "rad/s"),
    "peak_estimated_force": _m("peak_estimated_force", 31.0, "N"),
    "mean_estimated_force": _m("mean_estimated_force", 6.0, "N"),
    "safety_violations": _m("safety_violations", 1),
    "feeding_orientation_deviation": _m("feeding_orientation_deviation", 0.5, "deg"),
    "ik_calls": _m("ik_calls", 9),
}
OURS = {
    "total_time_s": _m("total_time_s", 30.0, "s"),
    "peak_joint_velocity": _m("peak_joint_velocity", 0.4, "rad/s"),
    "peak_estimated_force": _m("peak_estimated_force", None, "N", "no safety/status in the recording"),
    "safety_violations": _m("safety_violations", 0),
    "ik_calls": _m("ik_calls", 12),
}


def test_rows_follow_table2_with_the_papers_values_and_thresholds() -> None:
    """Table 2's rows come first in the paper's order, with its published value and threshold from PAPER."""
    rows = side_by_side({"paper": PAPER_RUN, "ours": OURS})
    assert [r.key for r in rows[: len(TABLE2_ORDER)]] == list(TABLE2_ORDER)
    force = next(r for r in rows if r.key == "peak_estimated_force")
    assert force.paper == PAPER["peak_estimated_force"].value == "19.12 N" and force.threshold == 25.0
    assert force.name == "Peak Interaction Force"


def test_pass_fail_against_the_papers_threshold_per_run() -> None:
    """31 N fails < 25 N, a missing value is a dash with its note and no verdict, 1 trip fails = 0."""
    rows = {r.key: r for r in side_by_side({"paper": PAPER_RUN, "ours": OURS})}
    assert rows["peak_estimated_force"].cells["paper"].passed is False
    assert rows["peak_estimated_force"].cells["ours"].text == "— (no safety/status in the recording)"
    assert rows["peak_estimated_force"].cells["ours"].passed is None
    assert rows["safety_violations"].cells["paper"].passed is False and rows["safety_violations"].cells["ours"].passed
    assert rows["total_time_s"].cells["ours"].text == "30.000 s" and rows["total_time_s"].cells["ours"].passed
    assert rows["mean_estimated_force"].cells["ours"].text == "— (not in this run's report)"
    assert rows["emergency_stop"].cells["paper"].text == "tripped 1× (see the report)"
    assert rows["emergency_stop"].cells["ours"].text.startswith("not exercised")
    assert rows["ik_calls"].cells["ours"].text == "12" and rows["ik_calls"].in_table2 is False


def test_markdown_and_json() -> None:
    """The markdown has a header per run and one line per row; the JSON holds every cell."""
    rows = side_by_side({"paper": PAPER_RUN, "ours": OURS})
    md = table_markdown(rows, {"paper": "paper config", "ours": "default"})
    lines = md.splitlines()
    assert lines[0] == "| metric | paper (published) | threshold | paper config | pass | default | pass |"
    assert (
        "| Peak Interaction Force | 19.12 N | < 25 N | 31.000 N | FAIL | — (no safety/status in the recording) |  |"
        in md
    )
    assert "| Safety Violations (nominal) | 0 | = 0 | 1 | FAIL | 0 | pass |" in md
    assert len(lines) == 2 + len(rows) + 1  # header, rule, rows, the "also measured" divider
    data = table_json(rows)
    assert data[0]["key"] == "total_time_s" and data[0]["cells"]["paper"]["value"] == 70.0


def test_an_unfinished_cycle_is_said_first() -> None:
    """With outcomes, a first row says which run's cycle did not complete, and why; its figures are not judged."""
    rows = side_by_side({"paper": PAPER_RUN, "ours": OURS})
    md = table_markdown(rows, {"paper": "p", "ours": "o"}, outcome={"paper": "", "ours": "safety: fault"})
    lines = md.splitlines()
    assert lines[2] == "| Feeding cycle | completed |  | completed |  | NOT completed: safety: fault | FAIL |"
    assert "| Total Execution Time | 82.51 s | < 120 s | 70.000 s | pass | 30.000 s | not judged |" in lines
