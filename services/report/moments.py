"""The scene at recorded moments: the arm, the head and the hand where a recording says they were.

``feeding render RUN.mcap --at T`` and the report's trip images both draw from
here. Pure (numpy); the drawing itself is common/render.py.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import numpy.typing as npt

from common.config import FeedingConfig
from common.errors import ConfigError
from common.messages import HeadPose, SafetyStatus, SceneCommand
from common.render import SceneState
from services.report.load import KNOWN, Recording
from services.report.metrics import joint_arrays, trip_times

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

TRIP_RENDERS = 4  # most trip moments a report draws
TRIP_CAMERAS = ("overview", "side")  # side by side in one image per trip
TRIP_SIZE = (640, 480)  # px per camera


class RecordedScene:
    """Scene states of a recording by sim time: nearest joint state, latest head pose and hand before it."""

    def __init__(self, rec: Recording) -> None:
        self.path = rec.path
        self.t, self.q, _ = joint_arrays(rec.get("joint_states"))
        self.notes = list(rec.problems)  # what a drawing of this recording lacks, for the user
        if not rec.get("head"):
            self.notes.append(f"no {KNOWN['head']} in the recording: the head is drawn at its rest")
        heads = sorted((m for m in rec.get("head") if isinstance(m, HeadPose)), key=lambda m: m.stamp_ns)
        self.head_t = np.array([m.stamp_ns * 1e-9 for m in heads])
        self.heads = heads
        # Scene commands carry no sim stamp: place them on sim time by the joint state logged nearest before them.
        pairs = sorted(
            zip(
                rec.log_ns.get("joint_states", []),
                (getattr(m, "stamp_ns", 0) for m in rec.get("joint_states")),
                strict=True,
            )
        )
        js_log = np.array([log for log, _ in pairs], dtype=np.int64)
        js_t = np.array([stamp * 1e-9 for _, stamp in pairs])
        self.hand_events: list[tuple[float, Array | None]] = []
        for msg, log in zip(rec.get("scene_command"), rec.log_ns.get("scene_command", []), strict=True):
            if not isinstance(msg, SceneCommand) or not len(js_log):
                continue
            i = max(int(np.searchsorted(js_log, log, side="right")) - 1, 0)
            if msg.park_hand:
                self.hand_events.append((float(js_t[i]), None))
            elif msg.hand_center is not None:
                self.hand_events.append((float(js_t[i]), np.array(msg.hand_center)))

    def span(self) -> tuple[float, float]:
        """First and last joint-state time, sim s; ConfigError when there are none."""
        if not len(self.t):
            why = "".join(f"; {n}" for n in self.notes if not n.startswith(f"no {KNOWN['head']}"))
            raise ConfigError(f"{self.path} holds no {KNOWN['joint_states']} to draw: nothing to render{why}")
        return float(self.t[0]), float(self.t[-1])

    def at(self, want: float, *, tolerance: float = 0.5) -> tuple[float, SceneState]:
        """(time of the joint state used, the scene state) nearest ``want`` sim s; ConfigError if none within
        ``tolerance`` s."""
        t0, t1 = self.span()
        i = int(np.argmin(np.abs(self.t - want)))
        if abs(self.t[i] - want) > tolerance:
            raise ConfigError(f"t = {want:g} s: the recording's joint states span {t0:.2f}–{t1:.2f} s of sim time")
        t = float(self.t[i])
        head_offset: Array | None = None
        hand: Array | None = None
        if self.heads:
            j = max(int(np.searchsorted(self.head_t, t, side="right")) - 1, 0)
            head = self.heads[j]
            head_offset = np.array(head.offset)
            hand = None if head.hand_center is None else np.array(head.hand_center)  # the tracker's view
        for when, where in self.hand_events:  # the hand as placed, tracked or not
            if when <= t:
                hand = where
        return t, SceneState(q=self.q[i].copy(), head_offset=head_offset, hand=hand)


def render_trips(rec: Recording, cfg: FeedingConfig, out_dir: Path) -> tuple[list[Path], list[str]]:
    """Draw the scene at each safety trip (the first TRIP_RENDERS) as ``trip_<t>.png`` in ``out_dir``.

    Returns the images written and notes; a failure to render is a note, never an exception.
    """
    times = trip_times([m for m in rec.get("safety_status") if isinstance(m, SafetyStatus)])
    if not times:
        return [], []
    notes: list[str] = []
    if len(times) > TRIP_RENDERS:
        notes.append(f"{len(times)} trips: drew the first {TRIP_RENDERS}")
    scene = RecordedScene(rec)
    frames: list[tuple[str, SceneState]] = []
    for want in times[:TRIP_RENDERS]:
        try:
            t, state = scene.at(want)
        except ConfigError as exc:
            notes.append(f"trip at {want:.2f} s not drawn: {exc}")
            continue
        frames.append((f"trip_{t:08.3f}.png", state))
    if not frames:
        return [], notes
    try:
        from common.render import SceneRenderer, write_png  # looked up at call time (tests replace it)

        paths = []
        w, h = TRIP_SIZE
        with SceneRenderer(cfg, width=w, height=h) as renderer:
            for name, state in frames:
                img = np.concatenate([renderer.image(state, cam) for cam in TRIP_CAMERAS], axis=1)
                path = out_dir / name
                write_png(path, img)
                paths.append(path)
    except Exception as exc:  # noqa: BLE001 - no GL, no EGL, a driver error: the report goes on without pictures
        logger.warning("could not render the trip moments: %s", exc)
        notes.append(
            f"trip moments not drawn: rendering failed ({type(exc).__name__}: {exc}); "
            "run with MUJOCO_GL=egl (or osmesa) where there is no display, or pass --no-render"
        )
        return [], notes
    return paths, notes
