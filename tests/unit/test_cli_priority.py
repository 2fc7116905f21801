"""Scheduling at start (common.cli.raise_priority): real-time for every thread where permitted, else nice."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from common import cli
from common.cli import autogroup_in_effect

ROOT = Path(__file__).resolve().parents[2]

# Runs in a child: a SCHED_FIFO pytest process would outrank the services it starts.
PROBE = """
import logging, os, threading
logging.basicConfig(level=logging.INFO, format="%(message)s")
before = threading.Thread(target=threading.Event().wait, daemon=True)
before.start()  # a thread that exists before the call, as imports may start
from common.cli import raise_priority
raise_priority(-1, realtime=7)
seen = {}
after = threading.Thread(target=lambda: seen.update(after=os.sched_getscheduler(0)))
after.start(); after.join()
def policy(tid):  # None: the thread is gone (a joined thread's task can linger in the listing a moment)
    try:
        return os.sched_getscheduler(tid)
    except ProcessLookupError:
        return None
policies = {policy(int(t)) for t in os.listdir("/proc/self/task")} - {None}
print("policies", sorted(policies), "after", seen["after"], "fifo", os.SCHED_FIFO, "nice", os.nice(0))
"""


def _probe() -> str:
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout + out.stderr


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_realtime_reaches_every_thread_and_those_started_later() -> None:
    """With the right, all threads run SCHED_FIFO, including one started before and one after the call."""
    text = _probe()
    fifo = os.SCHED_FIFO
    assert f"policies [{fifo}] after {fifo}" in text, text
    assert "SCHED_FIFO priority 7" in text, text


@pytest.mark.skipif(os.geteuid() == 0, reason="root is granted real-time scheduling")
def test_without_the_right_it_warns_and_falls_back_to_nice() -> None:
    """Refused SCHED_FIFO is a warning naming the fallback, never an exception, and no thread is real-time."""
    text = _probe()
    assert "could not get real-time scheduling" in text and "using nice" in text, text
    assert f"policies [{os.SCHED_OTHER}] after {os.SCHED_OTHER}" in text, text


AUTOGROUP_PROBE = """
import logging, os
logging.basicConfig(level=logging.INFO, format="%(message)s")
from common.cli import raise_priority
raise_priority(3)  # positive: permitted without any right
print("autogroup", open("/proc/self/autogroup").read().split()[-1], "nice", os.nice(0))
"""


@pytest.mark.skipif(not autogroup_in_effect(), reason="no autogroup scheduling here (off, or inside a CPU cgroup)")
@pytest.mark.parametrize("own_session", [True, False])
def test_a_session_leader_gives_its_autogroup_the_nice_value(own_session: bool) -> None:
    """Under autogroup scheduling a service in its own session (as the launcher starts each) sets its
    group's nice, the one CFS weighs against the other services; one in another's session leaves it."""
    out = subprocess.run(
        [sys.executable, "-c", AUTOGROUP_PROBE],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        start_new_session=own_session,
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout + out.stderr
    group = Path("/proc/self/autogroup").read_text().split()[-1]  # this test's own group, shared if not own
    assert f"nice {os.nice(0) + 3}" in text, text
    if own_session:
        assert f"autogroup {os.nice(0) + 3} " in text and "and its autogroup too" in text, text
    else:
        assert f"autogroup {group} " in text and "inside its session's autogroup" in text, text


@pytest.mark.parametrize(
    ("enabled", "own", "expected"),
    [
        ("1\n", "/autogroup-7 nice 0\n", True),
        ("0\n", "/autogroup-7 nice 0\n", False),
        ("1\n", "", False),
        (None, "", False),
    ],
)
def test_autogroup_counts_only_where_the_kernel_applies_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, enabled: str | None, own: str, expected: bool
) -> None:
    """Enabled, and the process outside any CPU cgroup (the kernel prints its group): else nice alone decides."""
    switch, group = tmp_path / "enabled", tmp_path / "autogroup"
    if enabled is not None:
        switch.write_text(enabled)
    group.write_text(own)
    monkeypatch.setattr(cli, "AUTOGROUP", switch)
    monkeypatch.setattr(cli, "OWN_AUTOGROUP", group)
    assert cli.autogroup_in_effect() is expected
