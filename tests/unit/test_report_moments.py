"""The scene at recorded moments (services/report/moments.py): arm, head and hand as recorded; no GL needed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.config import load_config
from common.errors import ConfigError
from common.messages import JOINT_NAMES, HeadPose, JointState, SafetyStatus, SceneCommand
from services.report import moments
from services.report.load import Recording

NS = 1_000_000_000
CENTER = (0.72, 0.0, 0.9)
HAND = (0.5, 0.1, 0.6)


def recording(*, trip: bool = False) -> Recording:
    """1 s of joint states at 100 Hz (joint 0 = t), the head leaning 5 cm in at 0.5 s, the hand placed at 0.6 s."""
    rec = Recording(path=Path("synthetic.mcap"))
    for k in range(101):
        t_ns = k * NS // 100
        js = JointState(
            stamp_ns=t_ns,
            seq=k,
            name=JOINT_NAMES,
            position=(k / 100, 0.0, 0.0, 0.0, 0.0, 0.0),
            velocity=(0.0,) * 6,
            effort=(0.0,) * 6,
        )
        rec.messages["joint_states"].append(js)
        rec.log_ns["joint_states"].append(10 * NS + t_ns)  # wall log time, offset from sim time
        if k in (0, 50):
            offset = (0.0, 0.0, 0.0) if k == 0 else (-0.05, 0.0, 0.0)
            center = tuple(c + o for c, o in zip(CENTER, offset, strict=True))
            rec.messages["head"].append(HeadPose(stamp_ns=t_ns, center=center, offset=offset))
            rec.log_ns["head"].append(10 * NS + t_ns)
        if k == 60:
            rec.messages["scene_command"].append(SceneCommand(hand_center=HAND))
            rec.log_ns["scene_command"].append(10 * NS + t_ns + 1)
        if k % 10 == 0:
            state = "tripped" if trip and k >= 70 else "ok"
            ss = SafetyStatus(
                stamp_ns=t_ns,
                seq=k,
                state=state,
                estimator="tracking",
                force_n=0.0,
                filtered_n=0.0,
                threshold_n=25.0,
                phase="contact",
                gain=0.5,
                reason="",
            )
            rec.messages["safety_status"].append(ss)
            rec.log_ns["safety_status"].append(10 * NS + t_ns)
    return rec


def test_head_and_hand_where_the_recording_has_them() -> None:
    """Before the lean-in the head is at rest and the hand parked; after, the head 5 cm in and the hand placed."""
    scene = moments.RecordedScene(recording())
    t, early = scene.at(0.2)
    assert t == pytest.approx(0.2) and early.q[0] == pytest.approx(0.2)
    assert np.allclose(early.head_offset, 0.0) and early.hand is None  # type: ignore[arg-type]
    t, late = scene.at(0.7)
    assert np.allclose(late.head_offset, (-0.05, 0.0, 0.0)) and np.allclose(late.hand, HAND)  # type: ignore[arg-type]


def test_outside_the_recording_is_refused() -> None:
    """A time outside the joint states' span is a ConfigError naming the span."""
    with pytest.raises(ConfigError, match="span 0.00–1.00 s"):
        moments.RecordedScene(recording()).at(5.0)


def test_no_trip_no_images_and_a_failed_render_is_a_note(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a trip nothing is drawn; when drawing fails, the report gets a note instead of an exception."""
    cfg = load_config()
    assert moments.render_trips(recording(), cfg, tmp_path) == ([], [])

    class Broken:
        def __init__(self, *_a: object, **_k: object) -> None:
            raise RuntimeError("no OpenGL context")

    import common.render as render

    monkeypatch.setattr(render, "SceneRenderer", Broken)
    paths, notes = moments.render_trips(recording(trip=True), cfg, tmp_path)
    assert paths == [] and len(notes) == 1
    assert notes[0].startswith("trip moments not drawn: rendering failed (RuntimeError: no OpenGL context)")
