"""The side-by-side replication table (`feeding replicate`): the paper's Table 2 beside our runs. Pure.

Input is each run's metrics as written to metrics.json (a dict per metric key
with value, unit, threshold, passed, note), so the table can be rebuilt from
files as well as from a live run. The published values come from
services/report/paper.py only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from services.report.paper import PAPER, TABLE2_ORDER

EXTRA_ROWS: tuple[str, ...] = (
    "peak_jerk",
    "lin_line_deviation_mm",
    "peak_true_person_force",
    "ik_calls",
    "ik_failures",
)
"""Our metrics shown below Table 2's rows: figures the paper gives outside the table, or none."""

EMERGENCY_STOP_NOTE = "a scenario, not a nominal run: bench/safety.py, tests/integration/test_safety_scenarios.py"


@dataclass
class Cell:
    text: str  # the value as shown
    value: float | int | None  # the number, None when missing
    passed: bool | None  # against the paper's threshold; None without one


@dataclass
class Row:
    key: str
    name: str  # the paper's wording where it has one, else ours
    paper: str  # the published value ('' if none)
    threshold: float | None
    unit: str
    cells: dict[str, Cell] = field(default_factory=dict)  # run label -> its cell
    in_table2: bool = True


def _fmt(value: float | int | None, unit: str) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int):
        return f"{value} {unit}".strip()
    return f"{value:.3f} {unit}".strip()


def _passed(value: float | int | None, threshold: float | None) -> bool | None:
    if value is None or threshold is None:
        return None
    return value == 0 if threshold == 0 else value < threshold


def side_by_side(runs: dict[str, dict[str, dict[str, Any]]]) -> list[Row]:
    """Rows of Table 2 (then EXTRA_ROWS) with one cell per run label, in the order of ``runs``.

    ``runs`` maps a run label to its metrics by key (metrics.json's entries). Pass/fail is
    judged here against the paper's threshold, the same for every run; a metric a run lacks is
    a "—" cell with its note.
    """
    rows: list[Row] = []
    for key in (*TABLE2_ORDER, *EXTRA_ROWS):
        paper = PAPER.get(key)
        first = next((m[key] for m in runs.values() if key in m), {})
        threshold = paper.threshold if paper else first.get("threshold")
        row = Row(
            key=key,
            name=paper.name if paper else first.get("name", key),
            paper=paper.value if paper else "",
            threshold=threshold,
            unit=first.get("unit", ""),
            in_table2=key in TABLE2_ORDER,
        )
        for label, metrics in runs.items():
            if key == "emergency_stop":
                trips = metrics.get("safety_violations", {}).get("value")
                text = f"not exercised ({EMERGENCY_STOP_NOTE})" if not trips else f"tripped {trips}× (see the report)"
                row.cells[label] = Cell(text, None, None)
                continue
            m = metrics.get(key)
            if m is None:
                row.cells[label] = Cell("— (not in this run's report)", None, None)
                continue
            value = m.get("value")
            text = _fmt(value, row.unit)
            if value is None and m.get("note"):
                text += f" ({m['note']})"
            row.cells[label] = Cell(text, value, _passed(value, threshold))
        rows.append(row)
    return rows


def _threshold_text(row: Row) -> str:
    if row.threshold is None:
        return ""
    return "= 0" if row.threshold == 0 else f"< {row.threshold:g} {row.unit}".strip()


def table_markdown(rows: list[Row], labels: dict[str, str], *, outcome: dict[str, str] | None = None) -> str:
    """A markdown table: metric, the paper's value, threshold, then value and pass/fail per run.

    ``labels`` maps each run label to its column heading; ``outcome`` (optional) maps it to
    why its cycle did not finish ('' if it did), shown as a first row; the figures of an
    unfinished cycle cover only part of it, so they are shown but not judged.
    """
    head = ["metric", "paper (published)", "threshold"]
    for heading in labels.values():
        head += [heading, "pass"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    if outcome is not None:
        cells = ["Feeding cycle", "completed", ""]
        for label in labels:
            why = outcome.get(label, "")
            cells += ["completed", ""] if not why else [f"NOT completed: {why}", "FAIL"]
        lines.append("| " + " | ".join(cells) + " |")
    extra_started = False
    for row in rows:
        if not row.in_table2 and not extra_started:
            extra_started = True
            lines.append("| *also measured (not in Table 2)* |" + " |" * (len(head) - 1))
        cells = [row.name, row.paper, _threshold_text(row)]
        for label in labels:
            c = row.cells.get(label, Cell("—", None, None))
            unfinished = bool(outcome and outcome.get(label))  # part of a cycle: not judged against the paper
            verdict = "" if c.passed is None else ("not judged" if unfinished else ("pass" if c.passed else "FAIL"))
            cells += [c.text, verdict]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table_json(rows: list[Row]) -> list[dict[str, Any]]:
    """The rows as plain JSON-ready dicts."""
    return [asdict(r) for r in rows]
