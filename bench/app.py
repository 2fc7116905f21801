"""The feeding app's stop (issue 16 req. 3): from a press of Stop on the page to the sim's hold, over the real stack.

    .venv/bin/python bench/app.py                 # 10 stops
    .venv/bin/python bench/app.py --stops 20

The whole stack runs as processes on loopback Zenoh at real time (tests/scenarios/delivery.py: the sim
with its imperfections, perception, IK, safety, planner and the recorder), feeding-app beside it, and
headless Chromium (Debian's chromium and chromium-driver) on its page, driven by Selenium. Each trial
presses Next bite, waits a random 2-8 s of the arm moving, and presses Stop. The press is timed on the
wall clock (time.time_ns) just before Selenium's click is sent, so the figure includes the WebDriver
call, the browser's event, the WebSocket, the app, Zenoh and the sim; the hold is the first sim/status
'holding' after it, timed by the recorder's receive clock (the MCAP's log time, the same wall clock):
the bench's own receive path, which lags on a loaded machine, plays no part. Target: <= 100 ms.
"""

from __future__ import annotations

import argparse
import contextlib
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.messages import SimStatus, decode_any  # noqa: E402
from common.recording.files import read_messages  # noqa: E402
from tests.scenarios.app import KEYS, browser_missing, chromium, start_app, wait_text  # noqa: E402
from tests.scenarios.delivery import config_with, stack  # noqa: E402
from tests.support import wait_for  # noqa: E402

TARGET_MS = 100.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--stops", type=int, default=10, help="stops pressed (default: 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random moments (default: 0)")
    p.add_argument("--keep", action="store_true", help="keep the stack's logs and recording (printed)")
    p.add_argument("--no-scene", action="store_true", help="the app without its scene view (feeding-app --no-scene)")
    args = p.parse_args(argv)
    if why := browser_missing():
        print(f"cannot run: {why}")
        return 2
    from selenium.webdriver.common.by import By

    rng = random.Random(args.seed)
    presses: list[int] = []  # wall ns, the page's click handler (Date.now())
    clicks: list[float] = []  # ms from the WebDriver call to the page's handler: the test harness, not the app
    with contextlib.ExitStack() as scope:
        tmp = tempfile.mkdtemp(prefix="app-bench-") if args.keep else scope.enter_context(tempfile.TemporaryDirectory())
        config = config_with(Path(tmp))
        with stack(config, Path(tmp) / "logs", keep=("planner", "safety")) as st:
            app, url = start_app(st, config, Path(tmp) / "logs", scene=not args.no_scene)
            try:
                with chromium() as driver:
                    driver.get(url)  # type: ignore[attr-defined]
                    wait_text(driver, "link", lambda t: t == "Connected", 30, "the page connected")

                    def planner_state() -> str:
                        return str(getattr(st.streams["planner"].last(), "state", ""))

                    for k in range(args.stops):
                        wait_for(lambda: planner_state() in ("idle", "done", "paused", "aborted"), 120, "at rest")
                        if planner_state() == "paused":
                            driver.find_element(By.ID, "home").click()  # type: ignore[attr-defined]
                            wait_for(lambda: planner_state() == "aborted", 120, "home")
                        if planner_state() == "aborted" and "safety" in str(st.streams["planner"].last().reason):  # type: ignore[union-attr]
                            wait_for(lambda: (r := st.reset_safety()) is not None and r.ok, 60, "a reset", 1.0)
                            driver.find_element(By.ID, "home").click()  # type: ignore[attr-defined]
                            wait_for(lambda: planner_state() == "idle", 120, "home")
                        driver.find_element(By.ID, "bite").click()  # type: ignore[attr-defined]
                        wait_for(lambda: planner_state() == "running", 10, "running")
                        pause = rng.uniform(2.0, 8.0)
                        until = time.monotonic() + pause
                        wait_for(lambda until=until: time.monotonic() > until, pause + 1, "the moment")
                        if planner_state() != "running":
                            continue
                        clicked = time.time_ns()
                        driver.find_element(By.ID, "stop").click()  # type: ignore[attr-defined]
                        at = wait_for(lambda: driver.execute_script("return window.feedingStopAt"), 10, "the press")  # type: ignore[attr-defined]
                        presses.append(int(at) * 1_000_000)  # the browser's own time of the press (wall ms)
                        clicks.append((presses[-1] - clicked) / 1e6)
                        wait_for(lambda: planner_state() in ("paused", "aborted"), 10, "stopped")
                        pressed = time.strftime("%H:%M:%S", time.localtime(presses[-1] / 1e9))
                        print(
                            f"  stop {k + 1}: pressed at {pressed}.{presses[-1] // 1_000_000 % 1000:03d}, "
                            f"{pause:.1f} s into the bite; planner {planner_state()}"
                        )
            finally:
                app.stop()
        if args.keep:
            print(f"logs and recording: {tmp}/logs")
        holds = [
            m.log_time_ns
            for m in read_messages(st.mcap, topics=[KEYS.sim_status])
            if isinstance(s := decode_any(m.data), SimStatus) and s.state == "holding"
        ]
    latencies = []
    for t in presses:
        after = [h for h in holds if h >= t]
        latencies.append((min(after) - t) / 1e6 if after else float("inf"))
    lat = np.array(latencies)
    print()
    print("| stops | p50 ms | p95 ms | max ms | target |")
    print("|---:|---:|---:|---:|---|")
    ok = len(lat) > 0 and float(lat.max()) <= TARGET_MS
    if len(lat):
        print(
            f"| {len(lat)} | {np.percentile(lat, 50):.0f} | {np.percentile(lat, 95):.0f} | {lat.max():.0f} | "
            f"<= {TARGET_MS:.0f} ms: {'pass' if ok else 'FAIL'} |"
        )
    if clicks:
        print(f"(WebDriver's click to the page's handler, not counted: median {np.median(clicks):.0f} ms)")
    print(f"command: .venv/bin/python bench/app.py {' '.join(argv if argv is not None else sys.argv[1:])}")
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
