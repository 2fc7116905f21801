"""`feeding report RUN.mcap`: the paper's dashboard and metrics table from any recording."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from common.config import load_config
from common.model import build_robot_model
from services.report.load import load_recording
from services.report.metrics import Report, compute

logger = logging.getLogger(__name__)


def metrics_markdown(rep: Report, source: Path) -> str:
    lines = [
        f"# Metrics: {source}",
        "",
        "| metric | value | paper (Table 2) | threshold | pass |",
        "|---|---|---|---|---|",
    ]
    for m in rep.metrics:
        if m.value is None:
            value = f"— ({m.note})" if m.note else "—"
        elif isinstance(m.value, int):
            value = f"{m.value} {m.unit}".strip()
        else:
            value = f"{m.value:.3f} {m.unit}".strip()
        if m.value is not None and m.note:
            value += f" ({m.note})"
        thr = "" if m.threshold is None else ("= 0" if m.threshold == 0 else f"< {m.threshold:g} {m.unit}".strip())
        ok = {True: "pass", False: "FAIL", None: ""}[m.passed]
        lines.append(f"| {m.name} | {value} | {m.paper} | {thr} | {ok} |")
    if rep.notes:
        lines += ["", "Notes:", *[f"- {n}" for n in rep.notes]]
    if rep.trip_images:
        lines += ["", "## Safety trips: the scene at each (overview, side)", ""]
        lines += [f"![{name}]({name})" for name in rep.trip_images]
    return "\n".join(lines) + "\n"


def write_report(
    mcap: Path, out_dir: Path | None = None, *, config: Path | None = None, render_trips: bool = False
) -> tuple[Path, Report]:
    """Write dashboard.png, metrics.json and metrics.md next to ``mcap`` (or in ``out_dir``).

    Whatever the recording lacks (keys, messages, its end) is a note in the report. A path that holds no
    recording at all (missing, 0 bytes, not MCAP) raises RecordingError before anything is written;
    an output that cannot be written raises OSError.

    With ``render_trips``, also the scene at each safety trip as trip_<t>.png (needs an OpenGL
    context: MUJOCO_GL=egl without a display), linked from metrics.md; a failure is a note.
    """
    from services.report.dashboard import draw

    rec = load_recording(mcap)
    out = out_dir or mcap.parent
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_config(config) if config else load_config()
    rep = compute(
        joint_states=rec.get("joint_states"),
        contacts=rec.get("contacts"),
        sim_status=rec.get("sim_status"),
        safety_status=rec.get("safety_status"),
        robot=build_robot_model(cfg),
        planner_status=rec.get("planner_status"),
        ik_status=rec.get("ik_status"),
    )
    rep.notes = rec.notes + rep.notes
    if render_trips:
        from services.report.moments import render_trips as draw_trips

        images, notes = draw_trips(rec, cfg, out)
        rep.trip_images = [p.name for p in images]
        rep.notes += notes
    draw(
        out / "dashboard.png",
        joint_states=rec.get("joint_states"),
        contacts=rec.get("contacts"),
        safety_status=rec.get("safety_status"),
        segments=rep.segments,
        planner_status=rec.get("planner_status"),
        head=rec.get("head"),
        title=f"Feeding run: {mcap.name}" + ("" if rec.finished else " (cut recording)"),
    )
    (out / "metrics.json").write_text(json.dumps({"source": str(mcap), **rep.to_json()}, indent=2) + "\n")
    (out / "metrics.md").write_text(metrics_markdown(rep, mcap))
    return out, rep
