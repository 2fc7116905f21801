"""The feeding app in a real browser against a real stack (issue 16): headless Chromium from Debian's packages,
driven by Selenium; the sim, perception, IK, safety, planner and recorder as processes on loopback Zenoh.

The stop's latency is printed here and measured over many stops in bench/app.py (a timing figure, not an
assertion of this test).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator

import numpy as np
import pytest

from common.messages import JointState, PlannerStatus
from tests.scenarios.app import KEYS, browser_missing, chromium, holding_after, screenshot, start_app, text, wait_text
from tests.scenarios.delivery import Stack, Timed, config_with, stack
from tests.support import Collector, wait_for

pytestmark = pytest.mark.integration

WHY_NOT = browser_missing()
if WHY_NOT and os.environ.get("FEEDING_CI"):
    raise RuntimeError(f"the browser tests cannot run in CI: {WHY_NOT}")  # CI installs them: a miss is a failure
if WHY_NOT:
    pytest.skip(WHY_NOT, allow_module_level=True)

from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys as Key  # noqa: E402

CONTROLS = ("bite", "pause", "stop", "home", "reset", "slower", "faster", "closer", "farther", "scanning")


class App:
    def __init__(self, st: Stack, url: str, driver: object, sim: Timed, app: object) -> None:
        self.st, self.url, self.driver, self.sim, self.app = st, url, driver, sim, app

    def planner(self) -> PlannerStatus:
        m = self.st.streams["planner"].last()
        assert isinstance(m, PlannerStatus)
        return m

    def open(self, query: str = "") -> None:
        self.driver.get(self.url + query)  # type: ignore[attr-defined]
        wait_text(self.driver, "link", lambda t: t == "Connected", 30, "the page connected")


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[App]:
    tmp = tmp_path_factory.mktemp("app")
    # The abort's return home at full transport speed (0.3 of it by default): the test presses Return home
    # mid-bite, and that slow return is not what it tests.
    config = config_with(tmp, abort_speed_scale=1.0)
    with stack(config, tmp / "logs", keep=("planner", "safety")) as st:
        sim = Timed(st.bus, KEYS.sim_status)
        proc, url = start_app(st, config, tmp / "logs")
        try:
            with chromium() as driver:
                yield App(st, url, driver, sim, proc)
        finally:
            proc.stop()
            sim.close()


def test_the_page_shows_the_robot_ready_and_safe(app: App) -> None:
    app.open()
    wait_text(app.driver, "safety", lambda t: "all clear" in t, 30, "safety all clear")
    wait_text(app.driver, "robot", lambda t: t.startswith("Ready"), 30, "the robot ready")
    assert app.driver.find_element(By.ID, "safety").get_attribute("aria-live") == "assertive"  # type: ignore[attr-defined]
    assert app.driver.find_element(By.ID, "robot").get_attribute("aria-live") == "polite"  # type: ignore[attr-defined]
    # This stack is an open peer bus and the app's session has no credential: the page says so, first thing.
    banner = app.driver.find_element(By.ID, "open-bus")  # type: ignore[attr-defined]
    assert banner.is_displayed() and banner.get_attribute("role") == "alert"
    assert "Any process that can reach the bus can move the arm" in banner.text, banner.text
    screenshot(app.driver, "app-ready.png")


def test_a_bite_advances_and_stop_holds_the_arm_on_the_bus(app: App) -> None:
    app.open()
    # The person's slowest speed (5 x Slower from 100 %): a cycle of about a minute, so that a loaded machine's slow
    # browser still presses stop while the arm moves.
    for k in range(1, 6):
        app.driver.find_element(By.ID, "slower").click()  # type: ignore[attr-defined]
        wait_for(lambda k=k: abs(app.planner().speed_scale - (1.0 - 0.1 * k)) < 1e-6, 10, f"speed {100 - 10 * k} %")
    app.driver.find_element(By.ID, "bite").click()  # type: ignore[attr-defined]
    wait_for(lambda: app.planner().state == "running", 10, "the planner running")
    seen: list[str] = []

    def advanced() -> bool:
        t = text(app.driver, "robot")
        if not seen or seen[-1] != t:
            seen.append(t)
        return len({s.split("(")[0] for s in seen if s.startswith("Taking a bite")}) >= 2  # two waypoints' words

    wait_for(advanced, 120, "the page's progress through two waypoints", interval=0.05)
    if app.planner().state != "running":  # the cycle ended while the page was read (a loaded machine): one more
        app.driver.find_element(By.ID, "bite").click()  # type: ignore[attr-defined]
        wait_for(lambda: app.planner().state == "running", 10, "the planner running again")
    t0 = time.monotonic()
    app.driver.find_element(By.ID, "stop").click()  # type: ignore[attr-defined]
    # The deadline is not the figure: the test process's own receive path lags on a loaded machine. bench/app.py
    # measures the latency on the recorder's clock.
    # The app's own hold (robot/stop), not only the planner's pause.
    t_hold = wait_for(lambda: holding_after(app.sim, t0, "stop:app"), 10.0, "the sim holding on the page's stop")
    print(f"stop pressed on the page -> sim/status holding, as this test received it: {(t_hold - t0) * 1e3:.0f} ms")
    # Paused (resumable), or tripped: the momentum observer reads a hard stop from full speed with the sim's
    # imperfections as a contact (docs/app.md, "A stop"); the arm holds either way.
    state = wait_for(lambda: (p := app.planner().state) in ("paused", "aborted") and p, 5, "the planner stopped")
    print(f"after the stop the planner is {state}: {app.planner().reason}")
    screenshot(app.driver, "app-stopped.png")
    js = Collector(app.st.bus, KEYS.joint_states)  # for a moment only: 250 Hz
    try:
        wait_for(
            lambda: isinstance(m := js.last(), JointState) and float(np.max(np.abs(m.velocity))) < 0.01, 5, "arm still"
        )
        q0 = np.array(js.last().position)  # type: ignore[union-attr]
        n0 = js.count()
        wait_for(lambda: js.count() > n0 + 100, 10, "0.4 s of joint states")  # 250 Hz: sim time, not wall time
        assert np.max(np.abs(np.array(js.last().position) - q0)) < 2e-3  # type: ignore[union-attr]
    finally:
        js.close()
    state = app.planner().state  # a trip on the stop's hold comes within milliseconds of the pause: settled now
    for k in range(1, 6):  # back to full speed: the slow return home is slower still at 50 %
        app.driver.find_element(By.ID, "faster").click()  # type: ignore[attr-defined]
        wait_for(lambda k=k: abs(app.planner().speed_scale - (0.5 + 0.1 * k)) < 1e-6, 10, f"speed {50 + 10 * k} %")
    if state == "paused":
        wait_text(app.driver, "robot", lambda t: t.startswith("Paused"), 10, "the page says paused")
        wait_text(app.driver, "pause", lambda t: t == "Resume", 10, "the pause button offering Resume")
        app.driver.find_element(By.ID, "pause").click()  # type: ignore[attr-defined]
        wait_for(lambda: app.planner().state == "running", 10, "resumed")
        wait_text(app.driver, "robot", lambda t: t.startswith("Taking a bite"), 10, "the page says it goes on")
        screenshot(app.driver, "app-bite.png")
        app.driver.find_element(By.ID, "home").click()  # the abort's hold may trip the observer too  # type: ignore[attr-defined]
        wait_for(lambda: app.planner().state == "aborted", 90, "home, or a trip on the way")
        state = "aborted" if "safety" in app.planner().reason else "home"
    if state == "aborted":
        wait_text(app.driver, "safety", lambda t: t.startswith("Safety monitor stopped"), 5, "the trip shown")
        _reset_by_the_page(app)
        app.driver.find_element(By.ID, "home").click()  # type: ignore[attr-defined]
        wait_for(lambda: app.planner().state == "idle", 90, "home")
    wait_text(app.driver, "robot", lambda t: "home" in t or t.startswith("Ready"), 5, "the page says the arm is home")


def _reset_by_the_page(app: App) -> None:
    """Reset after a trip through the page's confirmation, until the monitor grants it (it refuses while its
    estimates have not settled)."""

    def granted() -> bool:
        app.driver.find_element(By.ID, "reset").click()  # type: ignore[attr-defined]
        app.driver.find_element(By.ID, "confirm-yes").click()  # type: ignore[attr-defined]
        m = app.st.streams["safety"].last()
        return (
            bool(wait_text(app.driver, "reply", lambda t: t != "", 5, "an answer")) and getattr(m, "state", "") == "ok"
        )

    wait_for(granted, 60, "a reset granted", interval=1.0)


def test_every_control_by_keyboard(app: App) -> None:
    app.open()
    body = app.driver.find_element(By.TAG_NAME, "body")  # type: ignore[attr-defined]
    body.click()
    reached: list[str] = []
    for _ in range(3 * len(CONTROLS)):
        app.driver.switch_to.active_element.send_keys(Key.TAB)  # type: ignore[attr-defined]
        reached.append(str(app.driver.switch_to.active_element.get_attribute("id")))  # type: ignore[attr-defined]
    assert set(CONTROLS) <= set(reached), f"not reached by Tab: {set(CONTROLS) - set(reached)}"
    before = app.planner().speed_scale
    app.driver.find_element(By.ID, "slower").send_keys(Key.ENTER)  # type: ignore[attr-defined]
    wait_for(lambda: abs(app.planner().speed_scale - (before - 0.1)) < 1e-6, 5, "slower by the keyboard")
    app.driver.find_element(By.ID, "faster").send_keys(Key.SPACE)  # type: ignore[attr-defined]
    wait_for(lambda: abs(app.planner().speed_scale - before) < 1e-6, 5, "faster by the keyboard")


def _scanned(app: App) -> str:
    found = app.driver.find_elements(By.CSS_SELECTOR, "button.scanned")  # type: ignore[attr-defined]
    return str(found[0].get_attribute("id")) if found else ""


_WATCH_SCAN = """
const [ms, done] = arguments;
const seen = new Set();
const t0 = performance.now();
const poll = setInterval(() => {
  const lit = document.querySelector("button.scanned");
  if (lit) seen.add(lit.id);
  if (performance.now() - t0 > ms) {
    clearInterval(poll);
    done(Array.from(seen));
  }
}, 20);
"""

_SWITCH_WHEN_SCANNED = """
const [target, done] = arguments;
const poll = setInterval(() => {
  const lit = document.querySelector("button.scanned");
  if (lit && lit.id === target) {
    clearInterval(poll);
    document.activeElement.dispatchEvent(new KeyboardEvent("keydown", {key: " ", bubbles: true}));
    done(true);
  }
}, 10);
"""


def _choose_when_scanned(app: App, control: str, timeout: float = 30) -> None:
    """Press the switch (Space) the moment the scan highlights ``control``: in the page itself, so that a slow
    WebDriver round trip on a loaded machine cannot press it one control late."""
    app.driver.set_script_timeout(timeout)  # type: ignore[attr-defined]
    assert app.driver.execute_async_script(_SWITCH_WHEN_SCANNED, control)  # type: ignore[attr-defined]
    wait_text(app.driver, "reply", lambda t: t.startswith("Chosen:") or t != "", 5, f"{control} chosen")


def test_every_control_by_switch_scanning(app: App) -> None:
    app.open("?scan=800")
    button = app.driver.find_element(By.ID, "scanning")  # type: ignore[attr-defined]
    button.send_keys(Key.ENTER)  # turned on by the keyboard once
    wait_for(lambda: button.get_attribute("aria-pressed") == "true", 10, "scanning on")
    # One full round of the scan, watched in the page itself (a WebDriver poll on a loaded machine is slower than
    # the scan's step).
    app.driver.set_script_timeout(60)  # type: ignore[attr-defined]
    visited = set(app.driver.execute_async_script(_WATCH_SCAN, 800 * (len(CONTROLS) + 2)))  # type: ignore[attr-defined]
    assert set(CONTROLS) <= visited, f"not scanned: {set(CONTROLS) - visited}"
    screenshot(app.driver, "app-scanning.png")
    d0 = app.planner().mouth_distance
    _choose_when_scanned(app, "farther")
    wait_for(lambda: app.planner().mouth_distance > d0 + 0.004, 5, "the spoon farther by one switch")
    _choose_when_scanned(app, "reset")
    wait_for(lambda: app.driver.find_element(By.ID, "confirm").get_attribute("open") is not None, 5, "the dialog")  # type: ignore[attr-defined]
    _choose_when_scanned(app, "confirm-no")  # the scan moves into the dialog
    wait_text(app.driver, "reply", lambda t: "cancelled" in t, 5, "the reset cancelled")
    _choose_when_scanned(app, "closer")
    wait_for(lambda: abs(app.planner().mouth_distance - d0) < 1e-6, 5, "the spoon back by one switch")
    _choose_when_scanned(app, "scanning")  # and off again
    wait_for(lambda: _scanned(app) == "", 5, "scanning off")


def test_reset_asks_for_a_confirmation_first(app: App) -> None:
    app.open()
    app.driver.find_element(By.ID, "reset").click()  # type: ignore[attr-defined]
    dialog = app.driver.find_element(By.ID, "confirm")  # type: ignore[attr-defined]
    assert dialog.get_attribute("open") is not None and "safe" in dialog.text
    screenshot(app.driver, "app-reset.png")
    app.driver.find_element(By.ID, "confirm-yes").click()  # type: ignore[attr-defined]
    wait_text(app.driver, "reply", lambda t: t != "", 5, "the monitor's answer")  # ok, or why it refused


def test_a_lost_connection_is_shown_at_once_and_nothing_reads_ok(app: App) -> None:
    app.open()
    wait_text(app.driver, "safety", lambda t: "all clear" in t, 30, "safety all clear")
    t0 = time.monotonic()
    app.app.signal(signal.SIGKILL)  # type: ignore[attr-defined]
    wait_text(app.driver, "link", lambda t: t.startswith("Connection lost"), 3, "the lost link shown")
    print(f"app killed -> the page shows the lost link: {(time.monotonic() - t0) * 1e3:.0f} ms")
    page = str(app.driver.find_element(By.TAG_NAME, "body").text)  # type: ignore[attr-defined]
    assert "all clear" not in page and "Connected" not in page
    assert "unknown" in text(app.driver, "safety") and "unknown" in text(app.driver, "robot")
    screenshot(app.driver, "app-lost.png")
