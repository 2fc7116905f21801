"""Issue 12, requirement 5: a seeded fuzzer on every subscribed key and queryable of the running stack.

The whole stack runs as processes (sim at real time, as the demo's test with the monitor; recorder,
IK, perception, planner, safety).
For each target, 500 malformed cases (tests/fuzz/cases.py) go out over Zenoh; then the bus and the
recording must show that no service died, the arm did not move, every receiver published an
ErrorReport for every case it must refuse, every query got reply_err (or the documented refusal),
the recorder recorded every fuzz payload, and a nominal feeding cycle completes afterwards.
"""

from __future__ import annotations

import time

import pytest

from tests.fuzz.cases import TARGETS
from tests.fuzz.stack import ARM_TOLERANCE_RAD, Campaign, TargetResult, run_campaign

pytestmark = pytest.mark.integration

PER_KEY = 500
SEED = 12
RATE = 1000.0  # cases per second sent


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Campaign:
    root = tmp_path_factory.mktemp("fuzz")
    t0 = time.monotonic()
    camp = run_campaign(root, root / "run.mcap", per_key=PER_KEY, seed=SEED, rate=RATE)
    print(f"fuzz campaign: {time.monotonic() - t0:.1f} s wall, logs in {root}")
    for r in camp.results:
        print(f"  {r.target:20s} sent {r.sent} errors {dict(r.published)} owed {dict(r.expected)} {r.seconds:.1f} s")
    return camp


def result(camp: Campaign, name: str) -> TargetResult:
    return next(r for r in camp.results if r.target == name)


def test_every_target_fuzzed(campaign: Campaign) -> None:
    """Each of the thirteen targets got its 500 cases."""
    assert [r.target for r in campaign.results] == [t.name for t in TARGETS]
    assert all(r.sent == PER_KEY for r in campaign.results)


def test_no_service_dies(campaign: Campaign) -> None:
    """Every service is alive after every target, and exits with 0 when stopped at the end."""
    for r in campaign.results:
        assert all(r.alive.values()), (r.target, r.alive)
    assert campaign.exit_codes == dict.fromkeys(campaign.exit_codes, 0), campaign.exit_codes
    assert set(campaign.exit_codes) == {"sim", "recorder", "ik", "perception", "planner", "safety"}


def test_the_arm_does_not_move(campaign: Campaign) -> None:
    """The sim's own joint states stay within 1 mrad of where the arm was, and it executes nothing."""
    assert max(r.displacement for r in campaign.results) <= ARM_TOLERANCE_RAD
    assert campaign.sim_states["executing"] == 0, dict(campaign.sim_states)
    assert campaign.sim_states["rejected"] > 0  # the check can fail: the fuzz did reach the sim


def test_bad_input_never_trips_the_monitor(campaign: Campaign) -> None:
    """No fuzz case makes the safety monitor judge a contact or a threat (a stale fault on a busy host may hold)."""
    assert campaign.safety_states["tripped"] == 0, dict(campaign.safety_states)
    assert campaign.safety_states["ok"] > 0


@pytest.mark.parametrize("name", [t.name for t in TARGETS])
def test_each_rejection_is_published(campaign: Campaign, name: str) -> None:
    """Every receiver publishes exactly one ErrorReport on <service>/errors for each case it must refuse."""
    r = result(campaign, name)
    assert r.expected and not r.timed_out, r
    assert r.published == r.expected


@pytest.mark.parametrize("name", [t.name for t in TARGETS if t.kind == "query"])
def test_queries_are_answered_with_a_reason(campaign: Campaign, name: str) -> None:
    """Every fuzzed query gets one reply: reply_err carrying an ErrorReport with a reason, or the documented no."""
    r = result(campaign, name)
    assert not r.bad_answers, (r.answers, r.bad_answers)
    assert r.answers["error"] > 0 and sum(r.answers.values()) == PER_KEY


def test_recorder_keeps_recording(campaign: Campaign) -> None:
    """Every fuzz put is in the recording byte for byte, and so is what came after the fuzz."""
    assert campaign.missing_in_recording and not any(campaign.missing_in_recording.values()), (
        campaign.missing_in_recording
    )
    assert campaign.recorded_after > 1000


def test_a_nominal_cycle_runs_afterwards(campaign: Campaign) -> None:
    """After the fuzz the planner completes a whole feeding cycle, every waypoint reached."""
    assert campaign.cycle is not None and campaign.cycle.state == "done", campaign.cycle
    assert campaign.cycle.reached == 8
