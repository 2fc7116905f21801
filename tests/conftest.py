"""Which tests need the wall clock: named here, and only here (marker ``real_time``).

``make test`` runs everything else first, side by side on every core (pytest-xdist): the unit tests,
the integration tests that start no sim, and those whose stack runs in lockstep (common/lockstep.py:
every verdict in sim time, so a busy machine slows them but cannot fail them; xdist group
"lockstep", one after the other on one worker, since two lockstep stacks that met ran 3x slower).
Then the tests below, one at a time with the machine to themselves.

Two kinds are named: those that measure or depend on wall time by what they test, and those whose
stack still runs at real time though what they judge is not a matter of wall time (to be moved to
lockstep or to a bare sim). A test not named here must not depend on how busy the machine is.
"""

from __future__ import annotations

import pytest

WALL_CLOCK: dict[str, str] = {
    "tests/integration/test_faults.py": "SIGKILL and SIGSTOP of each service of a real-time deployment: the "
    "watchdogs and staleness bounds that hold the arm are on wall time",
    "tests/integration/test_safety.py": "the hold within 250 ms of wall time of a lost monitor, the heartbeat's rate, "
    "the sim's watchdog under SIGSTOP",
    "tests/integration/test_multihost.py": "a host cut off the network: the watchdog on wall time holds the arm",
    "tests/integration/test_compose_up.py": "the stack in containers at real time: the hold without the safety "
    "container is the sim's watchdog",
    "tests/integration/test_lockstep.py::test_a_consumer_that_stops_acknowledging": "a consumer silent for "
    "[sim.lockstep] timeout_s of wall time holds the arm",
    "tests/integration/test_lockstep.py::test_a_malformed_ack": "a consumer that leaves is not waited for: judged "
    "on the wall clock",
    "tests/integration/test_shutdown.py::test_sigint_ends_service_within_a_second": "exit within 1 s of wall time",
    "tests/integration/test_recorder.py": "SIGINT within a second, a burst at full rate, replay at the recorded pace",
    "tests/integration/test_app.py": "the app in a browser against a real-time stack: a lost connection shown at once",
    "tests/integration/test_ik_service.py::test_a_60_pose_path_is_one_round_trip": "one round trip: under 2 s",
    "tests/integration/test_demo.py": "the demo as a user runs it, at real time (its default), Ctrl-C and a dying "
    "child included",
    "tests/integration/test_fuzz.py": "bad input at 1000 cases per second of wall time beside a live stack (in "
    "lockstep the stack steps on every core meanwhile: 293 s instead of about 60, beside another suite's run)",
    "tests/integration/test_planner.py": "the sim at 2x real time; an IK query unanswered for the planner's timeout "
    "(wall time) stops the cycle",
}
"""Node-id prefix: what about the test needs wall time."""

NOT_YET_LOCKSTEP: dict[str, str] = {
    "tests/integration/test_secure.py": "the secure deployment's sim and monitor at real time",
    "tests/integration/test_replay_inert.py": "a bare sim and a live monitor at real time beside the replay",
    "tests/integration/test_perception.py": "the frames' latency read against the sim's truth as it arrives",
    "tests/integration/test_sim.py": "the sim at 4x real time",
    "tests/integration/test_stack.py": "the sim at real time, recorded",
    "tests/integration/test_viz.py": "the sim at 4x real time, viewed",
}
"""Node-id prefix: the real-time part of a test that judges nothing on the wall clock (to move to lockstep)."""


def real_time_reason(nodeid: str) -> str | None:
    """Why the test ``nodeid`` runs with the machine to itself (None: it runs side by side with the others)."""
    for table in (WALL_CLOCK, NOT_YET_LOCKSTEP):
        for prefix, why in table.items():
            if nodeid.startswith(prefix):
                return why
    return None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        why = real_time_reason(item.nodeid)
        if why is not None:
            item.add_marker(pytest.mark.real_time(why))
