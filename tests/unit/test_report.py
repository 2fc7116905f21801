"""`feeding report` on synthetic recordings with known values, and on a cut one."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from common.keys import Keys
from common.messages import JOINT_NAMES, Contacts, IkStatus, JointState, SafetyStatus, SimStatus
from common.recording.core import McapRecorder, RecordingError
from services.report import write_report
from services.report.dashboard import HEIGHT_PX, WIDTH_PX

KEYS = Keys()
MOUTH = np.array([-3.7073, -1.8555, 2.4236, -0.568, -5.2781, 1.5708])  # [demo] at_mouth: spoon level
NS = 1_000_000_000


def synthetic(path: Path, *, cut: bool = False, ik: bool = False) -> None:
    """4 s at 250 Hz: still, joint 0 at 0.1 rad/s for 2 s (feeding phase), still; known forces."""
    with open(path, "wb") as f:
        rec = McapRecorder(f, name="test", chunk_size=4096)
        q = MOUTH.copy()
        q[5] += 0.5  # spoon rolled 0.5 rad about its axis outside the feeding segment
        for k in range(1000):
            t_ns = k * 4_000_000
            moving = 1 * NS <= t_ns < 3 * NS
            v = np.zeros(6)
            if moving:
                v[0] = 0.1
                q[0] += 0.1 * 0.004
            qq = q.copy()
            if moving:
                qq[5] = MOUTH[5] + 0.1  # 0.1 rad roll inside the feeding segment
            js = JointState(
                stamp_ns=t_ns, seq=k, name=JOINT_NAMES, position=tuple(qq), velocity=tuple(v), effort=(0.0,) * 6
            )
            rec.write(KEYS.joint_states, js.encode(), t_ns)
            person = 7.5 if k == 600 else 0.0
            c = Contacts(
                stamp_ns=t_ns,
                seq=k,
                person_n=person,
                head_n=person,
                torso_n=0.0,
                arms_n=0.0,
                table_n=0.0,
                other_n=0.0,
                max_n=person,
                max_robot_body="spoon" if person else "",
                max_scene_body="head" if person else "",
                count=1 if person else 0,
            )
            rec.write(KEYS.truth_contacts, c.encode(), t_ns)
            if k % 25 == 0:
                state = "executing" if moving else "idle"
                st = SimStatus(
                    stamp_ns=t_ns,
                    real_time_factor=1.0,
                    speed=1.0,
                    state=state,
                    trajectory_id="seg",
                    phase="contact" if moving else "none",
                    waypoint="at_mouth",
                    progress=0.0,
                    reason="",
                )
                rec.write(KEYS.sim_status, st.encode(), t_ns)
                i = k // 25  # 40 statuses: filtered 0..39 % 4 -> peak 3, mean 1.5; trip at i = 30 only
                ss = SafetyStatus(
                    stamp_ns=t_ns,
                    seq=i,
                    state="tripped" if i in (30, 31) else "ok",
                    estimator="tracking",
                    force_n=float(i % 4),
                    filtered_n=float(i % 4),
                    threshold_n=25.0,
                    phase="contact",
                    gain=0.5,
                    reason="",
                    estimator_names=("tracking", "momentum"),
                    estimator_filtered_n=(float(i % 4), 0.5 * (i % 4)),
                )
                rec.write(KEYS.safety_status, ss.encode(), t_ns)
            if ik and k % 250 == 0:  # the IK service's counters, growing: the last one counts
                n = k // 250
                st_ik = IkStatus(
                    stamp_ns=t_ns,
                    seq=n,
                    calls=5 * n,
                    successes=4 * n,
                    failures=n,
                    rejected=1 if n else 0,
                    poses=50 * n,
                    fk_calls=0,
                    mean_solve_ms=1.5,
                    max_solve_ms=4.0,
                    last_error="unreachable: the target is 2.0 m away" if n else "",
                )
                rec.write(KEYS.ik_status, st_ik.encode(), t_ns)
        if not cut:
            rec.finish()


def metrics_of(out: Path) -> dict[str, dict]:
    data = json.loads((out / "metrics.json").read_text())
    return {m["key"]: m for m in data["metrics"]}


def test_known_values_are_computed_exactly(tmp_path: Path) -> None:
    """Peak velocity, motion time, forces, trips and true contact come out as constructed."""
    path = tmp_path / "run.mcap"
    synthetic(path)
    out, _ = write_report(path)
    m = metrics_of(out)
    assert m["peak_joint_velocity"]["value"] == pytest.approx(0.1)
    assert m["total_time_s"]["value"] == pytest.approx(2.0 - 0.004)
    assert m["peak_estimated_force"]["value"] == pytest.approx(3.0)
    assert m["mean_estimated_force"]["value"] == pytest.approx(1.5)
    # per estimator, from each heartbeat's estimator_names / estimator_filtered_n
    assert m["peak_force_tracking"]["value"] == pytest.approx(3.0) and m["mean_force_tracking"]["value"] == 1.5
    assert m["peak_force_momentum"]["value"] == pytest.approx(1.5) and m["mean_force_momentum"]["value"] == 0.75
    assert m["safety_violations"]["value"] == 1 and m["safety_violations"]["passed"] is False
    assert m["peak_true_person_force"]["value"] == pytest.approx(7.5) and m["peak_true_person_force"]["passed"]
    # only the feeding-segment samples count: 0.1 rad of roll about the spoon axis, not the 0.5 outside
    assert m["feeding_orientation_deviation"]["value"] == pytest.approx(np.degrees(0.1), abs=0.1)
    md = (out / "metrics.md").read_text()
    assert "| Peak joint velocity | 0.100 rad/s | 0.148 rad/s | < 0.5 rad/s | pass |" in md


def test_dashboard_is_a_png_of_the_expected_size(tmp_path: Path) -> None:
    """dashboard.png has the PNG signature and the dashboard's width and height."""
    path = tmp_path / "run.mcap"
    synthetic(path)
    out, _ = write_report(path)
    head = (out / "dashboard.png").read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    assert struct.unpack(">II", head[16:24]) == (WIDTH_PX, HEIGHT_PX)


def test_cut_recording_still_gives_a_report(tmp_path: Path) -> None:
    """A recording never finished (as a SIGKILL leaves it) gives a report with a note, not a crash."""
    path = tmp_path / "run.mcap"
    synthetic(path, cut=True)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # and cut mid-chunk
    out, rep = write_report(path)
    assert any("not finished" in n for n in rep.notes)
    assert (out / "dashboard.png").stat().st_size > 0
    assert metrics_of(out)["peak_joint_velocity"]["value"] == pytest.approx(0.1)


def test_missing_channels_are_notes_and_a_missing_file_is_refused(tmp_path: Path) -> None:
    """A recording with only joint states notes what is missing; a missing file is refused, nothing written."""
    path = tmp_path / "only_js.mcap"
    with open(path, "wb") as f:
        rec = McapRecorder(f, name="test")
        for k in range(10):
            js = JointState(
                stamp_ns=k * 4_000_000,
                seq=k,
                name=JOINT_NAMES,
                position=tuple(MOUTH),
                velocity=(0.0,) * 6,
                effort=(0.0,) * 6,
            )
            rec.write(KEYS.joint_states, js.encode(), k)
        rec.finish()
    out, rep = write_report(path)
    m = metrics_of(out)
    assert m["peak_estimated_force"]["value"] is None and "no safety/status" in m["peak_estimated_force"]["note"]
    assert any("no sim/truth/contacts" in n for n in rep.notes)
    with pytest.raises(RecordingError, match="nope.mcap: no such file"):
        write_report(tmp_path / "nope.mcap", tmp_path / "nope")
    assert not (tmp_path / "nope").exists()


def test_line_deviation_and_lin_stretches() -> None:
    """A 2 mm bump off a straight 10 cm line reads 2 mm; LIN stretches come from planner/status runs."""
    from common.messages import PlannerStatus
    from services.report.metrics import lin_stretches, line_deviation_m

    x = np.linspace(0.0, 0.1, 11)
    pos = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    pos[5, 1] = 0.002
    assert line_deviation_m(pos) == pytest.approx(0.002)

    def st(t: float, index: int, mode: str, state: str = "running") -> PlannerStatus:
        return PlannerStatus(
            stamp_ns=int(t * NS),
            state=state,
            strategy="hybrid",
            cycle=1,
            cycles=1,
            index=index,
            waypoint=f"w{index}",
            phase="approach",
            mode=mode,
            progress=0.0,
            reached=index,
            reached_position_error=0.0,
            reached_orientation_error=0.0,
            reason="",
        )

    statuses = [st(0, 0, "ptp"), st(1, 1, "lin"), st(2, 1, "lin"), st(3, 2, "lin"), st(4, 2, "lin", "done")]
    assert lin_stretches(statuses) == [("w1", 1.0, 3.0), ("w2", 3.0, 4.0)]


def test_ik_calls_and_failures_from_the_last_ik_status(tmp_path: Path) -> None:
    """IK calls and failures are the last recorded ik/status counters (15 and 3), with the details in the note."""
    path = tmp_path / "run.mcap"
    synthetic(path, ik=True)
    out, _ = write_report(path)
    m = metrics_of(out)
    assert m["ik_calls"]["value"] == 15 and m["ik_failures"]["value"] == 3
    assert m["ik_calls"]["note"] == "150 poses, solve mean 1.50 ms, max 4.00 ms"
    assert m["ik_failures"]["note"] == "1 rejected; last: unreachable: the target is 2.0 m away"
    md = (out / "metrics.md").read_text()
    assert "| IK calls | 15 (150 poses, solve mean 1.50 ms, max 4.00 ms) |" in md


def test_no_ik_status_is_a_note(tmp_path: Path) -> None:
    """A recording without ik/status gives no IK figures, and says why."""
    path = tmp_path / "run.mcap"
    synthetic(path)
    out, _ = write_report(path)
    m = metrics_of(out)
    assert m["ik_calls"]["value"] is None and m["ik_calls"]["note"].startswith("no ik/status in the recording")
    assert (
        "| IK failures (no solution or rejected) | — (no ik/status in the recording" in (out / "metrics.md").read_text()
    )


def test_trip_finder_takes_no_statuses_and_rising_edges_only() -> None:
    """No safety statuses give no trips (it raised ValueError); a latched trip counts once, a first one counts."""
    from services.report.metrics import trip_times

    def ss(t_s: float, state: str) -> SafetyStatus:
        return SafetyStatus(
            stamp_ns=int(t_s * NS),
            seq=0,
            state=state,
            estimator="tracking",
            force_n=0.0,
            filtered_n=0.0,
            threshold_n=25.0,
            phase="none",
            gain=1.0,
            reason="",
        )

    assert trip_times([]) == []
    assert trip_times([ss(1, "tripped"), ss(2, "tripped"), ss(3, "ok"), ss(4, "tripped")]) == [1.0, 4.0]


def test_joint_states_without_safety_status_give_a_report_with_trip_drawing_on(tmp_path: Path) -> None:
    """`feeding report` (trip moments drawn) on joint states without safety/status writes its report."""
    path = tmp_path / "run.mcap"
    with open(path, "wb") as f:
        rec = McapRecorder(f, name="test")
        for k in range(10):
            js = JointState(
                stamp_ns=k * 4_000_000,
                seq=k,
                name=JOINT_NAMES,
                position=tuple(MOUTH),
                velocity=(0.0,) * 6,
                effort=(0.0,) * 6,
            )
            rec.write(KEYS.joint_states, js.encode(), k)
        rec.finish()
    out, rep = write_report(path, render_trips=True)
    assert rep.trip_images == [] and metrics_of(out)["safety_violations"]["value"] is None
