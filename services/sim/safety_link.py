"""The safety gate as the sim's loop sees it (services/sim/watchdog.py is the gate itself, pure).

The Zenoh threads only queue what arrives (:meth:`SafetyLink.alive`, :meth:`SafetyLink.heartbeat`);
the loop thread feeds it to the gate (:meth:`SafetyLink.handle`, once per step) with the age of the
trusted monitor's last heartbeat, and carries out the holds the gate orders through ``hold``. The
age is wall time, or in lockstep sim time (the sim waits for the monitor at every grid time).
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable

from common.messages import SafetyStatus
from services.sim import watchdog

logger = logging.getLogger(__name__)

Hold = Callable[[str], None]
"""hold(reason): hold the arm where it is, as the watchdog."""


class SafetyLink:
    def __init__(self, *, require_safety: bool, timeout_s: float, lockstep: bool, hold: Hold) -> None:
        self.gate = watchdog.Gate(watchdog.GateState.WAITING if require_safety else watchdog.GateState.DISARMED)
        self.timeout_s, self.lockstep, self._hold = timeout_s, lockstep, hold
        # (wall s at arrival, the event, for a heartbeat the sim time then minus the judged state's, ns)
        self._events: queue.SimpleQueue[tuple[float, watchdog.Heartbeat | watchdog.Alive, int | None]] = (
            queue.SimpleQueue()
        )
        self.verdict_age_ns: int | None = None  # the oldest trusted verdict since the last sim/status
        self.last_heartbeat: float | None = None  # s (wall, or sim in lockstep) of the trusted monitor's last
        self.reason = ""  # the trusted monitor's last reason (a refusal quotes it)

    # -- Zenoh threads

    def alive(self, tokens: frozenset[str]) -> None:
        """The monitors' liveliness tokens changed: ``tokens`` are alive now."""
        self._events.put((time.monotonic(), watchdog.Alive(tokens), None))

    def heartbeat(self, st: SafetyStatus, sim_ns: int) -> None:
        """A monitor's status arrived while the world's clock read ``sim_ns``."""
        age = sim_ns - st.stamp_ns if st.stamp_ns > 0 else None
        self._events.put((time.monotonic(), watchdog.Heartbeat(st.state, st.instance, st.resets, st.reason), age))

    # -- the loop thread

    @property
    def state(self) -> watchdog.GateState:
        return self.gate.state

    def accepts(self, *, from_monitor: bool) -> bool:
        return watchdog.accepts(self.gate.state, from_monitor=from_monitor)

    def refusal(self) -> str:
        return f"refused by the safety gate ({self.gate.state.value}): " + watchdog.refusal(
            self.gate.state, self.reason
        )

    def handle(self, sim_time: float) -> None:
        """Feed liveliness changes, heartbeats and the heartbeats' age to the gate; hold when it says so."""
        while True:
            try:
                wall, event, verdict_age = self._events.get_nowait()
            except queue.Empty:
                break
            self.event(event)
            if isinstance(event, watchdog.Heartbeat) and event.instance == self.gate.trusted:
                self.last_heartbeat, self.reason = (sim_time if self.lockstep else wall), event.reason
                if verdict_age is not None:
                    old = self.verdict_age_ns
                    self.verdict_age_ns = verdict_age if old is None else max(old, verdict_age)
            elif isinstance(event, watchdog.Alive) and self.gate.trusted is None:
                self.last_heartbeat = None  # nobody followed: the age of a stranger's heartbeats means nothing
        now = sim_time if self.lockstep else time.monotonic()
        self.event(watchdog.Tick(None if self.last_heartbeat is None else now - self.last_heartbeat))

    def event(self, event: watchdog.GateEvent) -> None:
        before = self.gate
        self.gate, commands = watchdog.step(self.gate, event, timeout_s=self.timeout_s)
        if self.gate.state is not before.state or self.gate.trusted != before.trusted:
            logger.info(
                "safety gate %s -> %s (following %s)", before.state.value, self.gate.state.value, self.gate.trusted
            )
        for cmd in commands:
            logger.warning("%s", cmd.reason)
            self._hold(cmd.reason)

    def take_verdict_age(self) -> int | None:
        """The oldest trusted verdict's age since the last call (ns; sim/status reports it)."""
        age, self.verdict_age_ns = self.verdict_age_ns, None
        return age
