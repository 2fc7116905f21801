"""The spoon holder's signal as the monitor sees it (robot/holder): released, fresh, stale or missing (pure).

A force-limited holder reports its slide's deflection and its breakaway coupling's switch. A release
is a latched trip with the caregiver's message (``HOLDER_RELEASED``); a holder the monitor expects
but does not hear from is an input fault, like stale joint states: the arm's force limit is unseen.
"""

from __future__ import annotations

from common.messages import HolderState


class HolderWatch:
    """The newest holder reading, judged against sim time (the joint states' stamps)."""

    def __init__(self, *, expected: bool, stale_after_s: float) -> None:
        self.expected = expected  # the deployment has a force-limited holder (not --rigid-spoon)
        self.stale_after_s = stale_after_s
        self.last: HolderState | None = None

    def take(self, hs: HolderState) -> bool:
        """Keep ``hs``, the newest reading (one publisher on one key arrives in order; a restarted sim's clock
        starts again at 0, and its readings must count); whether it says the spoon came off."""
        self.last = hs
        return hs.released

    @property
    def released(self) -> bool:
        return self.last is not None and self.last.released

    def silent(self, t: float) -> str | None:
        """Why the holder's signal is missing at sim time ``t`` s (None: fresh, or no holder expected)."""
        if not self.expected:
            return None
        if self.last is None:
            return (
                "no spoon holder signal (robot/holder) yet: start the sim with its holder, or every service "
                "with --rigid-spoon"
            )
        age = t - self.last.stamp_ns * 1e-9
        if age > self.stale_after_s:
            return (
                f"spoon holder signal lost: {age * 1000:.0f} ms old (> {self.stale_after_s * 1000:.0f} ms): "
                "check the holder's cable, then reset"
            )
        return None

    def problem(self, t: float) -> str | None:
        """What keeps a reset refused at sim time ``t`` s: the spoon off its holder, or the holder unheard."""
        return "the spoon is off its holder: re-seat it, then reset" if self.released else self.silent(t)
