"""The perception stand-in's core (services/perception/core.py): rate, latency, noise, dropouts, minimum range."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from common.config import DEFAULT_CONFIG
from common.errors import ConfigError, ValidationError
from common.messages import HeadPose, PersonPercept
from services.perception.config import PerceptionConfig, load_perception_config
from services.perception.core import Perception, quat_angle

CFG = load_perception_config(DEFAULT_CONFIG)
STEP_NS = 4_000_000  # the sim's truth every 4 ms (250 Hz)
CENTER = np.array([0.72, 0.0, 0.31])
MOUTH = np.array([0.57, 0.0, 0.26])


def _truth(k: int, *, flange_x: float = 0.35, hand: tuple[float, float, float] | None = None) -> HeadPose:
    """The truth at step k: a still head, the flange ``flange_x`` along x, the spoon pointing at the face (+x)."""
    return HeadPose(
        stamp_ns=k * STEP_NS,
        center=tuple(CENTER),
        offset=(0.0, 0.0, 0.0),
        hand_center=hand,
        mouth=tuple(MOUTH),
        facing=(-1.0, 0.0, 0.0),
        flange=(flange_x, 0.0, 0.26),
        tool_axis=(1.0, 0.0, 0.0),
    )


def _run(cfg: PerceptionConfig, seconds: float, **kw: object) -> list[tuple[int, PersonPercept]]:
    """(publication stamp ns, frame) for ``seconds`` of truth at 250 Hz."""
    p = Perception(cfg)
    out = []
    for k in range(round(seconds / (STEP_NS * 1e-9)) + 1):
        out += [(k * STEP_NS, f) for f in p.on_truth(_truth(k, **kw))]  # type: ignore[arg-type]
    return out


def test_default_config_is_what_rgbd_face_trackers_give() -> None:
    """The shipped [perception]: 30 Hz, 60 ms, 3 mm, 1 deg, a minimum range short of nominal feeding's 0.22 m."""
    assert CFG.rate_hz == 30.0 and CFG.latency_s == pytest.approx(0.060)
    assert CFG.position_noise == pytest.approx(0.003) and CFG.orientation_noise_deg == pytest.approx(1.0)
    assert 0.0 < CFG.dropout < 0.1 and CFG.min_range < 0.22


def test_bad_config_values_are_refused(tmp_path: Path) -> None:
    """A dropout of 1 or a negative latency is refused, naming the key."""
    src = DEFAULT_CONFIG.read_text()
    bad = tmp_path / "c.toml"
    bad.write_text(src.replace("dropout = 0.02 ", "dropout = 1.0 "))
    with pytest.raises(ConfigError, match="perception.dropout"):
        load_perception_config(bad)
    bad.write_text(src.replace("latency_s = 0.060 ", "latency_s = -0.1 "))
    with pytest.raises(ConfigError, match="latency_s"):
        load_perception_config(bad)


def test_frames_come_at_the_rate_each_a_latency_after_its_capture() -> None:
    """30 Hz of sim time; published at the first truth >= capture + 60 ms; stamped with the capture time."""
    cfg = dataclasses.replace(CFG, dropout=0.0)
    frames = _run(cfg, 10.0)
    assert len(frames) == pytest.approx(10.0 * 30, abs=3)
    stamps = np.array([f.stamp_ns for _, f in frames]) * 1e-9
    assert np.diff(stamps).mean() == pytest.approx(1 / 30, rel=1e-3)
    assert np.diff(stamps).max() < 1 / 30 + 0.004 + 1e-9  # on the sim's 4 ms steps
    delays = np.array([pub - f.stamp_ns for pub, f in frames]) * 1e-9
    assert delays.min() >= cfg.latency_s - 1e-9 and delays.max() < cfg.latency_s + 0.004
    assert [f.seq for _, f in frames] == list(range(len(frames)))


def test_noise_has_the_configured_spread_and_no_bias() -> None:
    """Positions: std 3 mm per axis, mean on the truth; orientation: ~1 deg per axis (angle ~ sqrt(3) deg)."""
    frames = [f for _, f in _run(CFG, 60.0, hand=(0.5, 0.1, 0.2))]
    heads = np.array([f.head_center for f in frames])
    mouths = np.array([f.mouth for f in frames])
    hands = np.array([f.hand_center for f in frames])
    for pts, truth in ((heads, CENTER), (mouths, MOUTH), (hands, np.array([0.5, 0.1, 0.2]))):
        assert np.allclose(pts.std(axis=0), CFG.position_noise, rtol=0.1)
        assert np.allclose(pts.mean(axis=0), truth, atol=0.0005)
    angles = np.degrees([quat_angle(np.array(f.head_quaternion), np.array([1.0, 0.0, 0.0, 0.0])) for f in frames])
    rms = math.sqrt(float(np.mean(np.square(angles))))
    assert rms == pytest.approx(math.sqrt(3) * CFG.orientation_noise_deg, rel=0.1)
    facing_err = np.degrees([math.acos(min(1.0, -f.facing[0])) for f in frames])  # type: ignore[index]
    assert 0.5 < float(np.median(facing_err)) < 3.0
    assert all(abs(np.linalg.norm(f.facing) - 1.0) < 1e-9 for f in frames)  # type: ignore[arg-type]


def test_dropouts_lose_the_configured_fraction_and_bursts_lose_runs() -> None:
    """2 % of frames lost independently; with bursts on, runs of burst_frames consecutive frames go missing."""
    cfg = dataclasses.replace(CFG, dropout=0.02)
    p = Perception(cfg)
    for k in range(round(120 / 0.004)):
        p.on_truth(_truth(k))
    assert p.counts.dropped / p.counts.captured == pytest.approx(0.02, abs=0.005)
    bursty = dataclasses.replace(CFG, dropout=0.0, burst_probability=0.01, burst_frames=10)
    seqs = [f.seq for _, f in _run(bursty, 60.0)]
    gaps = np.diff(seqs) - 1
    assert gaps.max() >= 10 and set(gaps[gaps > 0]) <= set(range(10, 100, 1))


def test_the_face_is_lost_when_the_camera_is_too_close() -> None:
    """Camera nearer the mouth than min_range: face_visible false, lost 'too_close', no head fields, hand still seen."""
    cfg = dataclasses.replace(CFG, dropout=0.0)
    near_x = MOUTH[0] - cfg.min_range + 0.01  # 1 cm inside the minimum range
    frames = [f for _, f in _run(cfg, 1.0, flange_x=near_x, hand=(0.5, 0.1, 0.2))]
    assert frames and all(not f.face_visible and f.lost == "too_close" for f in frames)
    assert all(f.head_center is None and f.mouth is None and f.hand_center is not None for f in frames)
    assert frames[0].camera_distance == pytest.approx(cfg.min_range - 0.01)
    nominal = [f for _, f in _run(cfg, 1.0, flange_x=0.35)]  # spoon tip 2 cm before the lips: camera 0.22 m away
    assert all(f.face_visible and 0.5 < f.confidence <= 1.0 for f in nominal)


def test_one_seed_gives_one_sequence_of_frames() -> None:
    """Same seed: identical frames; another seed: different noise."""
    a = [f for _, f in _run(CFG, 2.0)]
    b = [f for _, f in _run(CFG, 2.0)]
    c = [f for _, f in _run(dataclasses.replace(CFG, seed=1), 2.0)]
    assert a == b and a != c


def test_a_restarted_sim_restarts_the_camera() -> None:
    """Truth stamps going back by more than a second: pending frames are dropped and the schedule restarts."""
    p = Perception(dataclasses.replace(CFG, dropout=0.0))
    for k in range(1000):
        p.on_truth(_truth(k))
    assert p.pending
    out = p.on_truth(_truth(0))
    assert out == [] and len(p.pending) == 1  # only the new first frame
    assert p.pending[0][1].stamp_ns == 0


def test_a_frame_without_a_face_must_say_why() -> None:
    """PersonPercept: a visible face has every head field; a lost one has none and a reason."""
    with pytest.raises(ValidationError, match="lost"):
        PersonPercept(stamp_ns=0, seq=0, face_visible=False, confidence=0.0)
    with pytest.raises(ValidationError, match="head_center"):
        PersonPercept(stamp_ns=0, seq=0, face_visible=True, confidence=1.0)
    lost = PersonPercept(stamp_ns=0, seq=0, face_visible=False, lost="too_close", confidence=0.0)
    assert PersonPercept.decode(lost.encode()) == lost


def test_a_truth_with_a_non_unit_orientation_is_refused() -> None:
    """HeadPose: quaternion, facing and tool axis must be unit vectors (a zero one would give NaN frames)."""
    with pytest.raises(ValidationError, match="quaternion"):
        dataclasses.replace(_truth(0), quaternion=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValidationError, match="facing"):
        dataclasses.replace(_truth(0), facing=(0.0, 0.0, 0.0))


def test_the_lookahead_is_never_broken_and_runs_ahead_of_the_truth() -> None:
    """Lockstep lookahead: over 20 s of truth with gaps and dropouts, no frame is released before a promise made
    earlier (``quiet_until_ns``), and between frames the promise lies ahead of the truth (what it is for)."""
    p = Perception(dataclasses.replace(CFG, dropout=0.2))
    rng = np.random.default_rng(5)
    promised, ahead, truths, k = 0, 0, 0, 0
    while k < 5000:
        truths += 1
        k += 1 if rng.uniform() > 0.02 else int(rng.integers(2, 40))  # now and then a gap in the truth
        for frame in p.on_truth(_truth(k)):
            assert frame.released_ns >= promised, (frame.released_ns, promised)
        quiet = p.quiet_until_ns()
        assert quiet >= promised or quiet == 0
        promised = max(promised, quiet)
        ahead += quiet > k * STEP_NS
    assert ahead > 0.8 * truths, (ahead, truths)  # most truths: the next release still lies ahead
