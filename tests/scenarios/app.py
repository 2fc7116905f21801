"""The feeding app over a real stack, driven by headless Chromium (Debian's chromium and chromium-driver).

Shared by tests/integration/test_app.py and bench/app.py: the app as a process beside the stack of
tests/scenarios/delivery.py, a browser on its page, and the sim's statuses with their arrival times.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from common.keys import Keys
from common.messages import SimStatus
from tests.scenarios.delivery import Stack, Timed
from tests.support import ServiceProcess, free_port, wait_for

KEYS = Keys()
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"


def browser_missing() -> str:
    """Why no browser test can run here ('' when one can)."""
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not Path(p).exists()]
    if missing:
        return f"{', '.join(missing)} missing: apt-get install chromium chromium-driver"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium missing: pip install -e .[test]"
    return ""


def start_app(st: Stack, config: Path, logdir: Path, *, scene: bool = True) -> tuple[ServiceProcess, str]:
    """feeding-app connected to the stack; (the process, the page's URL) once it serves."""
    import urllib.request

    port = free_port()
    args = ["--config", str(config), "--connect", st.hub, "--port", str(port), *([] if scene else ["--no-scene"])]
    app = ServiceProcess("services.app", args, logdir, name="app")
    url = f"http://127.0.0.1:{port}/"

    def serves() -> bool:
        assert app.alive(), f"feeding-app exited; see {logdir}/app.log"
        try:
            with urllib.request.urlopen(url, timeout=1.0) as r:
                return r.status == 200
        except OSError:
            return False

    wait_for(serves, 90, "the feeding app's page", interval=0.1)
    return app, url


@contextmanager
def chromium(*, width: int = 1280, height: int = 1100) -> Iterator[object]:
    """A headless Chromium under chromedriver."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        f"--window-size={width},{height}",
    ):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()


def text(driver: object, element_id: str) -> str:
    return str(driver.find_element("id", element_id).text)  # type: ignore[attr-defined]


def wait_text(driver: object, element_id: str, pred, timeout: float, what: str) -> str:  # type: ignore[no-untyped-def]
    return wait_for(lambda: (t := text(driver, element_id)) and pred(t) and t, timeout, what, interval=0.05)


def holding_after(sim: Timed, t0: float, by: str | None = None) -> float | None:
    """Monotonic s at which the first sim/status 'holding' after ``t0`` arrived, held by trajectory ``by`` if
    given (None: none yet)."""
    with sim._lock:  # noqa: SLF001 - the collector's own list, read under its lock
        for t, m in sim.timed:
            if t >= t0 and isinstance(m, SimStatus) and m.state == "holding" and by in (None, m.trajectory_id):
                return t
    return None


def screenshot(driver: object, name: str) -> None:
    """Save a screenshot under $FEEDING_APP_SCREENSHOTS (docs/images when regenerating the docs), if set."""
    folder = os.environ.get("FEEDING_APP_SCREENSHOTS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(Path(folder) / name))  # type: ignore[attr-defined]


def browser_available() -> bool:
    return shutil.which(CHROMIUM) is not None and not browser_missing()


def now() -> float:
    return time.monotonic()
