"""The sim loop's wall-clock side: pacing to a real-time factor, measuring the one reached, the viewer's frames.

Pure bookkeeping over an injected wall clock, so that the loop (services/sim/node.py) only steps and publishes.
In lockstep there is no pacing (the consumers set the pace); the factor reached is still measured.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

logger = logging.getLogger(__name__)

VIEWER_PERIOD_S = 1 / 60  # the passive viewer is synced at most this often
# s of wall time the sim may fall behind its pace and catch up by running flat out; further behind (a stalled or
# SIGSTOPped process), it paces on from where it is: a controller that lost time does not rush to make it up, and
# a sim that did ran seconds of sim time at several times its speed, its readers (camera, monitor) flooded and late.
MAX_CATCH_UP_S = 0.05


class Pacer:
    """Keeps sim time at ``speed`` x wall time (0: as fast as possible) and measures the factor reached."""

    def __init__(self, speed: float, sim_time: float, clock: Callable[[], float] = time.perf_counter) -> None:
        self.speed, self.clock = speed, clock
        self.rtf = 0.0  # the factor reached over the last wall second; 0 until one has passed
        self.restart(sim_time)

    def restart(self, sim_time: float) -> None:
        """Pace from now and ``sim_time`` on (lockstep: once the consumers are there, not from start-up)."""
        self.wall0 = self._rtf_wall = self.clock()
        self.sim0 = self._rtf_sim = sim_time

    def after_step(self, sim_time: float) -> float:
        """After a step to ``sim_time``: update the factor; the wall time to wait to stay on pace, s (0: none)."""
        now = self.clock()
        if now - self._rtf_wall >= 1.0:
            self.rtf = (sim_time - self._rtf_sim) / (now - self._rtf_wall)
            self._rtf_wall, self._rtf_sim = now, sim_time
        if self.speed <= 0:
            return 0.0
        ahead = (sim_time - self.sim0) / self.speed - (now - self.wall0)
        if ahead < -MAX_CATCH_UP_S:
            logger.warning("the sim fell %.3f s of wall time behind its pace: pacing on from here", -ahead)
            self.wall0, self.sim0 = now, sim_time
            return 0.0
        return ahead if ahead > 0.001 else 0.0


class Viewer:
    """MuJoCo's passive viewer (or none), synced at most every VIEWER_PERIOD_S of wall time."""

    def __init__(self, handle: Any, clock: Callable[[], float] = time.perf_counter) -> None:
        self.handle, self.clock = handle, clock
        self._last = clock()

    def frame(self) -> bool:
        """Sync a frame if one is due; False once the window is closed."""
        if self.handle is None:
            return True
        now = self.clock()
        if now - self._last <= VIEWER_PERIOD_S:
            return True
        if not self.handle.is_running():
            logger.info("viewer closed")
            return False
        self.handle.sync()
        self._last = now
        return True

    def close(self) -> None:
        if self.handle is not None:
            self.handle.close()
