"""The dashboard PNG: the paper's four panels (Figs. 2–6) plus true vs estimated force.

Time on one shared axis (sim seconds), waypoint segments shaded by phase and
labelled, safety trips marked. Drawn with matplotlib's Agg backend (no display).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common.body import PAPER_FORCE_LIMIT_N  # noqa: E402
from common.messages import JOINT_NAMES, Contacts, HeadPose, Message, PlannerStatus, SafetyStatus  # noqa: E402
from services.report.metrics import Segment, jerk_10hz, joint_arrays, trip_times  # noqa: E402

WIDTH_PX, HEIGHT_PX, DPI = 1600, 2300, 100
PHASE_COLOURS = {"transport": "#dde8f7", "approach": "#fdebd0", "contact": "#f9d5d3", "retract": "#e3f4e1"}


def _shade(ax: plt.Axes, segments: list[Segment], label: bool) -> None:
    for s in segments:
        ax.axvspan(s.t0, max(s.t1, s.t0 + 1e-3), color=PHASE_COLOURS.get(s.phase, "#eeeeee"), alpha=0.8, lw=0)
        if label:
            ax.text(
                (s.t0 + s.t1) / 2,
                1.01,
                s.waypoint or s.phase,
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=8,
                rotation=20,
            )


def _plot_joints(
    ax: plt.Axes,
    t: np.ndarray,
    values: np.ndarray,
    ylabel: str,
    *,
    lw: float = 1.2,
    legend: bool = False,
    missing: str = "no robot/joint_states in this recording",
) -> None:
    """One line per joint (values (n, 6) over t); the ``missing`` note instead when there is no data."""
    if len(t):
        for j, name in enumerate(JOINT_NAMES):
            ax.plot(t, values[:, j], label=name, lw=lw)
        if legend:
            ax.legend(loc="upper right", fontsize=8, ncol=3)
    else:
        ax.text(0.5, 0.5, missing, transform=ax.transAxes, ha="center", color="grey")
    ax.set_ylabel(ylabel)


def _plot_mouth(ax: plt.Axes, planner_status: list[Message], head: list[Message]) -> None:
    """The true mouth (sim/truth/head) and where the planner took the spoon (planner/status mouth_target), y and z,
    with the planner's waits shaded (issue 13)."""
    hs = [m for m in head if isinstance(m, HeadPose) and m.mouth is not None]
    ps = [m for m in planner_status if isinstance(m, PlannerStatus)]
    targets = [m for m in ps if m.mouth_target is not None]
    if not hs and not targets:
        ax.text(0.5, 0.5, "no mouth data in this recording", transform=ax.transAxes, ha="center", color="grey")
        ax.set_ylabel("mouth [cm]")
        return
    if hs:
        th = np.array([m.stamp_ns for m in hs]) * 1e-9
        mouth = np.array([m.mouth for m in hs]) * 100
        ax.plot(th, mouth[:, 1], color="tab:blue", lw=1.2, label="true mouth y")
        ax.plot(th, mouth[:, 2], color="tab:orange", lw=1.2, label="true mouth z")
    if targets:
        tt = np.array([m.stamp_ns for m in targets]) * 1e-9
        tgt = np.array([m.mouth_target for m in targets]) * 100
        ax.plot(tt, tgt[:, 1], color="tab:blue", lw=1.0, ls="--", label="spoon target y (planner)")
        ax.plot(tt, tgt[:, 2], color="tab:orange", lw=1.0, ls="--", label="spoon target z (planner)")
    waiting = [m.stamp_ns * 1e-9 for m in ps if m.waiting]
    for t0 in waiting:
        ax.axvspan(t0, t0 + 0.1, color="gold", alpha=0.25, lw=0)
    if waiting:
        ax.plot([], [], color="gold", alpha=0.5, lw=6, label="planner waiting")
    ax.legend(loc="upper right", fontsize=8, ncol=3)
    ax.set_ylabel("mouth [cm]")


def draw(
    path: Path,
    *,
    joint_states: list[Message],
    contacts: list[Message],
    safety_status: list[Message],
    segments: list[Segment],
    title: str,
    planner_status: list[Message] | None = None,
    head: list[Message] | None = None,
) -> Path:
    """Write the dashboard to ``path`` (PNG, WIDTH_PX × HEIGHT_PX)."""
    t, q, v = joint_arrays(joint_states)
    tj, jerk = jerk_10hz(t, v)
    ss = [m for m in safety_status if isinstance(m, SafetyStatus)]
    cs = [m for m in contacts if isinstance(m, Contacts)]
    fig, axes = plt.subplots(6, 1, figsize=(WIDTH_PX / DPI, HEIGHT_PX / DPI), dpi=DPI, sharex=True)
    fig.suptitle(title, fontsize=14)
    for i, ax in enumerate(axes):
        _shade(ax, segments, label=i == 0)
        ax.grid(True, alpha=0.3)

    _plot_joints(axes[0], t, q, "joint position [rad]", legend=True)
    _plot_joints(axes[1], t, v, "joint velocity [rad/s]")

    ax = axes[2]
    if ss:
        ts = np.array([m.stamp_ns for m in ss]) * 1e-9
        for name in sorted({m.estimator for m in ss}):
            sel = [i for i, m in enumerate(ss) if m.estimator == name]
            ax.plot(ts[sel], [ss[i].filtered_n for i in sel], lw=1.2, label=f"estimated ({name or 'safety'})")
        for tt in trip_times(ss):
            for a in axes:
                a.axvline(tt, color="red", lw=1.5, ls="-")
        ax.legend(loc="upper right", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no safety/status in this recording", transform=ax.transAxes, ha="center", color="grey")
    ax.axhline(PAPER_FORCE_LIMIT_N, color="red", ls="--", lw=1)
    ax.set_ylabel("estimated force [N]")

    too_few = (
        "too few joint states for the jerk (0.4 s at least)" if len(t) else "no robot/joint_states in this recording"
    )
    _plot_joints(axes[3], tj, jerk, "jerk, 10 Hz [rad/s³]", lw=1.0, missing=too_few)

    ax = axes[4]
    if cs:
        tc = np.array([m.stamp_ns for m in cs]) * 1e-9
        ax.plot(tc, [m.person_n for m in cs], color="black", lw=1.2, label="true, on the person")
        ax.plot(tc, [m.max_n for m in cs], color="grey", lw=0.8, ls=":", label="true, largest contact")
    if ss:
        ax.plot(np.array([m.stamp_ns for m in ss]) * 1e-9, [m.force_n for m in ss], lw=1.0, label="estimated (raw)")
    if not cs and not ss:
        ax.text(0.5, 0.5, "no contact data in this recording", transform=ax.transAxes, ha="center", color="grey")
    ax.axhline(PAPER_FORCE_LIMIT_N, color="red", ls="--", lw=1)
    ax.set_ylabel("force [N]")
    if cs or ss:
        ax.legend(loc="upper right", fontsize=8)
    _plot_mouth(axes[5], planner_status or [], head or [])
    axes[5].set_xlabel("sim time [s]")

    fig.tight_layout(rect=(0, 0, 1, 0.98))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
