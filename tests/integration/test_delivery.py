"""Feeding a person who moves (issue 13) over real processes: the spoon follows the mouth, waits, resumes, gives up.

The whole stack runs as processes in lockstep (tests/scenarios/delivery.py; docs/reliability.md: as fast as
the machine allows, every verdict judged in sim time, so a busy machine slows the test but cannot make a
consumer's input stale): the sim
(imperfections on), the IK service, the perception stand-in (the default camera: 30 Hz, 60 ms
late, 3 mm / 1 deg noise, dropouts), the safety monitor, the recorder and the planner
(give_up_s shortened to 8 s). The head moves by sim/scene commands sent when the planner heads
for near_person. Judged on the sim's ground truth (the true mouth, the true spoon tip by FK),
which neither the planner nor the monitor reads:

- a drifting head: the spoon is delivered at the moved mouth (tip within 1.5 cm of the mouth
  target and within 5 degrees of level for 0.5 s), where the fixed waypoint would have missed;
- a head that turns away and back: the planner waits (saying so on planner/status), resumes, delivers;
- a head that turns away for good: the planner gives up, says why, and the spoon goes home;
- the report's dashboard draws the mouth target as it moved (from planner/status) against the true mouth.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from common.config import load_config
from common.messages import JointState, PlannerStatus, decode_any
from tests.scenarios.delivery import DELIVERED_M, HOLD_S, KEYS, Stack, config_with, stack, trial

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("lockstep")]  # lockstep: one stack at a time
GIVE_UP_S = 8.0


@pytest.fixture(scope="module")
def st(logdir: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    # The transport (to the plate and back home) twice as fast: what is tested happens near the person.
    config = config_with(tmp_path_factory.mktemp("config"), give_up_s=GIVE_UP_S, transport_velocity=0.9)
    with stack(config, logdir, lockstep=True) as s:
        yield s


def _log(st: Stack) -> str:
    return st.procs["planner"].log()[-3000:]


def test_a_drifting_head_still_gets_the_spoon_at_its_mouth(st: Stack) -> None:
    j = trial(st, "drift", 4)
    assert j.final == "done", f"{j}\n{_log(st)}"
    assert j.mouth_moved > DELIVERED_M, f"the mouth moved only {j.mouth_moved * 100:.1f} cm: this drift proves nothing"
    assert j.delivered_s >= HOLD_S, (
        f"delivered for {j.delivered_s:.2f} s (the mouth moved {j.mouth_moved * 100:.1f} cm)"
    )
    assert not j.trips


def test_the_dashboard_shows_the_mouth_target_as_it_moved(st: Stack, tmp_path: Path) -> None:
    """The recording so far, the drift's trial (this test runs right after it, so the report reads one cycle):
    planner/status carried the target along with the mouth, and the dashboard draws both (its last panel)."""
    from common.recording.files import read_cut_messages
    from services.report import write_report

    with open(st.mcap, "rb") as f:
        msgs = read_cut_messages(f)
    statuses = [decode_any(m.data) for m in msgs if m.topic == KEYS.planner_status]
    ys = [s.mouth_target[1] for s in statuses if isinstance(s, PlannerStatus) and s.mouth_target is not None]
    assert ys and max(ys) - min(ys) > 0.01, "the target never moved sideways with the drifting mouth"
    out, _ = write_report(st.mcap, tmp_path / "report")
    png = out / "dashboard.png"
    assert png.exists() and png.stat().st_size > 50_000


def test_a_head_turned_away_makes_the_planner_wait_then_resume(st: Stack) -> None:
    j = trial(st, "turn_away", 2)
    assert j.waits >= 1, f"never waited: {j}"
    assert j.final == "done", f"{j}\n{_log(st)}"
    assert j.delivered_s >= HOLD_S, f"delivered for {j.delivered_s:.2f} s after the turn"
    assert not j.trips


def test_a_head_that_turns_away_for_good_ends_in_a_safe_retreat_with_a_reason(st: Stack) -> None:
    j = trial(st, "gone", 0)
    assert j.gave_up and j.final.startswith("aborted: gave up after waiting"), j
    assert "face the spoon" in j.final and j.final.endswith("the arm is home"), j.final
    js = st.streams["js"].last()
    assert isinstance(js, JointState)
    home = np.array(load_config().sim.initial_positions)
    assert np.max(np.abs(np.array(js.position) - home)) < 0.002  # the spoon went home
    assert not j.trips and not j.delivered
